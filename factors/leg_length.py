"""Leg-reading factor: the reading the closure ``‖A_i(s) − T_k·B_i‖ = ℓ_i(s)`` predicts, minus the measured one.

For ``ups`` legs it is eq. 1, ``‖A_i − T_k·B_i‖ − qoff_i − q_i``, and its geometry rows are the paper's
eq. 8. For other leg types (:mod:`gcal.model.legs`) the prediction is the type's closed-form reading and
its Jacobians the closure's implicit derivatives. It ties each unknown platform pose ``T_k`` to the
geometry; with six exact readings it plays the part of the direct kinematic model (with more, the
readings over-determine the pose).
"""
import numpy as np

from gcal.factors import keys
from gcal.factors._custom import geometry_columns, pose_geometry_factor
from gcal.factors.measurement import Block, Measurement, NoiseKey, diagonal, in_chunks
from gcal.model.lie import wrap_angle


def predict_leg_readings(world_R_ee, world_t_ee, base_p_a, ee_p_b, offset, H=None):
    """Predicted readings ``q_i = ‖A_i − R·B_i − t‖ − qoff_i``, shape ``(n, L)``.

    ``world_R_ee`` ``(n, 3, 3)``, ``world_t_ee`` ``(n, 3)``, ``base_p_a`` and
    ``ee_p_b`` ``(L, 3)``, ``offset`` ``(L,)``. If ``H`` is a list it receives
    ``[dq/dξ (n, L, 6), dq_i/dA_i (n, L, 3), dq_i/dB_i (n, L, 3)]``;
    ``dq_i/dqoff_i = −1``.
    """
    p = np.swapaxes(world_R_ee @ np.asarray(ee_p_b).T, 1, 2) + world_t_ee[:, None, :]
    v = base_p_a - p
    length = np.sqrt(np.einsum("nli,nli->nl", v, v))
    if H is not None:
        u = v / length[..., None]
        uR = u @ world_R_ee
        d_xi = np.concatenate([np.cross(uR, ee_p_b), -uR], axis=-1)       # uᵀR[b]× = (Rᵀu × b)ᵀ
        H[:] = [d_xi, u, -uR]
    return length - offset


def leg_columns(layout) -> np.ndarray:
    """``(L, k)`` the geometry columns a leg's reading depends on: ``A_i``, ``B_i``, ``qoff_i``, its own parameters."""
    extra = len(layout.leg_type.extra) if layout.architecture != "ups" else 0
    idx = np.arange(layout.size)
    return np.array([np.r_[idx[layout.base_slice(i)], idx[layout.platform_slice(i)], layout.offset_index(i),
                           [layout.leg_parameter_index(j, i) for j in range(extra)]]
                     for i in range(layout.n_legs)], dtype=int)


def predict_closure_readings(world_R_ee, world_t_ee, g, layout, H=None):
    """The readings ``(n, L)`` that legs of ``layout.leg_type`` give at the poses; angles wrapped.

    If ``H`` is a list it receives ``[dq/dξ (n, L, 6), values (n, L, k)]``, the non-zeros of the
    geometry Jacobian at the columns :func:`leg_columns`.
    """
    legs, x, b = layout.leg_type, layout.leg_parameters(g), layout.platform_points(g)
    p = np.swapaxes(world_R_ee @ b.T, 1, 2) + world_t_ee[:, None, :]
    Hq = [] if H is not None else None
    q = legs.reading(layout.base_points(g), x, layout.offsets(g), p, Hq)
    if H is not None:
        d_p, d_a, d_x = Hq
        wR = d_p @ world_R_ee                                              # dq/dp·R
        d_xi = np.concatenate([-np.cross(wR, b), wR], axis=-1)             # dp/dξ = [−R[b]×, R]
        H[:] = [d_xi, np.concatenate([d_a, wR, np.full(q.shape + (1,), -1.0), d_x], axis=-1)]
    return q


PAIR_WEIGHT = 10.0
# The two rods of one carriage (a delta's parallelogram) must close at the same carriage position: their
# predicted readings' difference is a row weighted PAIR_WEIGHT times a reading, a constraint to 1/10 of the
# reading noise; a penalty's bias goes as PAIR_WEIGHT⁻² (1e-2 of σ at most). Stiffer penalties make a curved
# valley that Levenberg-Marquardt follows slowly: a delta's 60-position campaign took 411 iterations at 1000,
# 59 at 100 and 6 at 10, with the same estimate to 1e-9 m (σ about 1e-4 m) and χ² 188.20 against 188.18.


def paired_rows(x):
    """Legs ``2c``, ``2c + 1`` on one actuator: rows ``(x_2c + x_2c+1)/2`` and ``PAIR_WEIGHT·(x_2c − x_2c+1)``.

    ``x`` ``(n, L, …)``: errors or their Jacobians. The first is the carriage's one reading (its noise counted
    once), the second the constraint that both rods close at the same carriage position.
    """
    a, b = x[:, 0::2], x[:, 1::2]
    out = np.empty_like(x)
    out[:, 0::2] = 0.5 * (a + b)
    out[:, 1::2] = PAIR_WEIGHT * (a - b)
    return out


def shared_readings(q):
    """``(n, L)``: each actuator's one reading (the first of its two legs' columns) on both its legs."""
    return np.repeat(q[:, 0::2], 2, axis=1)


