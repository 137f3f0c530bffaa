"""U-joint encoder factor, §4.5: absolute angles ``θ1, θ2`` of chosen U-joints.

The angles (docs/model.md, "Measurement equations"): ``d = (T_k·B_i − A_i)/l_i``, ``d0 = R_0ᵀ d``,
``θ1 = atan2(−d0_y, d0_z)``, ``θ2 = asin(d0_x)``, so ``d0 = Rx(θ1)·Ry(θ2)·e_z``.
``R_0`` is built from ``A1, A2, An`` (``n`` legs), so those parameters enter every angle.

The unknowns this type declares are the zero offsets ``t<j>off<i>`` of the
angles, estimated only on request (``--encoder-offsets``): a reading is
``θ_j + t<j>off<i>``. They are held in ``robot.measured`` (0 when absent) and
in the robot file's top-level ``encoder_offsets = [[t1off1, t2off1], …]``, one
row per leg, written only when one of them is not zero.
"""
import math
from functools import lru_cache

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors._custom import geometry_columns, pose_geometry_factor, wrap_angle
from gcal.factors.measurement import Block, Measurement, add_noise, diagonal, fill
from gcal.model.file_values import matrix, rows_text
from gcal.factors.rod_frame import joint_angles
from gcal.model.lie import base_frame, normalize, skew

OFFSETS_KEY = "encoder_offsets"      # the robot file's key of the zero offsets


def _sigma_names(angles) -> tuple[str, ...]:
    """The campaign's σ column of each angle ``(leg, j)``: ``sigma_theta<j>_<leg>``."""
    return tuple("sigma_" + encoder_column(leg, j) for leg, j in angles)


def _measured(campaign, angles, rows) -> np.ndarray:
    """``(len(rows), len(angles))`` measured angles of a group."""
    return np.stack([campaign.encoders[rows, leg - 1, j - 1] for leg, j in angles], axis=-1)


