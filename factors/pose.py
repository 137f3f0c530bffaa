"""Full pose factor, §4.1: the measured ``^-1T_E`` of a configuration.

Error ``[Log(R_mᵀ·R_k), t_k − t_m]`` (orientation in radians, then position in
metres), so the orientation and position noise can be set apart. With the
pose known, the leg factors' residuals are eq. 8.

Measured by an instrument in its own frame, the pose is that of a target
frame on the platform, ``M = instrument_T_base · T_k · ee_T_target`` (see
:mod:`gcal.frame`), and the error ``[Log(R_mᵀ·R_M), t_M − t_m]`` also depends
on the two frames' chart parameters in the geometry vector.
"""
import numpy as np

from gcal.factors._custom import custom_factor, frame_jacobian, frame_of, pose_arrays
from gcal.lie import adjoint, inverse, logmap, right_jacobian_inverse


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


def predict_instrument_pose_error(instrument_R_base, instrument_t_base, world_R_ee, world_t_ee, ee_R_target,
                                  ee_t_target, instrument_R_measured, instrument_t_measured, H=None):
    """``(n, 6)`` error ``[Log(R_mᵀR_M), t_M − t_m]`` of ``M = instrument_T_base·T_k·ee_T_target``.

    The instrument and target transforms are ``(3, 3)``, ``(3,)``; the poses
    and measurements ``(n, 3, 3)``, ``(n, 3)``. ``H`` receives
    ``[d/dξ, d/dζ_I, d/dζ_T]``, each ``(n, 6, 6)``, with ``ζ`` the body
    perturbations ``instrument_T_base·Exp(ζ_I)`` and ``ee_T_target·Exp(ζ_T)``.
    """
    R_PY = world_R_ee @ ee_R_target
    t_PY = world_R_ee @ ee_t_target + world_t_ee
    R_M = instrument_R_base @ R_PY
    t_M = t_PY @ instrument_R_base.T + instrument_t_base
    rot = logmap(np.swapaxes(instrument_R_measured, -1, -2) @ R_M)
    if H is not None:
        # A body perturbation η of M moves the error by D·η; the three perturbations
        # map to η through adjoints: I·Exp(ζ)·(PY) = M·Exp(Ad_(PY)⁻¹·ζ), P·Exp(ξ)·Y = M·Exp(Ad_Y⁻¹·ξ).
        D = np.zeros(R_M.shape[:1] + (6, 6))
        D[:, :3, :3] = right_jacobian_inverse(rot)
        D[:, 3:, 3:] = R_M
        H[:] = [D @ adjoint(*inverse(ee_R_target, ee_t_target)), D @ adjoint(*inverse(R_PY, t_PY)), D]
    return np.concatenate([rot, t_M - instrument_t_measured], axis=-1)


def residual_pose_in_frame(world_R_ee, world_t_ee, g, layout, origin, instrument_R_measured, instrument_t_measured):
    """Error ``(n, 6)`` of target poses measured in the instrument frame, ``H_pose (n, 6, 6)``, ``H_geom (n, 6, P)``.

    ``origin``: the :class:`gcal.lie.Frames` of the charts; the frames
    are ``origin`` moved by ``g[layout.frame_slice]`` and ``g[layout.target_slice]``.
    """
    (R_I, t_I, C_I), (R_T, t_T, C_T) = frame_of(layout, g, origin)
    H = []
    e = predict_instrument_pose_error(R_I, t_I, world_R_ee, world_t_ee, R_T, t_T, instrument_R_measured,
                                      instrument_t_measured, H)
    return e, H[0], frame_jacobian(layout, 6, H[1], C_I, H[2], C_T)


def make_pose_factor(pose_key, world_T_measured, noise_model):
    """Factor on one ``Pose3``; ``world_T_measured`` is a ``gtsam.Pose3``."""
    Rm = world_T_measured.rotation().matrix()[None]
    tm = np.asarray(world_T_measured.translation())[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose = residual_pose(R, t, Rm, tm)
        return e, (H_pose,)

    return custom_factor(noise_model, (pose_key,), evaluate)


def make_pose_in_frame_factor(pose_key, geometry_key, instrument_T_measured, layout, origin, noise_model):
    """Factor on (``Pose3``, geometry); ``instrument_T_measured`` is a ``gtsam.Pose3`` in the instrument frame."""
    Rm = instrument_T_measured.rotation().matrix()[None]
    tm = np.asarray(instrument_T_measured.translation())[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose, H_geom = residual_pose_in_frame(R, t, values.atVector(geometry_key), layout, origin, Rm, tm)
        return e, (H_pose, H_geom)

    return custom_factor(noise_model, (pose_key, geometry_key), evaluate)
