"""Full pose factor, §4.1: the measured ``^-1T_E`` of a configuration.

Error ``[Log(R_mᵀ·R_k), t_k − t_m]`` (orientation in radians, then position in
metres), so the orientation and position noise can be set apart. With the
pose known, the leg factors' residuals are eq. 8.

Measured by an instrument in its own frame, the pose is that of a target
frame on the platform, ``M = instrument_T_base · T_k · ee_T_target`` (see
:mod:`gcal.estimation.frame`), and the error ``[Log(R_mᵀ·R_M), t_M − t_m]`` also depends
on the two frames' chart parameters in the geometry vector.
"""
import numpy as np

from gcal.factors import keys
from gcal.factors._custom import (custom_factor, frame_jacobian, frame_of, no_geometry, pose_arrays,
                                  pose_geometry_factor)
from gcal.factors.measurement import Measurement, NoiseKey, add_noise, diagonal, fill
from gcal.factors.position import MEASUREMENT as POSITION, measured_poses
from gcal.model.lie import adjoint, expmap, inverse, logmap, matrix_to_quaternion, quaternion_to_matrix, right_jacobian_inverse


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

    ``origin``: the :class:`gcal.model.lie.Frames` of the charts; the frames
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

    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_pose_in_frame(R, t, g, layout, origin, Rm, tm))


class Pose(Measurement):
    """Measured orientation ``qw qx qy qz`` with the position: the full pose ``^-1T_E`` (§4.1).

    Its residual rows are ``[orientation (3, rad), position (3, m)]``, with the
    ``orientation`` and ``position`` noise keys.
    """

    def row_mask(self, campaign):
        return campaign.has_pose

    def equations_per_configuration(self, spec):
        return 6

    def equations(self, campaign):
        return self.row_mask(campaign) * 6

    def counts(self, campaign):
        n = int(self.row_mask(campaign).sum())
        return {"position": 3 * n, "orientation": 3 * n}

    def noise_key(self):
        return None             # orientation rows, then position rows

    def row_sigmas(self, noise, m):
        return np.r_[np.full(3, noise.orientation), np.full(3, noise.position)]

    def sigma_columns(self, n_legs):
        return ("sigma_orientation",) * 3 + POSITION.sigma_columns(n_legs)   # one σ about every axis; the position's

    def summary(self, block):
        return [("orientation", block.error[:, :3]), ("position", block.error[:, 3:])]

    def displays(self):
        return [("orientation", self.label, self.display_units, self.display_scale)]   # "position": Position's

    def residual(self, problem, state, rows):
        c, lay = problem.campaign, problem.layout
        R, t = state.world_R_ee[rows], state.world_t_ee[rows]
        measured = quaternion_to_matrix(c.orientation[rows]), c.position[rows]
        if lay.frame:   # in the instrument frame: H_geom has the frame's (and target's) columns
            return residual_pose_in_frame(R, t, state.g, lay, problem.frame_origin, *measured)
        e, Hp = residual_pose(R, t, *measured)
        return e, Hp, no_geometry(e.shape + (lay.size,))

    def touches_geometry(self, layout):
        return bool(layout.frame)    # in F_-1 a pose measures the pose alone

    def factors(self, problem):
        import gtsam
        c, lay = problem.campaign, problem.layout
        out = []
        rows = np.flatnonzero(self.row_mask(c))
        for k, sigmas in zip(rows, self.factor_sigmas(problem, rows)):
            T, model = gtsam.Pose3(gtsam.Rot3(quaternion_to_matrix(c.orientation[k])), c.position[k]), diagonal(sigmas)
            out.append(make_pose_in_frame_factor(keys.pose(k), keys.GEOMETRY, T, lay, problem.frame_origin, model)
                       if lay.frame else make_pose_factor(keys.pose(k), T, model))
        return out

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        R_m, _ = measured_poses(world_R_ee, world_t_ee, frames)
        out = np.full(which.shape, np.nan)
        rows = which.any(axis=1)
        if noise is not None:
            R_m = R_m @ expmap(add_noise(np.zeros((len(R_m), 3)), rng, noise, "orientation"))
        out[rows] = matrix_to_quaternion(R_m[rows])
        return fill(which, out)


MEASUREMENT = Pose(
    name="pose", field="orientation", columns=("qw", "qx", "qy", "qz"), units="", bound=1e4,
    noise=(NoiseKey("orientation", 2e-5, "rad", "measured F_E orientation (per axis)"),), methods=(("pose", "4.1"),),
    label="orientation", display_units="µrad", display_scale=1e6, column_rank=2)
