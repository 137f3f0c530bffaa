"""Platform position factor, §4.2 eq. 10: ``T_k.translation() − p = 0``.

The measured point is the origin of ``F_E`` (a laser-tracker reflector). In
the paper's convention it is measured in ``F_-1`` and the factor does not
touch the geometry. Measured by an instrument in its own frame, the point is
``instrument_T_base · T_k · t_T`` (see :mod:`gcal.estimation.frame`), with ``t_T`` the
origin of the measured target frame in ``F_E`` (0 unless a campaign's full
poses estimate a target frame: then its positions are of that target too),
and the factor also depends on the frames' chart parameters in the geometry
vector.
"""
import numpy as np

from gcal.factors import keys
from gcal.factors._custom import (custom_factor, frame_jacobian, frame_of, no_geometry, pose_arrays,
                                  pose_geometry_factor)
from gcal.factors.measurement import Measurement, NoiseKey, add_noise, diagonal, fill
from gcal.model.lie import skew


def predict_position(world_R_ee, world_t_ee, H=None):
    """Position of the ``F_E`` origin, ``(n, 3)``; ``H`` receives ``[d/dξ (n, 3, 6)]``."""
    if H is not None:
        d_xi = np.zeros(world_R_ee.shape[:1] + (3, 6))
        d_xi[:, :, 3:] = world_R_ee
        H[:] = [d_xi]
    return world_t_ee


def residual_position(world_R_ee, world_t_ee, world_p_measured):
    """Error ``(n, 3)`` = predicted − measured, and ``H_pose (n, 3, 6)`` (measurements in ``F_-1``)."""
    H = []
    e = predict_position(world_R_ee, world_t_ee, H) - world_p_measured
    return e, H[0]


def predict_instrument_position(instrument_R_base, instrument_t_base, world_R_ee, world_t_ee, ee_R_target,
                                ee_t_target, H=None):
    """The target's origin as the instrument measures it, ``R_I·(R_k·t_T + t_k) + t_I``, ``(n, 3)`` m.

    ``instrument_R_base``, ``ee_R_target`` ``(3, 3)``; ``instrument_t_base``,
    ``ee_t_target`` ``(3,)``. ``H`` receives ``[d/dξ, d/dζ_I, d/dζ_T]``, each
    ``(n, 3, 6)``, with ``ζ = [ω, v]`` the body perturbations
    ``instrument_T_base·Exp(ζ_I)`` and ``ee_T_target·Exp(ζ_T)``.
    """
    q = world_R_ee @ ee_t_target + world_t_ee                  # the target's origin in F_-1
    p = q @ instrument_R_base.T + instrument_t_base
    if H is not None:
        n = world_R_ee.shape[0]
        R_IP = instrument_R_base @ world_R_ee
        d_xi = np.concatenate([-R_IP @ skew(ee_t_target), R_IP], axis=-1)
        d_zeta = np.concatenate([-instrument_R_base @ skew(q), np.broadcast_to(instrument_R_base, (n, 3, 3))], axis=-1)
        d_target = np.concatenate([np.zeros((n, 3, 3)), R_IP @ ee_R_target], axis=-1)
        H[:] = [d_xi, d_zeta, d_target]
    return p


def residual_position_in_frame(world_R_ee, world_t_ee, g, layout, origin, instrument_p_measured):
    """Error ``(n, 3)`` of positions measured in the instrument frame, with ``H_pose`` and ``H_geom (n, 3, P)``.

    ``origin``: the :class:`gcal.model.lie.Frames` of the charts; the frames
    are ``origin`` moved by ``g[layout.frame_slice]`` and ``g[layout.target_slice]``.
    """
    (R_I, t_I, C_I), (R_T, t_T, C_T) = frame_of(layout, g, origin)
    H = []
    e = predict_instrument_position(R_I, t_I, world_R_ee, world_t_ee, R_T, t_T, H) - instrument_p_measured
    return e, H[0], frame_jacobian(layout, 3, H[1], C_I, H[2], C_T)


def make_position_factor(pose_key, world_p_measured, noise_model):
    """Factor on one ``Pose3``; ``world_p_measured`` ``(3,)`` metres in ``F_-1``."""
    p = np.asarray(world_p_measured, dtype=float)[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose = residual_position(R, t, p)
        return e, (H_pose,)

    return custom_factor(noise_model, (pose_key,), evaluate)


def make_position_in_frame_factor(pose_key, geometry_key, instrument_p_measured, layout, origin, noise_model):
    """Factor on (``Pose3``, geometry): ``instrument_p_measured`` ``(3,)`` m in the instrument frame."""
    p = np.asarray(instrument_p_measured, dtype=float)[None]

    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_position_in_frame(R, t, g, layout, origin, p))


def measured_poses(world_R_ee, world_t_ee, frames=None):
    """The poses an instrument measures, ``instrument_T_base·T_k·ee_T_target`` (``frames``), or ``T_k`` itself."""
    if frames is None:
        return world_R_ee, world_t_ee
    R_I, t_I = frames.instrument_R_base, frames.instrument_t_base
    R_m, t_m = world_R_ee @ frames.ee_R_target, world_R_ee @ frames.ee_t_target + world_t_ee
    return R_I @ R_m, t_m @ R_I.T + t_I


class Position(Measurement):
    """Measured ``F_E`` origin (or target origin in an instrument frame) where no orientation is measured."""

    def row_mask(self, campaign):
        return campaign.has_position & ~campaign.has_pose

    def residual(self, problem, state, rows):
        lay = problem.layout
        R, t, measured = state.world_R_ee[rows], state.world_t_ee[rows], problem.campaign.position[rows]
        if lay.frame:
            return residual_position_in_frame(R, t, state.g, lay, problem.frame_origin, measured)
        e, Hp = residual_position(R, t, measured)
        return e, Hp, no_geometry(e.shape + (lay.size,))

    def touches_geometry(self, layout):
        return bool(layout.frame)    # in F_-1 a position measures the pose alone

    def factors(self, problem):
        c, lay = problem.campaign, problem.layout
        rows = np.flatnonzero(self.row_mask(c))
        models = [diagonal(s) for s in self.factor_sigmas(problem, rows)]
        if lay.frame:
            return [make_position_in_frame_factor(keys.pose(k), keys.GEOMETRY, c.position[k], lay,
                                                  problem.frame_origin, model) for k, model in zip(rows, models)]
        return [make_position_factor(keys.pose(k), c.position[k], model) for k, model in zip(rows, models)]

    def fills(self, spec):
        return spec.method in ("pose", "position")   # a full pose is a position and an orientation

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        _, t_m = measured_poses(world_R_ee, world_t_ee, frames)
        return fill(which, add_noise(t_m, rng, noise, "position"))


MEASUREMENT = Position(
    name="position", field="position", columns=("px", "py", "pz"), units="m", bound=1e4,
    noise=(NoiseKey("position", 1e-5, "m", "measured F_E origin (laser tracker)"),), methods=(("position", "4.2"),),
    label="position", display_units="µm", display_scale=1e6, column_rank=1)