@lru_cache(maxsize=8)
def _groups(mask_bytes: bytes, shape: tuple) -> list:
    """:meth:`Encoders.groups` of the ``(n, 2L)`` bool mask of measured angles, given as its bytes.

    Cached on the mask's content: the blocks are asked for at every step, and
    sorting the rows' patterns costs more than the rest of the encoder block.
    """
    mask = np.frombuffer(mask_bytes, dtype=bool).reshape(shape)
    measured = np.flatnonzero(mask.any(axis=1))
    if not measured.size:
        return []
    patterns, first, which = np.unique(mask[measured], axis=0, return_index=True, return_inverse=True)
    which = which.ravel()
    out = []
    for p in np.argsort(first):                    # in order of each group's first configuration
        rows = measured[which == p]
        rows.setflags(write=False)                 # shared by every call with this mask
        out.append((tuple((i // 2 + 1, i % 2 + 1) for i in np.flatnonzero(patterns[p])), rows))
    return out


def predict_ujoint_angles(world_R_ee, world_t_ee, base_p_a, ee_p_b, base_R0, H=None):
    """``(n, 2)`` angles ``[θ1, θ2]`` of one U-joint.

    ``base_p_a``, ``ee_p_b``: ``(3,)`` centres of that leg; ``base_R0`` ``(3, 3)``.
    ``H`` receives ``[dθ/dξ (n, 2, 6), dθ/dA (n, 2, 3), dθ/dB (n, 2, 3),
    dθ/dδ0 (n, 2, 3)]`` with ``δ0`` the body perturbation ``R_0·Exp(δ0)``.
    """
    p = world_R_ee @ ee_p_b + world_t_ee
    d, J_d = normalize(p - base_p_a)
    d0 = d @ base_R0                                   # R_0ᵀ d, (n, 3)
    theta = np.stack([np.arctan2(-d0[:, 1], d0[:, 2]), np.arcsin(np.clip(d0[:, 0], -1.0, 1.0))], axis=-1)
    if H is not None:
        n = d0.shape[0]
        d_theta_d0 = np.zeros((n, 2, 3))
        r2 = d0[:, 1] ** 2 + d0[:, 2] ** 2
        d_theta_d0[:, 0, 1] = -d0[:, 2] / r2
        d_theta_d0[:, 0, 2] = d0[:, 1] / r2
        d_theta_d0[:, 1, 0] = 1.0 / np.sqrt(np.maximum(1.0 - d0[:, 0] ** 2, 1e-300))
        d_theta_dp = d_theta_d0 @ base_R0.T @ J_d      # (n, 2, 3)
        d_p_dxi = np.concatenate([-world_R_ee @ skew(ee_p_b), world_R_ee], axis=-1)
        H[:] = [d_theta_dp @ d_p_dxi, -d_theta_dp, d_theta_dp @ world_R_ee, d_theta_d0 @ skew(d0)]
    return theta


def ujoint_geometry_jacobian(H, leg, frame_D, layout):
    """Scatter the ``A``, ``B`` and ``δ0`` Jacobians of one leg's angles into ``(n, m, P)``."""
    _, d_a, d_b, d_delta0 = H
    H_geom = geometry_columns(d_a.shape[1], d_a.shape[0], layout.size)
    H_geom[:, :, layout.base_slice(leg)] += d_a
    H_geom[:, :, layout.platform_slice(leg)] += d_b
    d_frame = d_delta0 @ frame_D                       # (n, m, 9) over A1, A2, An
    for j, frame_leg in enumerate(layout.frame_legs):
        H_geom[:, :, layout.base_slice(frame_leg)] += d_frame[:, :, 3 * j:3 * j + 3]
    return H_geom


def residual_encoders(world_R_ee, world_t_ee, g, layout, angles, measured, jacobians=True):
    """Error ``(n, m)`` = predicted + zero offset − measured, for ``angles`` = [(leg, j), …] (1-based).

    Returns ``(e, H_pose (n, m, 6), H_geom (n, m, P))``; with ``jacobians=False`` only ``e``.
    """
    base, platform = layout.base_points(g), layout.platform_points(g)
    R0, D = base_frame(base)
    n = world_R_ee.shape[0]
    e = np.empty((n, len(angles)))
    if jacobians:
        H_pose = np.empty((n, len(angles), 6))
        H_geom = geometry_columns(len(angles), n, layout.size)
    cache = {}
    for row, (leg, j) in enumerate(angles):
        if leg not in cache and not layout.leg_type.fixed_base_joint:
            cache[leg] = joint_angles(world_R_ee, world_t_ee, g, layout, leg - 1, jacobians)
        elif leg not in cache:
            H = [] if jacobians else None
            theta = predict_ujoint_angles(world_R_ee, world_t_ee, base[leg - 1], platform[leg - 1], R0, H)
            cache[leg] = (theta, H[0], ujoint_geometry_jacobian(H, leg - 1, D, layout)) if jacobians else (theta,)
        theta, *Hs = cache[leg]
        e[:, row] = theta[:, j - 1] - measured[:, row]
        if jacobians:
            H_pose[:, row] = Hs[0][:, j - 1]
            H_geom[:, row] = Hs[1][:, j - 1]
        k = layout.measured_index(offset_name(leg, j))
        if k is not None:
            e[:, row] += g[k]
            if jacobians:
                H_geom[:, row, k] = 1.0
    return (wrap_angle(e), H_pose, H_geom) if jacobians else wrap_angle(e)


def make_encoder_factor(pose_key, geometry_key, angles, measured, layout, noise_model):
    """Factor on (``Pose3``, geometry): the measured angles ``measured`` ``(m,)`` of ``angles``."""
    angles = tuple((int(leg), int(j)) for leg, j in angles)
    meas = np.asarray(measured, dtype=float)[None]

    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_encoders(R, t, g, layout, angles, meas))


def encoder_column(leg: int, angle: int) -> str:
    """CSV column of angle ``θ<angle>`` of U-joint ``leg`` (both 1-based), e.g. ``theta2_3``."""
    return f"theta{angle}_{leg}"


def offset_name(leg: int, angle: int) -> str:
    """Parameter name of the zero offset of angle ``θ<angle>`` of U-joint ``leg`` (both 1-based), e.g. ``t2off3``."""
    return f"t{angle}off{leg}"


def offset_names(angles) -> tuple[str, ...]:
    """The zero offsets of ``angles`` ``((leg, j), …)``, in that order."""
    return tuple(offset_name(leg, j) for leg, j in angles)


def robot_offsets(robot) -> np.ndarray:
    """``(n_legs, 2)`` zero offsets of ``θ1, θ2`` of every U-joint of ``robot`` (0 where it holds none)."""
    return np.array([[robot.measured.get(offset_name(leg, j), 0.0) for j in (1, 2)]
                     for leg in range(1, len(robot.base) + 1)])


class Encoders(Measurement):
    """Absolute U-joint angles ``theta<j>_<i>``; any subset of the angles on any configuration.

    ``campaign.measurements["encoders"]`` is ``(n, 2·n_legs)``: ``θ1, θ2`` of
    leg 1, then of leg 2, … (``Campaign.encoders`` shows it ``(n, n_legs, 2)``).
    """

    def csv_columns(self, n_legs):
        return tuple(encoder_column(i, j) for i in range(1, n_legs + 1) for j in (1, 2))

    def column_hint(self, n_legs):
        return "theta1_<i>/theta2_<i>"

    def column_bound(self, column):
        return np.pi if column.startswith("theta1_") else np.pi / 2   # θ1 = atan2(·), θ2 = asin(·)

    def row_mask(self, campaign):
        return np.isfinite(campaign.measurements[self.field]).any(axis=1)

    def equations_per_configuration(self, spec):
        return len(spec.encoders)

    def equations(self, campaign):
        return np.isfinite(campaign.measurements[self.field]).sum(axis=1)

    def describe(self, campaign):
        used = np.flatnonzero(np.isfinite(campaign.measurements[self.field]).any(axis=0))
        return "encoders " + ",".join(f"{i // 2 + 1}.{i % 2 + 1}" for i in used) if used.size else None

    def groups(self, campaign):
        """``[(angles ((leg, j), …), rows)]``: configurations grouped by which angles they measured."""
        mask = np.isfinite(campaign.measurements[self.field])
        return _groups(mask.tobytes(), mask.shape)

    def blocks(self, problem, state):
        c, R, t = problem.campaign, state.world_R_ee, state.world_t_ee
        out = []
        for angles, rows in self.groups(c):
            out.append(Block(self.name, rows, *residual_encoders(R[rows], t[rows], state.g, problem.layout, angles,
                                                                 _measured(c, angles, rows)), problem.noise.angle,
                             sigmas=self.block_sigmas(problem, rows, _sigma_names(angles))))
        return out

    def errors(self, problem, state):
        c, R, t = problem.campaign, state.world_R_ee, state.world_t_ee
        return [residual_encoders(R[rows], t[rows], state.g, problem.layout, angles, _measured(c, angles, rows),
                                  jacobians=False) for angles, rows in self.groups(c)]

    def factors(self, problem):
        c, out = problem.campaign, []
        for angles, rows in self.groups(c):
            for k, sigmas in zip(rows, self.factor_sigmas(problem, rows, _sigma_names(angles))):
                measured = [c.encoders[k, leg - 1, j - 1] for leg, j in angles]
                out.append(make_encoder_factor(keys.pose(k), keys.GEOMETRY, angles, measured, problem.layout,
                                               diagonal(sigmas)))
        return out

    def column_groups(self, n_legs):
        return tuple((c,) for c in self.csv_columns(n_legs))   # angles may be given one by one

    def noise_key(self):
        return "angle"          # the key the inclinometers introduce: one σ for every angle sensor

    def spec_mask(self, spec, n, n_legs):
        which = np.zeros((n, 2 * n_legs), dtype=bool)
        if self.fills(spec):
            which[:, [2 * (leg - 1) + j - 1 for leg, j in spec.encoders]] = True
        return which

    def spec_names(self, spec):
        return offset_names(spec.encoders) if spec.encoder_offsets else ()

    def campaign_names(self, campaign, optional=False):
        if not optional:
            return ()
        used = np.argwhere(np.isfinite(campaign.measurements[self.field]).any(axis=0).reshape(-1, 2))
        return offset_names((i + 1, j + 1) for i, j in used)

    def nominal_parameters(self, base, platform):
        return dict.fromkeys(offset_names((leg, j) for leg in range(1, len(base) + 1) for j in (1, 2)), 0.0)

    def read_robot_keys(self, data, n_legs):
        if OFFSETS_KEY not in data:
            return {}
        offsets = matrix(data[OFFSETS_KEY], OFFSETS_KEY, n_legs, ("θ1", "θ2"),
                         f" (one per leg: 'base' has {n_legs} rows)")
        if np.any(np.abs(offsets) > math.pi):
            raise GcalInputError("'encoder_offsets' must be angles within ±π rad")
        return {offset_name(i + 1, j + 1): float(offsets[i, j]) for i in range(n_legs) for j in (0, 1)}

    def robot_keys_toml(self, values, n_legs):
        offsets = [[values.get(offset_name(leg, j), 0.0) for j in (1, 2)] for leg in range(1, n_legs + 1)]
        return [f"{OFFSETS_KEY} = {rows_text(offsets)}"] if np.any(np.array(offsets) != 0) else []

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        """Angles plus the robot's zero offsets (:func:`robot_offsets`), wrapped to ``(−π, π]``.

        With noise the angles are drawn in the order of ``spec.encoders`` (a
        :class:`gcal.io.methods.MethodSpec`), else leg by leg.
        """
        n_legs = which.shape[1] // 2
        out = np.full(which.shape, np.nan)
        zero = robot_offsets(robot)
        if noise is not None:
            for leg, j in spec.encoders:
                theta = robot_joint_angles(robot, world_R_ee, world_t_ee, leg - 1)[:, j - 1]
                out[:, 2 * (leg - 1) + j - 1] = wrap_angle(add_noise(theta + zero[leg - 1, j - 1],
                                                                     rng, noise, "angle"))
            return fill(which, out)
        mask = which.reshape(-1, n_legs, 2)
        for i in np.flatnonzero(mask.any(axis=(0, 2))):
            rows = np.flatnonzero(mask[:, i].any(axis=1))
            theta = robot_joint_angles(robot, world_R_ee[rows], world_t_ee[rows], i)
            out[rows, 2 * i:2 * i + 2] = wrap_angle(theta + zero[i])
        return fill(which, out)


def robot_joint_angles(robot, world_R_ee, world_t_ee, leg):
    """``(n, 2)`` angles of leg ``leg``'s (0-based) base-side U-joint on ``robot`` at the poses."""
    if robot.leg_type.fixed_base_joint:
        R0, _ = base_frame(robot.base)
        return predict_ujoint_angles(world_R_ee, world_t_ee, robot.base[leg], robot.platform[leg], R0)
    layout = robot.layout()
    return joint_angles(world_R_ee, world_t_ee, robot.vector(layout), layout, leg, jacobians=False)[0]


MEASUREMENT = Encoders(
    name="encoder", field="encoders", columns=tuple(encoder_column(i, j) for i in range(1, 7) for j in (1, 2)),
    units="rad", bound=np.pi, noise=(), methods=(("encoders", "4.5"),), label="encoder angles",
    display_units="µrad", display_scale=1e6, column_rank=5, robot_keys=(OFFSETS_KEY,))
