"""Several reflectors on the platform: ``p_jk = R_I·(R_k·e_j + t_k) + t_I`` (m), their measured positions.

A laser tracker measures the centre of each reflector ``j`` (1 … at most
:data:`MAX_REFLECTORS`) fixed on the platform, at ``e_j`` in ``F_E``; each
reflector's position is three extra unknowns of the geometry
(``r<j>_x r<j>_y r<j>_z``), placed among the method parameters. A
configuration measures any of them (CSV columns ``r<j>_px r<j>_py r<j>_pz``,
metres, given together or left empty). The reflectors are those with columns
in the campaign, named by their number (``r1, r2, r4`` are three reflectors);
at least three, each measured at some configuration, and not all on one line:
then the positions alone give the full pose. A simulated method measures
``r1 … rN`` (:class:`gcal.io.methods.MethodSpec` ``reflectors``).

In ``F_-1`` (the paper's convention, ``--frame base``) ``R_I = I, t_I = 0``;
measured by an instrument in its own frame (``--frame estimate``), the
instrument's chart parameters (:mod:`gcal.estimation.frame`) enter as for a
measured position. Nominal reflector positions come from the robot file's
table ``[reflectors]`` (``r1 = [x, y, z]`` … in ``F_E``); left out, reflector
``j`` sits 2 cm above an S-joint centre: legs 1, 3, 5, … then 2, 4, 6, …, and
2 cm higher for each further round of the legs.

The reflectors' unknown positions absorb a rigid motion of ``F_E``: moving
every ``e_j`` and every ``B_i`` by ``D⁻¹`` and every pose by ``·D`` changes
no reading. So the method identifies six parameters fewer than the full
pose would, plus the ``3·N`` reflector coordinates.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors._custom import add_drift, frame_jacobian, frame_of, pose_geometry_factor, rows_clock
from gcal.factors.ball_bar import checked_point
from gcal.factors.measurement import Block, Measurement, Parameter, add_noise, diagonal, fill
from gcal.model.lie import skew

MIN_REFLECTORS = 3      # fewer do not give the pose from positions alone
DEFAULT_REFLECTORS = 3  # what a simulated method measures unless told
MAX_REFLECTORS = 12     # the columns a campaign may have: r1 … r12
HEIGHT = 0.02       # m: the default reflector's height above its S-joint centre, along z of F_E
COLLINEAR = 1e-6    # the reflectors are on one line when their spread across it is below this fraction of it
NUMBERS = range(1, MAX_REFLECTORS + 1)


def reflector_names(j: int) -> tuple[str, str, str]:
    """The geometry names of reflector ``j`` (1-based): ``e_j`` in ``F_E``, m."""
    return (f"r{j}_x", f"r{j}_y", f"r{j}_z")


def reflector_columns(j: int) -> tuple[str, str, str]:
    """The campaign columns of reflector ``j`` (1-based)."""
    return (f"r{j}_px", f"r{j}_py", f"r{j}_pz")


def predict_reflector(instrument_R_base, instrument_t_base, world_R_ee, world_t_ee, ee_p_reflector, H=None):
    """The reflector's position as measured, ``R_I·(R_k·e + t_k) + t_I``, ``(n, 3)`` m.

    ``instrument_R_base (3, 3)``, ``instrument_t_base (3,)``, ``world_R_ee
    (n, 3, 3)``, ``world_t_ee (n, 3)``, ``ee_p_reflector (3,)``. ``H``
    receives ``[d/dξ (n, 3, 6), d/dζ_I (n, 3, 6), d/de (n, 3, 3)]``, with
    ``ξ = [ω, v]`` the pose's right perturbation and ``ζ_I`` the body
    perturbation ``instrument_T_base·Exp(ζ_I)``.
    """
    q = world_R_ee @ ee_p_reflector + world_t_ee                  # the reflector in F_-1
    p = q @ instrument_R_base.T + instrument_t_base
    if H is not None:
        n = world_R_ee.shape[0]
        R_IP = instrument_R_base @ world_R_ee
        d_xi = np.concatenate([-R_IP @ skew(ee_p_reflector), R_IP], axis=-1)
        d_zeta = np.concatenate([-instrument_R_base @ skew(q), np.broadcast_to(instrument_R_base, (n, 3, 3))],
                                axis=-1)
        H[:] = [d_xi, d_zeta, R_IP]
    return p


def residual_reflector(world_R_ee, world_t_ee, g, layout, origin, j, measured, clock=None):
    """Error ``(n, 3)`` = predicted − measured position of reflector ``j``, ``H_pose (n, 3, 6)``, ``H_geom (n, 3, P)``.

    ``origin``: the :class:`gcal.model.lie.Frames` of the charts (used when ``layout.frame``).
    ``clock``: ``(n,)`` drift clock of the rows, with ``layout.drift`` (:func:`gcal.factors._custom.add_drift`).
    """
    (R_I, t_I, C_I), _ = frame_of(layout, g, origin)
    idx = layout.indices(reflector_names(j))
    H = []
    e = predict_reflector(R_I, t_I, world_R_ee, world_t_ee, g[idx], H) - measured
    n = e.shape[0]
    H_geom = frame_jacobian(layout, 3, H[1], C_I, np.zeros((n, 3, 6)), None)
    H_geom[:, :, idx] = H[2]
    e, H_geom = add_drift(layout, g, np.zeros(n) if clock is None else clock, e, H_geom)
    return e, H[0], H_geom


def make_reflector_factor(pose_key, geometry_key, j, measured, layout, origin, noise_model, tau=0.0):
    """Factor on (``Pose3``, geometry) for reflector ``j``'s measured position ``measured`` ``(3,)`` m at clock ``tau``."""
    p, clock = np.asarray(measured, dtype=float)[None], np.array([float(tau)])
    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_reflector(R, t, g, layout, origin, j, p, clock))