def leg_block_columns(layout) -> np.ndarray:
    """``(L, k)`` the geometry columns of each row of the leg block: :func:`leg_columns`, or for an actuator
    driving two rods both legs' columns on both of its :func:`paired_rows` (``(L, 2k)``)."""
    cols = leg_columns(layout)
    if layout.architecture == "ups" or layout.leg_type.rods_per_actuator != 2:
        return cols
    return np.repeat(np.concatenate([cols[0::2], cols[1::2]], axis=1), 2, axis=0)


def _paired_values(values):
    """:func:`paired_rows` of the legs' geometry non-zeros ``(n, L, k)``, at :func:`leg_block_columns`."""
    a, b = values[:, 0::2], values[:, 1::2]
    out = np.empty(values.shape[:2] + (2 * values.shape[2],))
    out[:, 0::2] = np.concatenate([0.5 * a, 0.5 * b], axis=-1)
    out[:, 1::2] = np.concatenate([PAIR_WEIGHT * a, -PAIR_WEIGHT * b], axis=-1)
    return out


def compact_leg_readings(world_R_ee, world_t_ee, g, layout, q):
    """Error ``(n, L)`` = predicted − measured readings (wrapped for angles), ``H_pose``, and the geometry
    Jacobian's non-zeros ``(n, L, k)`` at the columns :func:`leg_block_columns`.

    For a leg type whose actuator drives two rods (``rods_per_actuator == 2``) the rows are
    :func:`paired_rows` of the legs' errors at the actuator's one reading.
    """
    if layout.architecture != "ups":
        H = []
        if layout.leg_type.rods_per_actuator == 2:
            e = predict_closure_readings(world_R_ee, world_t_ee, g, layout, H) - shared_readings(q)
            return paired_rows(e), paired_rows(H[0]), _paired_values(H[1])
        e = predict_closure_readings(world_R_ee, world_t_ee, g, layout, H) - q
        return (wrap_angle(e) if layout.leg_type.angular else e), H[0], H[1]
    H = []
    e = predict_leg_readings(world_R_ee, world_t_ee, layout.base_points(g), layout.platform_points(g),
                             layout.offsets(g), H) - q
    d_xi, d_a, d_b = H
    return e, d_xi, np.concatenate([d_a, d_b, np.full(e.shape + (1,), -1.0)], axis=-1)


def residual_leg_readings(world_R_ee, world_t_ee, g, layout, q):
    """Error ``(n, L)`` = predicted − measured readings (wrapped for angles), with ``H_pose`` and the dense ``H_geom``."""
    e, d_xi, values = compact_leg_readings(world_R_ee, world_t_ee, g, layout, q)
    cols = leg_block_columns(layout)
    H_geom = geometry_columns(layout.n_legs, e.shape[0], layout.size)
    for i in range(layout.n_legs):
        np.add.at(H_geom[:, i], (slice(None), cols[i]), values[:, i])    # a column named twice adds up
    return e, d_xi, H_geom


def make_leg_length_factor(pose_key, geometry_key, q, layout, noise_model):
    """Factor on (``Pose3``, geometry ``Vector``) for one configuration's readings ``q`` ``(L,)``."""
    q = np.asarray(q, dtype=float)[None]

    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_leg_readings(R, t, g, layout, q))


class LegReadings(Measurement):
    """The prismatic readings ``q1 … q6``: on every configuration, and what ties each pose to the geometry.

    ``Campaign.q`` holds them (not ``measurements``); simulation computes them
    with :func:`gcal.model.kinematics.readings`.
    """

    def csv_columns(self, n_legs):
        return tuple(f"q{i}" for i in range(1, n_legs + 1))

    def column_hint(self, n_legs):
        return f"q1…q{n_legs}"

    def row_mask(self, campaign):
        return np.ones(campaign.n, dtype=bool)

    def equations(self, campaign):
        return np.full(campaign.n, campaign.q.shape[1])

    def describe(self, campaign):
        return None

    def blocks(self, problem, state):
        lay, g = problem.layout, state.g
        legs = in_chunks(lambda R, t, q: compact_leg_readings(R, t, g, lay, q),
                         state.world_R_ee, state.world_t_ee, problem.campaign.q)
        rows = np.arange(problem.campaign.n)
        return [Block(self.name, rows, *legs, problem.noise.q, sigmas=self.block_sigmas(problem, rows),
                      geom_cols=leg_block_columns(lay), n_geom=lay.size)]

    def errors(self, problem, state):
        lay = problem.layout
        if lay.architecture != "ups":
            q = problem.campaign.q
            if lay.leg_type.rods_per_actuator == 2:
                return [paired_rows(predict_closure_readings(state.world_R_ee, state.world_t_ee, state.g, lay)
                                    - shared_readings(q))]
            e = predict_closure_readings(state.world_R_ee, state.world_t_ee, state.g, lay) - q
            return [wrap_angle(e) if lay.leg_type.angular else e]
        e = predict_leg_readings(state.world_R_ee, state.world_t_ee, lay.base_points(state.g),
                                 lay.platform_points(state.g), lay.offsets(state.g)) - problem.campaign.q
        return [e]

    def factors(self, problem):
        c = problem.campaign
        sigmas = self.factor_sigmas(problem, np.arange(c.n))
        return [make_leg_length_factor(keys.pose(k), keys.GEOMETRY, c.q[k], problem.layout, diagonal(sigmas[k]))
                for k in range(c.n)]

    def fills(self, spec):
        return True


MEASUREMENT = LegReadings(
    name="q", field=None, columns=tuple(f"q{i}" for i in range(1, 7)), units="m", bound=1e4,
    noise=(NoiseKey("q", 2e-6, "m", "prismatic leg readings"),), methods=(),
    label="leg readings q", display_units="µm", display_scale=1e6, column_rank=0)
