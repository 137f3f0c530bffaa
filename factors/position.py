"""Platform position factor, §4.2 eq. 10: ``T_k.translation() − p = 0``.

The measured point is the origin of ``F_E`` in ``F_-1`` (a laser-tracker target).
It does not touch the geometry: the geometry enters through the leg factors.
"""
import numpy as np

from factors._custom import custom_factor, pose_arrays


def predict_position(world_R_ee, world_t_ee, H=None):
    """Position of the ``F_E`` origin, ``(n, 3)``; ``H`` receives ``[d/dξ (n, 3, 6)]``."""
    if H is not None:
        d_xi = np.zeros(world_R_ee.shape[:1] + (3, 6))
        d_xi[:, :, 3:] = world_R_ee
        H[:] = [d_xi]
    return world_t_ee


def residual_position(world_R_ee, world_t_ee, world_p_measured):
    """Error ``(n, 3)`` = predicted − measured, and ``H_pose (n, 3, 6)``."""
    H = []
    e = predict_position(world_R_ee, world_t_ee, H) - world_p_measured
    return e, H[0]


def make_position_factor(pose_key, world_p_measured, noise_model):
    """Factor on one ``Pose3``; ``world_p_measured`` ``(3,)`` metres."""
    p = np.asarray(world_p_measured, dtype=float)[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose = residual_position(R, t, p)
        return e, (H_pose,)

    return custom_factor(noise_model, (pose_key,), evaluate)