class Reflectors(Measurement):
    """The measured positions of the reflectors, each where it was measured."""

    def _columns(self, j):
        return slice(3 * (j - 1), 3 * j)

    def measured_mask(self, campaign) -> np.ndarray:
        """``(n, MAX_REFLECTORS)`` bool: reflector ``j`` measured at configuration ``k``."""
        v = campaign.measurements[self.field]
        # finite together: the sum of three finite coordinates (bounded positions) is finite, of any NaN or
        # inf not; nine times faster than a reduction over the last axis of (n, MAX_REFLECTORS, 3), and every
        # calibration asks for it often
        return np.isfinite(v[:, 0::3] + v[:, 1::3] + v[:, 2::3])

    def measured(self, campaign) -> tuple[int, ...]:
        """The numbers ``j`` of the reflectors ``campaign`` measures somewhere, ascending."""
        return tuple(int(j) + 1 for j in np.flatnonzero(self.measured_mask(campaign).any(axis=0)))

    def row_mask(self, campaign):
        return self.measured_mask(campaign).any(axis=1)

    def equations(self, campaign):
        return 3 * self.measured_mask(campaign).sum(axis=1)

    def equations_per_configuration(self, spec):
        return 3 * spec.reflectors

    def column_groups(self, n_legs):
        return tuple(reflector_columns(j) for j in NUMBERS)

    def column_hint(self, n_legs):
        return "r<j>_px r<j>_py r<j>_pz (j = 1 … 12)"

    def check_given(self, values, given, where):
        """The reflectors with columns in a file: at least three, each measured at some configuration."""
        numbers = sorted({int(c[1:].split("_")[0]) for c in given})
        if not numbers:
            return
        measured = np.all(np.isfinite(values.reshape(len(values), MAX_REFLECTORS, 3)), axis=2).any(axis=0)
        never = [j for j in numbers if not measured[j - 1]]
        if never:
            raise GcalInputError(f"{where}: reflector r{never[0]} ({', '.join(reflector_columns(never[0]))}) is "
                                 "measured at no configuration; remove its columns")
        check_count(len(numbers), f"{where}: columns for reflectors {', '.join(f'r{j}' for j in numbers)}")

    def campaign_names(self, campaign, optional=False):
        return tuple(n for j in self.measured(campaign) for n in reflector_names(j))

    def spec_names(self, spec):
        return tuple(n for j in range(1, spec.reflectors + 1) for n in reflector_names(j))

    def spec_mask(self, spec, n, n_legs):
        return np.repeat(np.arange(MAX_REFLECTORS) < (spec.reflectors if self.fills(spec) else 0), 3)[None] \
            .repeat(n, axis=0)

    def noise_key(self):
        return "position"       # the tracker's σ of a measured point, as for the F_E origin

    def _rows(self, campaign):
        mask = self.measured_mask(campaign)
        return [(j, np.flatnonzero(mask[:, j - 1])) for j in self.measured(campaign)]

    def blocks(self, problem, state):
        c, out = problem.campaign, []
        for j, rows in self._rows(c):
            measured = c.measurements[self.field][rows, self._columns(j)]
            out.append(Block(self.name, rows, *residual_reflector(state.world_R_ee[rows], state.world_t_ee[rows],
                                                                  state.g, problem.layout, problem.frame_origin, j,
                                                                  measured, rows_clock(problem, rows)),
                             problem.noise.position,
                             sigmas=self.block_sigmas(problem, rows, _sigma_names(j))))
        return out

    def factors(self, problem):
        c, out = problem.campaign, []
        for j, rows in self._rows(c):
            clock, sigmas_of = rows_clock(problem, rows), self.factor_sigmas(problem, rows, _sigma_names(j))
            for k, tau, sigmas in zip(rows, clock, sigmas_of):
                out.append(make_reflector_factor(keys.pose(k), keys.GEOMETRY, j,
                                                 c.measurements[self.field][k, self._columns(j)], problem.layout,
                                                 problem.frame_origin, diagonal(sigmas), tau))
        return out

    def nominal_parameters(self, base, platform):
        n = len(platform)
        order = list(range(0, n, 2)) + list(range(1, n, 2))      # legs 1, 3, 5, … then 2, 4, 6, …
        out = {}
        for j in NUMBERS:
            rounds, leg = divmod(j - 1, n)
            out |= dict(zip(reflector_names(j), platform[order[leg]] + [0.0, 0.0, HEIGHT * (1 + rounds)]))
        return out

    def read_robot_table(self, table, where):
        allowed = {f"r{j}" for j in NUMBERS}
        if not isinstance(table, dict) or set(table) - allowed:
            raise GcalInputError(f"{where} must hold only r1 … r{MAX_REFLECTORS} = [x, y, z] (m, in F_E)")
        values = {}
        for key in sorted(table, key=lambda k: int(k[1:])):
            values |= dict(zip(reflector_names(int(key[1:])), checked_point(table[key], f"{where} {key!r}")))
        return values

    def robot_table_toml(self, values):
        lines = [f"r{j} = [{', '.join(repr(float(values[n])) for n in reflector_names(j))}]"
                 for j in NUMBERS if all(n in values for n in reflector_names(j))]
        return "\n".join([f"[{self.robot_table}]"] + lines) if lines else ""

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        """The reflectors ``which`` asks for, in the instrument frame of ``frames`` (its target frame is not used)."""
        values = self.values(robot)
        R_I, t_I = (np.eye(3), np.zeros(3)) if frames is None else (frames.instrument_R_base, frames.instrument_t_base)
        p = np.full((len(world_R_ee), 3 * MAX_REFLECTORS), np.nan)
        for j in NUMBERS:
            if which[:, self._columns(j)].any():
                p[:, self._columns(j)] = predict_reflector(R_I, t_I, world_R_ee, world_t_ee,
                                                           np.array([values[n] for n in reflector_names(j)]))
        return fill(which, add_noise(p, rng, noise, "position"))


