"""Full pose factor, §4.1: the measured ``^-1T_E`` of a configuration.

Error ``[Log(R_mᵀ·R_k), t_k − t_m]`` (orientation in radians, then position in
metres), so the orientation and position noise can be set apart. With the
pose known, the leg factors' residuals are eq. 8.
"""
import numpy as np

from factors._custom import custom_factor, pose_arrays
from gcal.lie import logmap, right_jacobian_inverse


def predict_pose_error(world_R_ee, world_t_ee, world_R_measured, world_t_measured, H=None):
    """``(n, 6)`` error ``[Log(R_mᵀR), t − t_m]``; ``H`` receives ``[d/dξ (n, 6, 6)]``."""
    rot = logmap(np.swapaxes(world_R_measured, -1, -2) @ world_R_ee)
    if H is not None:
        d_xi = np.zeros(world_R_ee.shape[:1] + (6, 6))
        d_xi[:, :3, :3] = right_jacobian_inverse(rot)
        d_xi[:, 3:, 3:] = world_R_ee
        H[:] = [d_xi]
    return np.concatenate([rot, world_t_ee - world_t_measured], axis=-1)


def residual_pose(world_R_ee, world_t_ee, world_R_measured, world_t_measured):
    """Error ``(n, 6)`` and ``H_pose (n, 6, 6)``."""
    H = []
    e = predict_pose_error(world_R_ee, world_t_ee, world_R_measured, world_t_measured, H)
    return e, H[0]


def make_pose_factor(pose_key, world_T_measured, noise_model):
    """Factor on one ``Pose3``; ``world_T_measured`` is a ``gtsam.Pose3``."""
    Rm = world_T_measured.rotation().matrix()[None]
    tm = np.asarray(world_T_measured.translation())[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose = residual_pose(R, t, Rm, tm)
        return e, (H_pose,)

    return custom_factor(noise_model, (pose_key,), evaluate)