def check_count(n: int, what: str) -> None:
    """Refuse ``n`` reflectors outside ``MIN_REFLECTORS … MAX_REFLECTORS``; ``what`` names where they come from."""
    if not MIN_REFLECTORS <= n <= MAX_REFLECTORS:
        raise GcalInputError(f"{what}: {n} reflector{'s' * (n != 1)}, but the pose needs at least {MIN_REFLECTORS} "
                             f"(and gcal takes at most {MAX_REFLECTORS})")


def placed(robot) -> tuple[int, ...]:
    """The numbers ``j`` of the reflectors ``robot``'s file places (its ``[reflectors]`` table), ascending."""
    return tuple(sorted({int(n[1:].split("_")[0]) for n in robot.measured if n in _ALL_NAMES}))


def check_robot_and_campaign(robot, campaign) -> None:
    """Refuse a campaign whose reflectors cannot give the pose on ``robot``, or that ``robot`` places otherwise.

    At least three reflectors measured; when the robot file places reflectors
    (``[reflectors]``), the same ones as the campaign measures; their nominal
    positions not all on one line.
    """
    numbers = MEASUREMENT.measured(campaign)
    if not numbers:
        return
    check_count(len(numbers), "the campaign measures " + ", ".join(f"r{j}" for j in numbers))
    where = placed(robot)
    if where and where != numbers:
        raise GcalInputError(f"robot {robot.name!r} places reflectors {', '.join(f'r{j}' for j in where)} in "
                             f"[reflectors], the campaign measures {', '.join(f'r{j}' for j in numbers)} (a simulated one: "
                             "--reflectors): give the same reflectors in both (or leave the table out for the "
                             "default places)")
    values = MEASUREMENT.values(robot)
    points = np.array([[values[n] for n in reflector_names(j)] for j in numbers])
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if s[1] <= COLLINEAR * s[0]:
        raise GcalInputError(f"robot {robot.name!r}: the nominal reflectors {', '.join(f'r{j}' for j in numbers)} "
                             "lie on one line, so their positions cannot give the platform's rotation about it; "
                             "place at least three off one line in [reflectors]")


def _sigma_names(j):
    return tuple("sigma_" + c for c in reflector_columns(j))


def registration_points(robot, campaign, world_R_ee, world_t_ee, rows):
    """``(nominal (m, 3), measured (m, 3))``: every measured reflector at ``rows``, as ``robot`` puts it in ``F_-1``.

    ``world_R_ee``, ``world_t_ee``: ``robot``'s poses at ``rows``; for a rigid registration of the instrument frame.
    """
    values = MEASUREMENT.values(robot)
    mask = MEASUREMENT.measured_mask(campaign)[rows]
    data = campaign.measurements[MEASUREMENT.field][rows].reshape(len(rows), MAX_REFLECTORS, 3)
    nominal, measured = [], []
    for j in MEASUREMENT.measured(campaign):
        e = np.array([values[n] for n in reflector_names(j)])
        at = mask[:, j - 1]
        nominal.append(world_R_ee[at] @ e + world_t_ee[at])
        measured.append(data[at, j - 1])
    return np.concatenate(nominal), np.concatenate(measured)


MEASUREMENT = Reflectors(
    name="reflectors", field="reflectors",
    columns=tuple(c for j in NUMBERS for c in reflector_columns(j)), units="m", bound=1e4,
    noise=(), methods=(("reflectors", ""),), label="reflector positions", display_units="µm", display_scale=1e6,
    column_rank=7,
    parameters=tuple(Parameter(n, "m", f"reflector {j} on the platform, in F_E")
                     for j in NUMBERS for n in reflector_names(j)),
    robot_table="reflectors")
_ALL_NAMES = frozenset(MEASUREMENT.layout_names())
