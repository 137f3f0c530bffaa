"""Which configurations to measure: optimal experiment design on the predicted covariance.

A plan picks ``N`` configurations out of a pool of candidates (sampled in the
workspace, or read from a file) so that the covariance that
:func:`gcal.calibrate.calibrate` would report is as small as a criterion says.
docs/planning.md defines the criteria and gives their references.

Information (scaled, whitened): every candidate ``k`` gives a square-root
information ``F_k`` ``(r, b + L)`` on the ``b`` identifiable parameters and the
``L`` lock variables, with its pose eliminated (the Schur complement of the
pose block: ``F_kᵀF_k = A_gᵀ(I − P_pose)A_g`` of its whitened rows, leg
readings included as noisy measurements, exactly the graph calibrate solves).
The geometry columns are divided by a prior scale (1 mm for lengths, 1 mrad
for angles), so every parameter is counted in units of the error it is
expected to have. The information of a design is ``M = Σ F_kᵀF_k``; lock
variables are shared by the configurations of their lock set, so they are
kept in ``M`` and marginalised when a criterion is evaluated:
the covariance of the geometry is the top-left ``b × b`` block of ``M⁻¹``.

Search: a greedy D-optimal start from a small ridge, then exchange passes
(Fedorov's exchange, the modified form of Cook & Nachtsheim): each design
point in turn is removed and the best candidate put in its place, until a pass
changes nothing. ``C = M⁻¹`` and ``G_k = F_k C`` of every candidate are kept
up to date by rank-r Sherman-Morrison-Woodbury updates, so a scan of the whole
pool costs ``O(K r² (b+L))`` and nothing is refactored per candidate.
"""
import csv
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcal.campaign import MAX_CONFIGURATIONS, MAX_FILE_BYTES, lock_sets_of, parse_lock_label
from gcal.csv_table import check_columns, check_rows, numbers, read_table, unit_quaternions
from gcal.errors import GcalInputError
from gcal.factors.encoders import predict_ujoint_angles
from gcal.graph import Problem, initial_state, residual_blocks, row_sigmas
from gcal.kinematics import home_pose, leg_jacobian, leg_lengths, readings, solve_legs
from gcal.lie import Frames, base_frame, normalize, quaternion_to_matrix, rot_x, rot_y
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.parallel import parallel_map
from gcal.parameters import MAX_LEGS, is_angle
from gcal.robot import Robot
from gcal.simulate import Workspace, _quaternions, measure, sample_poses, simulate_campaign

CRITERIA = {
    "d": "D-optimal (O1, Borm & Menq 1991): det(M)^(1/b), larger is better",
    "a": "A-optimal: mean predicted variance of the identifiable parameters, smaller is better",
    "e": "E-optimal (O3, Nahvi, Hollerbach & Hayward 1994): smallest singular value, larger is better",
    "o2": "inverse condition number (O2, Driels & Pathre 1990): smallest / largest singular value, larger is better",
    "o4": ("noise amplification index (O4, Nahvi & Hollerbach 1996): smallest² / largest singular value, "
           "larger is better"),
    "o5": "O5 (Sun & Hollerbach 2008): 1 / Σ 1/singular value, larger is better",
    "max-std": "largest predicted σ of the identifiable parameters (in prior units), smaller is better",
    "i": "I-optimal: mean predicted variance of the platform position over the workspace, smaller is better",
}
LENGTH_SCALE = 1e-3     # m: a length parameter counts in units of 1 mm (the error simulate gives a robot)
ANGLE_SCALE = 1e-3      # rad: an angle parameter counts in units of 1 mrad
DEFAULT_POOL = 5000
RANDOM_DRAWS = 20       # random campaigns per size for the equivalent random campaign size
CHUNK = 1000            # candidates per parallel task (fixed: the numbers do not depend on the workers)
SHORTLIST = 32          # candidates evaluated exactly by the spectral criteria after a D and an A screen
MAX_PASSES = 100
RIDGE = 1e-6            # greedy start: M = RIDGE·(mean diagonal of one candidate's information)·I
TARGET_COLUMNS = ("target_px", "target_py", "target_pz", "target_qw", "target_qx", "target_qy", "target_qz")
LOCK_TOLERANCE = 1e-6   # rad: how far a candidate file's lock set may be from locked on the nominal robot
Q_TOLERANCE = 1e-6      # m: how far a candidate file's q may be from the nominal readings at its target


@dataclass(frozen=True)
class Candidates:
    """Candidate configurations: platform poses ``^-1T_E`` on the nominal robot."""

    world_R_ee: np.ndarray      # (K, 3, 3)
    world_t_ee: np.ndarray      # (K, 3) m, in F_-1
    lock: tuple[str, ...]       # (K,) locked joint of the row's lock set ("U1", "S4"), "" outside lock sets
    lock_set: np.ndarray        # (K,) lock set id, -1 outside lock sets
    source: str                 # what they are, for reports: "5000 sampled in the workspace (…)" or the file

    @property
    def n(self) -> int:
        return self.world_t_ee.shape[0]

    def lock_sets(self) -> dict[int, tuple[str, int, np.ndarray]]:
        """``{set id: (kind "U"/"S", leg 1-based, rows)}``, as :meth:`gcal.campaign.Campaign.lock_sets`."""
        return lock_sets_of(self.lock, self.lock_set, MAX_LEGS)   # labels checked against the robot when made


def sample_candidates(robot: Robot, spec: MethodSpec, size: int, rng: np.random.Generator,
                      workspace: Workspace = Workspace()) -> Candidates:
    """``size`` configurations sampled in the workspace with :mod:`gcal.simulate`'s samplers.

    Lock methods: one lock set per locked joint of ``spec`` (ids 0, 1, …), the
    candidates split as evenly as possible between them; each set's locked
    direction (U-joint) or relative orientation (S-joint) is drawn once.
    """
    what = f"{size} sampled in the workspace ({workspace.describe()})"
    if spec.method == "locked" and size < 2 * len(spec.locked):
        raise GcalInputError(f"--pool must be at least {2 * len(spec.locked)} for {len(spec.locked)} lock set(s), "
                             f"got {size}")
    campaign, R, t = simulate_campaign(robot, spec, size, rng, workspace=workspace)   # noise-free: rng for poses only
    return Candidates(R, t, campaign.lock, campaign.lock_set, what)


# --- files --------------------------------------------------------------------------------------

def q_columns(robot: Robot) -> tuple[str, ...]:
    return tuple(f"q{i}" for i in range(1, len(robot.offsets) + 1))


def read_targets(path, robot: Robot, spec: MethodSpec, *, need_q: bool, what: str,
                 workspace: Workspace = Workspace()):
    """Read a plan or candidate CSV: ``target_*`` columns, optional ``q1…``, ``lock lock_set``, ``config``.

    Every row is checked: numbers finite, unit quaternion, every leg of the
    nominal robot within ``leg_length`` at the target, away from singular
    configurations; ``q`` (when given) equal to the nominal readings at the
    target; lock sets of at least two rows that keep their joint locked on the
    nominal robot, one set per joint of ``spec.locked``. Returns
    ``(Candidates, q (K, n_legs) or None, config ids or None)``; bad input
    raises one :class:`GcalInputError` naming the file, row and column.
    """
    path = Path(path)
    where = f"{what} {path}"
    header, rows = read_table(path, where, MAX_FILE_BYTES, MAX_CONFIGURATIONS)
    qcols = q_columns(robot)
    check_columns(header, TARGET_COLUMNS + (qcols if need_q else ()), where)
    col = check_rows(header, rows, where)
    target = numbers(rows, col, TARGET_COLUMNS, where, required="a target pose is required on every row")
    t, quat = target[:, :3], target[:, 3:]
    unit_quaternions(quat, TARGET_COLUMNS[3:], where)
    R = quaternion_to_matrix(quat)
    lengths = leg_lengths(R, t, robot)
    lo, hi = robot.leg_length
    out = np.argwhere((lengths < lo) | (lengths > hi))
    if out.size:
        i, leg = out[0]
        raise GcalInputError(f"{where} row {i + 1}: the target pose needs leg {leg + 1} at {lengths[i, leg]:.6f} m, "
                             f"outside the robot's leg_length [{lo:g}, {hi:g}] m")
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.linalg.cond(leg_jacobian(R, t, robot))
    bad = np.flatnonzero(~(cond < workspace.max_condition))
    if bad.size:
        raise GcalInputError(f"{where} row {bad[0] + 1}: the target pose is too close to a singular configuration "
                             f"(leg Jacobian condition {cond[bad[0]]:.3g} ≥ {workspace.max_condition:g})")
    q = None
    if all(c in col for c in qcols):
        q = numbers(rows, col, qcols, where, required="give the leg readings on every row or none")
        nominal = readings(R, t, robot)
        off = np.argwhere(np.abs(q - nominal) > Q_TOLERANCE)
        if off.size:
            i, leg = off[0]
            raise GcalInputError(f"{where} row {i + 1}: {qcols[leg]!r} = {q[i, leg]:.9g} differs from the nominal "
                                 f"robot's reading at the target pose ({nominal[i, leg]:.9g}) by more than "
                                 f"{Q_TOLERANCE * 1e6:g} µm; was the file made for another robot?")
    elif any(c in col for c in qcols):
        raise GcalInputError(f"{where}: give all of {', '.join(qcols)} or none")
    lock, lock_set = _read_locks(where, rows, col, spec)
    candidates = Candidates(R, t, lock, lock_set, str(path))
    _check_lock_sets(where, robot, candidates)
    config = [r[col["config"]].strip() for r in rows] if "config" in col else None
    return candidates, q, config


def _read_locks(where, rows, col, spec):
    n = len(rows)
    has = ("lock" in col, "lock_set" in col)
    if has[0] != has[1]:
        raise GcalInputError(f"{where}: columns 'lock' and 'lock_set' must be given together")
    if spec.method != "locked":
        if has[0] and any(r[col["lock"]].strip() for r in rows):
            raise GcalInputError(f"{where}: the file has lock sets but the method is {spec.method!r}")
        return ("",) * n, np.full(n, -1)
    if not has[0]:
        raise GcalInputError(f"{where}: method 'locked' needs the columns 'lock' and 'lock_set'")
    lock, ids = [], np.empty(n, dtype=int)
    for i, r in enumerate(rows):
        label, cell = r[col["lock"]].strip(), r[col["lock_set"]].strip()
        try:
            kind, leg = parse_lock_label(label, spec.n_legs)
        except GcalInputError as exc:
            raise GcalInputError(f"{where} row {i + 1}: 'lock': {exc}") from None
        try:
            ids[i] = int(cell)
        except ValueError:
            raise GcalInputError(f"{where} row {i + 1}: 'lock_set' is not an integer: {cell!r}") from None
        if ids[i] < 0:
            raise GcalInputError(f"{where} row {i + 1}: 'lock_set' must be a non-negative integer, got {cell!r}")
        lock.append(f"{kind}{leg}")
    for s in np.unique(ids):
        labels = {lock[i] for i in np.flatnonzero(ids == s)}
        if len(labels) > 1:
            raise GcalInputError(f"{where}: lock set {s} mixes joints {', '.join(sorted(labels))}")
    if set(lock) != set(spec.locked):
        raise GcalInputError(f"{where}: the file locks {', '.join(sorted(set(lock)))}, "
                             f"the method locks {', '.join(spec.locked)} (--locked)")
    return tuple(lock), ids


def _check_lock_sets(where, robot: Robot, c: Candidates):
    """Each lock set has two rows or more and keeps its joint locked on the nominal robot."""
    R0, _ = base_frame(robot.base)
    for s, (kind, leg, rows) in c.lock_sets().items():
        if rows.size < 2:
            raise GcalInputError(f"{where} row {rows[0] + 1}: lock set {s} has one row; a lock set needs two or more")
        a, b = robot.base[leg - 1], robot.platform[leg - 1]
        theta = predict_ujoint_angles(c.world_R_ee[rows], c.world_t_ee[rows], a, b, R0)
        if kind == "U":
            off = np.abs(theta - theta[0]).max(axis=1)
        else:
            R_rel = np.swapaxes(R0 @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1]), -1, -2) @ c.world_R_ee[rows]
            off = np.linalg.norm(R_rel - R_rel[0], axis=(1, 2))
        bad = np.flatnonzero(off > LOCK_TOLERANCE)
        if bad.size:
            raise GcalInputError(f"{where} row {rows[bad[0]] + 1}: joint {kind}{leg} is not locked in lock set {s} "
                                 f"on the nominal robot (off by {off[bad[0]]:.3g} rad from the set's first row)")


def plan_csv(plan: "Plan") -> str:
    """The plan file: ``config``, ``q1…``, ``target_*``, and ``lock lock_set`` for lock methods."""
    qcols = q_columns(plan.robot)
    lock = plan.method.startswith("locked")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("config",) + qcols + TARGET_COLUMNS + (("lock", "lock_set") if lock else ()))
    quat = _quaternions(plan.world_R_ee)
    for k in range(len(plan.rows)):
        row = [str(k + 1)] + [repr(float(x)) for x in plan.q[k]]
        row += [repr(float(x)) for x in plan.world_t_ee[k]] + [repr(float(x)) for x in quat[k]]
        if lock:
            row += [plan.lock[k], str(int(plan.lock_set[k]))]
        writer.writerow(row)
    return out.getvalue()


def commanded_poses(true_robot: Robot, nominal: Robot, candidates: Candidates, q: np.ndarray):
    """Poses the true robot reaches when the plan's rows are carried out. Returns ``(R (N, 3, 3), t (N, 3))``.

    Outside lock sets the user commands the planned leg readings ``q``: the
    true robot's direct kinematics, started from the target. In a lock set the
    joint is locked, so the legs cannot be commanded freely; the robot goes
    to the target as the lock lets it: a locked U-joint keeps the direction
    its leg has at the set's first row (same platform orientation and leg
    length as the target), a locked S-joint the leg-to-platform rotation of
    the set's first row (the leg's angles and length move as the targets'
    do). Raises :class:`GcalInputError` naming a row the true robot cannot reach.
    """
    from gcal.kinematics import direct_kinematics
    R, t = candidates.world_R_ee.copy(), candidates.world_t_ee.copy()
    free = np.flatnonzero(candidates.lock_set < 0)
    if free.size:
        R[free], t[free], ok = direct_kinematics(q[free], true_robot, R[free], t[free])
        if not ok.all():
            raise GcalInputError(f"plan row {free[np.flatnonzero(~ok)[0]] + 1}: the true robot's direct kinematics "
                                 "found no pose for these leg readings")
    R0n, _ = base_frame(nominal.base)
    R0t, _ = base_frame(true_robot.base)
    for _, (kind, leg, rows) in candidates.lock_sets().items():
        i = leg - 1
        an, bn, at, bt = nominal.base[i], nominal.platform[i], true_robot.base[i], true_robot.platform[i]
        Rk, tk = candidates.world_R_ee[rows], candidates.world_t_ee[rows]
        length = np.linalg.norm(Rk @ bn + tk - an, axis=1)
        if kind == "U":
            d, _ = normalize(Rk[0] @ bt + tk[0] - at)
            R[rows], t[rows] = Rk, at + length[:, None] * d - Rk @ bt
        else:
            theta_n = predict_ujoint_angles(Rk, tk, an, bn, R0n)
            theta_0 = predict_ujoint_angles(Rk[:1], tk[:1], at, bt, R0t)[0]
            leg_R_ee = (R0t @ rot_x(theta_0[0]) @ rot_y(theta_0[1])).T @ Rk[0]
            theta = theta_0 + (theta_n - theta_n[0])
            R_leg = R0t @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1])
            R[rows] = R_leg @ leg_R_ee
            t[rows] = at + length[:, None] * R_leg[:, :, 2] - R[rows] @ bt
    lengths = leg_lengths(R, t, true_robot)
    lo, hi = true_robot.leg_length
    out = np.argwhere((lengths < lo - 0.01) | (lengths > hi + 0.01))
    if out.size:
        raise GcalInputError(f"plan row {out[0][0] + 1}: the true robot cannot reach it (leg {out[0][1] + 1})")
    return R, t


# --- information ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Information:
    """Square-root information of every candidate, its pose eliminated."""

    F: np.ndarray                 # (K, r, b + L): whitened rows; geometry columns times `scale`
    names: tuple[str, ...]        # (b,) identifiable parameters, storage order
    scale: np.ndarray             # (b,) m or rad per unit of a geometry column
    lock_of: np.ndarray           # (K,) lock set id of each candidate, -1 outside lock sets
    lock_columns: dict            # {set id: slice of its lock variables in the columns of F}
    position_weight: np.ndarray   # (b, b) mean of J_xᵀJ_x over workspace poses x, J_x = dp_x/d(scaled geometry)

    @property
    def b(self) -> int:
        return len(self.names)


def parameter_scale(names) -> np.ndarray:
    """``(b,)`` prior scale of each parameter: LENGTH_SCALE (m) or ANGLE_SCALE (rad)."""
    return np.array([ANGLE_SCALE if is_angle(n) else LENGTH_SCALE for n in names])


def _chunk_information(item, *, robot, spec, layout, free, scale, noise, frame_origin):
    """``F`` ``(n, m − 6, b + d)`` of one chunk of candidates (all in one lock set, or none): a parallel task."""
    R, t, lock, lock_set = item
    locks = {} if not lock[0] else {"lock": lock, "lock_set": lock_set}
    frames = {"frames": frame_origin} if layout.frame else {}
    campaign = measure(robot, spec, R, t, **locks, **frames)
    problem = Problem(robot, campaign, layout, noise, frame_origin=frame_origin if layout.frame else None)
    state = initial_state(problem, guess=(R, t))
    blocks = residual_blocks(problem, state)
    n = len(t)
    pose, geom, lock_rows = [], [], []
    d = 0 if not lock[0] else (2 if lock[0][0] == "U" else 3)
    for b in blocks:
        if not np.array_equal(b.rows, np.arange(n)):
            raise ValueError("_chunk_information: every measurement must be taken at every configuration of a chunk")
        w = (1.0 / row_sigmas(b, noise))[None, :, None]
        pose.append(b.H_pose * w)
        geom.append(b.H_geom[..., free] * w * scale)
        lock_rows.append(b.H_lock * w if b.kind == "lock" else np.zeros(b.error.shape + (d,)))
    A_pose = np.concatenate(pose, axis=1)
    A_rest = np.concatenate([np.concatenate(geom, axis=1), np.concatenate(lock_rows, axis=1)], axis=2)
    Q, _ = np.linalg.qr(A_pose, mode="complete")
    return np.swapaxes(Q[:, :, 6:], -1, -2) @ A_rest          # Schur complement of the pose block, square root


def position_weight(robot: Robot, layout, free, scale, workspace: Workspace = Workspace(),
                    size: int = 2000, seed: int = 0) -> np.ndarray:
    """``(b, b)`` mean of ``J_xᵀJ_x`` over ``size`` workspace poses, ``J_x`` ``(3, b)`` the change of the
    platform position the robot reaches for fixed leg readings per unit of the scaled geometry.

    With it, ``tr(W·Σ)`` is the mean predicted variance (m²) of the positioning error over the
    workspace after calibration: the I-optimal criterion. ``layout``: the
    :class:`gcal.parameters.Layout` whose columns ``free`` are; the frame
    coordinates, if any, do not move the platform (their columns are zero).
    """
    from gcal.factors.leg_length import residual_leg_readings
    R, t = sample_poses(robot, size, np.random.default_rng([seed, 2]), workspace)
    g = robot.vector(layout)
    _, H_pose, H_geom = residual_leg_readings(R, t, g, layout, readings(R, t, robot))
    d_xi = -solve_legs(H_pose, H_geom[..., free] * scale)          # (size, 6, b): legs held, geometry moved
    J = R @ d_xi[:, 3:]                                             # t + R·v
    return np.einsum("kab,kac->bc", J, J) / size


def candidate_information(robot: Robot, spec: MethodSpec, candidates: Candidates, names, noise: Noise = Noise(),
                          *, workers: int | None = 1, scheduler: str | None = None,
                          workspace: Workspace = Workspace(), frame: bool = False,
                          frame_origin: Frames | None = None) -> Information:
    """:class:`Information` of every candidate, in chunks of CHUNK through :func:`gcal.parallel.parallel_map`.

    ``frame``: the positions (poses) are measured in an instrument's frame, as
    ``calibrate --frame estimate`` solves them: the instrument frame's six
    chart coordinates (and for the pose method the target frame's six) are
    parameters (:func:`gcal.paper.frame_layout`), and ``names`` are the
    identifiable ones of that layout. ``frame_origin``: the chart origins and
    the frames the candidates are measured in (default: the identity). The
    predicted covariance of the geometry does not depend on where the
    instrument stands: moving it by a rigid motion ``T`` maps every measured
    pose to ``T·M``, the chart at ``T·T0`` absorbs ``T``, and the whitened
    Jacobian is only rotated, so ``JᵀJ`` is the same; the planner therefore
    puts the instrument at the identity. The target frame is taken at ``F_E``:
    where a target sits on the platform does change what is measured, and so
    the prediction.
    """
    from gcal.paper import frame_layout
    layout = frame_layout(spec) if frame else spec.layout()
    free = layout.indices(sorted(names, key=layout.names.index))
    names = tuple(layout.names[j] for j in free)
    scale = parameter_scale(names)
    b = len(names)
    lock_columns, top = {}, b
    for s, (kind, _, _) in candidates.lock_sets().items():
        d = 2 if kind == "U" else 3
        lock_columns[s] = slice(top, top + d)
        top += d
    chunks = []
    for s in np.unique(candidates.lock_set):
        rows = np.flatnonzero(candidates.lock_set == s)
        chunks += np.array_split(rows, math.ceil(rows.size / CHUNK))   # never a chunk of one row when rows ≥ 2
    items = [(candidates.world_R_ee[c], candidates.world_t_ee[c], tuple(candidates.lock[i] for i in c),
              candidates.lock_set[c]) for c in chunks]
    parts = parallel_map(_chunk_information, items, workers=workers, scheduler=scheduler,
                         robot=robot, spec=spec, layout=layout, free=free, scale=scale, noise=noise,
                         frame_origin=frame_origin)
    r = max(p.shape[1] for p in parts)
    F = np.zeros((candidates.n, r, top))
    for rows, part in zip(chunks, parts):
        s = candidates.lock_set[rows[0]]
        cols = np.r_[np.arange(b), np.arange(top)[lock_columns[s]]] if s >= 0 else np.arange(b)
        F[rows[:, None, None], np.arange(part.shape[1])[None, :, None], cols[None, None, :]] = part
    # The lock variables are whitened by the lock play (1e-6 rad): their information is some 1e6
    # times the geometry's, and M⁻¹ would lose that many digits. Their columns are rescaled to the
    # geometry's RMS; a nuisance variable's scale does not change the marginal of the geometry.
    if top > b:
        rms = np.sqrt(np.mean(F ** 2, axis=(0, 1)))
        F[:, :, b:] *= np.sqrt(np.mean(rms[:b] ** 2)) / np.where(rms[b:] > 0, rms[b:], 1.0)
    return Information(F, names, scale, candidates.lock_set.copy(), lock_columns,
                       position_weight(robot, layout, free, scale, workspace))


# --- criteria -------------------------------------------------------------------------------------

def indices_of(covariance: np.ndarray, weight: np.ndarray | None = None) -> dict:
    """Every criterion's value for a scaled geometry covariance ``Σ`` ``(b, b)`` (``Σ⁻¹ = JᵀJ``).

    ``d``: det(Σ⁻¹)^(1/b); ``a``: mean diag Σ; ``e``: σ_min; ``o2``: σ_min/σ_max;
    ``o4``: σ_min²/σ_max; ``o5``: 1/Σ(1/σ_i); ``max-std``: max √diag Σ — with
    σ_i the singular values of the scaled, whitened Jacobian ``J``.
    """
    mu = np.linalg.eigvalsh(covariance)
    if mu[0] <= 0:
        return {c: float("nan") for c in CRITERIA}
    sv = 1.0 / np.sqrt(mu[::-1])     # ascending singular values
    return {"d": float(np.exp(-np.sum(np.log(mu)) / mu.size)), "a": float(np.mean(np.diag(covariance))),
            "e": float(sv[0]), "o2": float(sv[0] / sv[-1]), "o4": float(sv[0] ** 2 / sv[-1]),
            "o5": float(1.0 / np.sum(1.0 / sv)), "max-std": float(np.sqrt(np.max(np.diag(covariance)))),
            "i": float(np.sum(weight * covariance)) if weight is not None else float("nan")}


def _loss_of_eigenvalues(criterion, mu):
    """Loss (smaller is better) from the ascending eigenvalues ``mu`` ``(..., b)`` of covariances."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if criterion == "e":
            loss = -1.0 / np.sqrt(mu[..., -1])
        elif criterion == "o2":
            loss = -np.sqrt(mu[..., 0] / mu[..., -1])
        elif criterion == "o4":
            loss = -np.sqrt(mu[..., 0]) / mu[..., -1]
        else:   # o5
            loss = -1.0 / np.sum(np.sqrt(mu), axis=-1)
    return np.where(mu[..., 0] > 0, loss, np.inf)


class _Design:
    """A design (a set of candidates) with ``M``, ``C = M⁻¹`` and ``G_k = F_k·C`` kept up to date."""

    def __init__(self, info: Information, criterion: str):
        self.F, self.b, self.criterion = info.F, info.b, criterion
        self.K, self.r, self.p = info.F.shape
        self.lock_of = info.lock_of
        self.W = info.position_weight
        self.keep_G = criterion != "d"
        self.lock_cols = np.arange(self.b, self.p)
        self.chosen = np.zeros(self.K, dtype=bool)
        self.members = []                        # design points, in the order they were chosen

    def reset(self, M):
        """Set ``M`` and recompute ``C`` and every ``G_k`` from it (once per pass, against drift)."""
        self.M = M.copy()
        self.C = np.linalg.inv(M)
        self.C = 0.5 * (self.C + self.C.T)
        G = (self.F.reshape(-1, self.p) @ self.C).reshape(self.K, self.r, self.p)
        self.Q = np.einsum("kap,kcp->kac", G, self.F)               # F_k C F_kᵀ, (K, r, r)
        self.G = G if self.keep_G else None                         # D-optimality needs Q only
        L = self.lock_cols
        self.D_lock = np.linalg.inv(M[np.ix_(L, L)]) if L.size else np.zeros((0, 0))

    def information(self, rows=None):
        rows = np.flatnonzero(self.chosen) if rows is None else rows
        Fs = self.F[rows].reshape(-1, self.p)
        return Fs.T @ Fs

    def update(self, k: int, sign: int):
        """Add (``sign`` +1) or remove (−1) candidate ``k``: rank-r Woodbury on ``C`` and every ``G``."""
        f, g = self.F[k], self.F[k] @ self.C                         # (r, p)
        S_inv = np.linalg.inv(np.eye(self.r) + sign * g @ f.T)
        self.C -= sign * g.T @ S_inv @ g
        K, r, p = self.K, self.r, self.p
        W = (self.F.reshape(-1, p) @ g.T).reshape(K, r, r)            # F_j C f_kᵀ (one GEMM for the pool)
        WS = (W.reshape(-1, r) @ S_inv).reshape(K, r, r)
        if self.keep_G:
            self.G -= sign * (WS.reshape(-1, r) @ g).reshape(K, r, p)
        self.Q -= sign * np.einsum("kab,kcb->kac", WS, W)
        self.M += sign * f.T @ f
        L = self.lock_cols
        if L.size:
            fl = f[:, L]
            self.D_lock -= sign * (self.D_lock @ fl.T) @ np.linalg.inv(
                np.eye(self.r) + sign * fl @ self.D_lock @ fl.T) @ (fl @ self.D_lock)
        self.chosen[k] = sign > 0
        if sign > 0:
            self.members.append(k)
        else:
            self.members.remove(k)

    def loss(self) -> float:
        """The criterion of the current design (smaller is better)."""
        return self._loss_of_covariance(self.C[:self.b, :self.b])

    def _loss_of_covariance(self, cov):
        if self.criterion == "d":
            sign, logdet = np.linalg.slogdet(cov)
            return logdet / self.b if sign > 0 else np.inf
        if self.criterion == "a":
            return float(np.mean(np.diag(cov)))
        if self.criterion == "max-std":
            return float(np.sqrt(np.max(np.diag(cov))))
        if self.criterion == "i":
            return float(np.sum(self.W * cov))
        return float(_loss_of_eigenvalues(self.criterion, np.linalg.eigvalsh(cov)))

    def exchange_losses_d(self, k: int, rows) -> np.ndarray:
        """D-loss of the design with point ``k`` replaced by each candidate of ``rows``, nothing updated.

        Removing ``k`` changes ``F_j C F_jᵀ`` to ``Q_j + W_j S⁻¹ W_jᵀ`` (``W_j = F_j C f_kᵀ``,
        ``S = I − f_k C f_kᵀ``) and the lock block's inverse likewise: one pass over the pool,
        where removing and re-adding ``k`` would take two updates.
        """
        f = self.F[k]
        g = f @ self.C
        S_inv = np.linalg.inv(np.eye(self.r) - g @ f.T)
        K, r = self.K, self.r
        W = (self.F.reshape(-1, self.p) @ g.T).reshape(K, r, r)[rows]   # one GEMM over the pool
        WS = (W.reshape(-1, r) @ S_inv).reshape(W.shape)
        Q = self.Q[rows] + np.einsum("kab,kcb->kac", WS, W)
        removed = self.scan(np.array([k]), -1)[0]
        change = np.linalg.slogdet(np.eye(self.r) + Q)[1]
        L = self.lock_cols
        if L.size:
            fl = f[:, L]
            D = self.D_lock + (self.D_lock @ fl.T) @ np.linalg.inv(
                np.eye(self.r) - fl @ self.D_lock @ fl.T) @ (fl @ self.D_lock)
            FL = self.F[rows, :, self.b:]           # the lock columns, last
            change = change - np.linalg.slogdet(np.eye(self.r) + FL @ D @ np.swapaxes(FL, -1, -2))[1]
        return removed - change / self.b

    def scan(self, rows, sign: int = 1, criterion: str | None = None) -> np.ndarray:
        """Loss after adding (or removing) each candidate of ``rows`` alone; inf where it is not possible."""
        criterion = criterion or self.criterion
        S = np.eye(self.r) + sign * self.Q[rows]                             # I ± F C Fᵀ
        s_sign, logdet_S = np.linalg.slogdet(S)
        feasible = (s_sign > 0) & (logdet_S > -25.0)       # removing a point must leave M nonsingular
        if criterion == "d":
            base = self.loss()
            change = logdet_S
            L = self.lock_cols
            if L.size:
                FL = self.F[rows, :, self.b:]           # the lock columns, last
                T = np.eye(self.r) + sign * FL @ self.D_lock @ np.swapaxes(FL, -1, -2)
                change = change - np.linalg.slogdet(T)[1]
            return np.where(feasible, base - change / self.b, np.inf)
        Gg = self.G[rows, :, :self.b]
        S_inv = np.linalg.inv(np.where(feasible[:, None, None], S, np.eye(self.r)))
        X = np.einsum("kac,kcj->kaj", S_inv, Gg)                            # S⁻¹ G_g
        if criterion == "i":
            Y = (Gg.reshape(-1, self.b) @ self.W).reshape(Gg.shape)
            change = np.einsum("kab,kcb,kca->k", Y, Gg, S_inv)              # tr(S⁻¹ G_g W G_gᵀ)
            return np.where(feasible, self.loss() - sign * change, np.inf)
        if criterion in ("a", "max-std"):
            var = np.diag(self.C)[:self.b] - sign * np.einsum("kab,kab->kb", Gg, X)
            with np.errstate(invalid="ignore"):
                loss = np.mean(var, axis=1) if criterion == "a" else np.sqrt(np.max(var, axis=1))
            return np.where(feasible & (var.min(axis=1) > 0), loss, np.inf)
        # Spectral criteria: exact eigenvalues on a shortlist screened by the D and A criteria.
        out = np.full(len(rows), np.inf)
        screen = np.unique(np.r_[np.argsort(self.scan(rows, sign, "d"), kind="stable")[:SHORTLIST],
                                 np.argsort(self.scan(rows, sign, "a"), kind="stable")[:SHORTLIST]])
        screen = screen[feasible[screen]]
        if screen.size:
            cov = self.C[:self.b, :self.b] - sign * np.swapaxes(Gg[screen], -1, -2) @ X[screen]
            out[screen] = _loss_of_eigenvalues(criterion, np.linalg.eigvalsh(cov))
        return out


def _allowed_sets_of(design: _Design, k: int) -> np.ndarray:
    """Candidates that may replace design point ``k``: a lock set keeps at least two points."""
    free = ~design.chosen
    s = design.lock_of[k]
    if s >= 0 and np.count_nonzero(design.chosen & (design.lock_of == s)) <= 2:
        free &= design.lock_of == s
    return free


@dataclass(frozen=True)
class Search:
    """What the search did."""

    rows: np.ndarray     # (N,) chosen candidates, in the order chosen (exchanges replace in place)
    loss: float          # final criterion as a loss (smaller is better)
    passes: int          # exchange passes run (the last one changed nothing)
    exchanges: int       # accepted exchanges


def optimise(info: Information, n: int, criterion: str = "d") -> Search:
    """Greedy D-optimal start, then exchange passes on ``criterion`` until no exchange improves it.

    Raises :class:`GcalInputError` when ``n`` configurations of the pool
    cannot identify every parameter. Deterministic: ties go to the lowest index.
    """
    if criterion not in CRITERIA:
        raise GcalInputError(f"--criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    K = info.F.shape[0]
    if not 1 <= n <= K:
        raise GcalInputError(f"--configs must be between 1 and the pool size {K}, got {n}")
    sets = np.unique(info.lock_of[info.lock_of >= 0])
    if sets.size:
        small = [int(s) for s in sets if np.count_nonzero(info.lock_of == s) < 2]
        if n < 2 * sets.size or small:
            raise GcalInputError(f"--configs must allow two configurations in each of the {sets.size} lock sets")
    design = _Design(info, criterion)
    # Greedy start, D-optimal for every criterion: the others are flat or undefined while
    # the information is rank-deficient. The ridge is a small fraction of one candidate's information.
    ridge = RIDGE * float(np.einsum("kap,kap->", info.F, info.F)) / (K * design.p)
    design.reset(ridge * np.eye(design.p))
    for s in sets:                                   # lock sets first get their two configurations
        for _ in range(2):
            rows = np.flatnonzero(~design.chosen & (info.lock_of == s))
            design.update(int(rows[np.argmin(design.scan(rows, 1, "d"))]), 1)
    while len(design.members) < n:
        rows = np.flatnonzero(~design.chosen)
        design.update(int(rows[np.argmin(design.scan(rows, 1, "d"))]), 1)
    M = design.information()
    _check_identifies(info, M, n)
    design.reset(M)
    exchanges, passes = 0, 0
    for passes in range(1, MAX_PASSES + 1):
        design.reset(design.information())
        current, changed = design.loss(), False
        for k in list(design.members):
            allowed = _allowed_sets_of(design, k)
            if not np.isfinite(design.scan(np.array([k]), -1)[0]):
                continue                             # removing k alone would make M singular
            position = design.members.index(k)
            rows = np.flatnonzero(allowed)
            if criterion == "d":                     # scored without moving: only an accepted exchange updates
                losses = design.exchange_losses_d(k, rows)
            else:
                design.update(k, -1)
                losses = design.scan(rows)
            best = int(np.argmin(losses)) if rows.size else -1
            if best >= 0 and losses[best] < current - 1e-10 * max(abs(current), 1e-300):
                if criterion == "d":
                    design.update(k, -1)
                design.update(int(rows[best]), 1)
                current, changed = float(losses[best]), True
                exchanges += 1
            elif criterion != "d":
                design.update(k, 1)
            else:
                continue
            design.members.insert(position, design.members.pop())   # the new point takes k's place
        if not changed:
            break
    design.reset(design.information())
    return Search(np.array(design.members), design.loss(), passes, exchanges)


def _check_identifies(info: Information, M, n):
    if geometry_covariance_of(M, info.b) is None:
        raise GcalInputError(f"--configs {n}: no {n} configurations of the pool identify all {info.b} identifiable "
                             "parameters; plan more configurations")


def geometry_covariance_of(M: np.ndarray, b: int) -> np.ndarray | None:
    """Top-left ``(b, b)`` block of ``M⁻¹`` (the lock variables marginalised), or None if the geometry is not
    identified (``M`` not positive definite, or its geometry marginal's condition number above 1e12)."""
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None
    Linv = np.linalg.solve(L, np.eye(len(M)))
    cov = (Linv.T @ Linv)[:b, :b]
    mu = np.linalg.eigvalsh(cov)
    return cov if mu[0] > 1e-12 * mu[-1] else None


def geometry_covariance(info: Information, rows) -> np.ndarray | None:
    """Scaled covariance ``(b, b)`` of the geometry from candidates ``rows``, or None if not identified."""
    Fs = info.F[np.asarray(rows)].reshape(-1, info.F.shape[2])
    return geometry_covariance_of(Fs.T @ Fs, info.b)


# --- random campaigns from the same pool ---------------------------------------------------------

class RandomCampaigns:
    """``RANDOM_DRAWS`` random orders of the pool; a campaign of ``n`` is the first ``n`` of one order.

    Lock methods: the campaign's configurations are split as evenly as
    possible between the lock sets (as ``gcal simulate`` does), each set's
    taken in its own random order. Each draw grows by prefixes, so the
    largest σ of a draw never grows with ``n``, and nor does the median.
    """

    def __init__(self, info: Information, rng: np.random.Generator, draws: int = RANDOM_DRAWS):
        self.info = info
        groups = [np.flatnonzero(info.lock_of == s) for s in np.unique(info.lock_of)]
        self.orders = [[g[rng.permutation(g.size)] for g in groups] for _ in range(draws)]
        self.max_n = len(groups) * min(g.size for g in groups) if len(groups) > 1 else groups[0].size
        self._cache = {}

    def rows(self, n: int, draw: int) -> np.ndarray:
        groups = self.orders[draw]
        sizes = [n // len(groups) + (s < n % len(groups)) for s in range(len(groups))]
        return np.concatenate([g[:m] for g, m in zip(groups, sizes)])

    def largest_std(self, n: int) -> np.ndarray:
        """``(draws,)`` largest scaled σ of each random campaign of ``n`` (inf where it identifies too little)."""
        if n not in self._cache:
            out = []
            for d in range(len(self.orders)):
                cov = geometry_covariance(self.info, self.rows(n, d))
                out.append(np.inf if cov is None else float(np.sqrt(np.max(np.diag(cov)))))
            self._cache[n] = np.array(out)
        return self._cache[n]

    def median(self, n: int) -> float:
        return float(np.median(self.largest_std(n)))

    def equivalent_size(self, target: float, start: int) -> int | None:
        """Smallest ``n`` whose median largest σ is at most ``target``; None if the whole pool is not enough.

        Doubling from ``start``, then bisection (the median does not grow with ``n``).
        """
        lo, hi = 0, max(1, min(start, self.max_n))
        while self.median(hi) > target:
            if hi == self.max_n:
                return None
            lo, hi = hi, min(2 * hi, self.max_n)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (lo, mid) if self.median(mid) <= target else (mid, hi)
        return hi


# --- the plan ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Plan:
    """Outcome of :func:`make_plan`: the configurations to measure, in visiting order, with their prediction."""

    method: str                     # MethodSpec.describe()
    criterion: str                  # key of CRITERIA
    robot: Robot                    # the nominal robot the plan is for
    rows: np.ndarray                # (N,) indices into the candidates, in visiting order
    world_R_ee: np.ndarray          # (N, 3, 3) target poses in F_-1
    world_t_ee: np.ndarray          # (N, 3) m
    q: np.ndarray                   # (N, n_legs) leg readings of the nominal robot at the targets, m
    lock: tuple[str, ...]           # (N,) "" outside lock sets
    lock_set: np.ndarray            # (N,) -1 outside lock sets
    names: tuple[str, ...]          # (b,) identifiable parameters, storage order
    std: np.ndarray                 # (b,) predicted σ, m or rad
    indices: dict                   # every criterion's value at the plan (see indices_of)
    candidates: str                 # where the candidates came from
    pool_size: int
    noise: Noise
    passes: int
    exchanges: int
    path_length: float              # Σ ‖Δq‖ along the visiting order, m
    random_std: float | None        # median largest σ of random campaigns of the same size, in the largest's units
    equivalent_random: int | None   # random configurations for the same largest σ (None: more than the pool)
    seconds: float = 0.0
    frame: str = "base"             # "base": measured in F_-1; "estimate": in an instrument frame that is estimated
    curves: dict = field(default_factory=dict, repr=False)   # the pool's Information and positions, for the plots

    @property
    def largest(self) -> tuple[str, float]:
        """Name and σ (m or rad) of the parameter with the largest σ in prior units."""
        j = int(np.argmax(self.std / parameter_scale(self.names)))
        return self.names[j], float(self.std[j])

    def to_json(self) -> dict:
        name, sigma = self.largest
        return {
            "method": self.method, "robot": self.robot.name, "frame": self.frame, "criterion": self.criterion,
            "criterion_value": self.indices[self.criterion], "indices": self.indices,
            "n_configurations": int(len(self.rows)), "candidates": self.candidates, "pool_size": self.pool_size,
            "noise": {"q": self.noise.q, "position": self.noise.position, "orientation": self.noise.orientation,
                      "angle": self.noise.angle, "lock": self.noise.lock},
            "scale": {"length": LENGTH_SCALE, "angle": ANGLE_SCALE},
            "parameters": {n: {"predicted_std": float(s)} for n, s in zip(self.names, self.std)},
            "largest_std": {"parameter": name, "std": sigma},
            "random_same_size_largest_std": self.random_std,
            "equivalent_random": {"configurations": self.equivalent_random, "draws": RANDOM_DRAWS,
                                  "statistic": "median over the draws of the largest predicted σ",
                                  "ratio": (None if self.equivalent_random is None
                                            else self.equivalent_random / len(self.rows))},
            "passes": self.passes, "exchanges": self.exchanges, "path_length": self.path_length,
            "seconds": self.seconds,
        }


def make_plan(robot: Robot, spec: MethodSpec, n_configs: int, *, candidates: Candidates | None = None,
              pool_size: int = DEFAULT_POOL, criterion: str = "d", noise: Noise = Noise(), seed: int = 0,
              workspace: Workspace = Workspace(), workers: int | None = 1, scheduler: str | None = None,
              compare: bool = True, frame: str = "base") -> Plan:
    """Plan ``n_configs`` configurations for method ``spec`` on the nominal ``robot``.

    ``frame``: ``"base"`` (the paper's convention) predicts the covariance of
    a calibration with positions and poses measured in ``F_-1``;
    ``"estimate"`` (methods position and pose) that of ``calibrate --frame
    estimate``, the instrument frame's six coordinates (and for the pose method
    the target frame's six) estimated with the geometry, so the base-frame
    coordinates they absorb are not identifiable. The prediction does not
    depend on where the instrument stands (see :func:`candidate_information`).

    ``candidates``: the pool (default: ``pool_size`` sampled with ``seed``).
    ``compare``: also find the equivalent random campaign size (20 random
    orders of the same pool, seeded by ``seed``).
    """
    from gcal.paper import frame_layout, identify_method
    start = time.perf_counter()
    if frame not in ("base", "estimate"):
        raise GcalInputError(f"--frame must be estimate or base, got {frame!r}")
    if frame == "estimate":
        frame_layout(spec)      # methods that measure positions or poses only: bad input otherwise
    if criterion not in CRITERIA:
        raise GcalInputError(f"--criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    rng = np.random.default_rng(seed)
    if candidates is None:
        candidates = sample_candidates(robot, spec, pool_size, rng, workspace)
    if not 1 <= n_configs <= candidates.n:
        raise GcalInputError(f"--configs must be between 1 and the number of candidates {candidates.n}, "
                             f"got {n_configs}")
    estimated = frame == "estimate"
    ident = identify_method(robot, spec, seed=seed, workspace=workspace, frame=estimated)
    info = candidate_information(robot, spec, candidates, ident.identifiable, noise, workers=workers,
                                 scheduler=scheduler, workspace=workspace, frame=estimated)
    search = optimise(info, n_configs, criterion)
    rows = visiting_order(robot, candidates, search.rows)
    cov = geometry_covariance(info, rows)
    std = np.sqrt(np.diag(cov)) * info.scale
    indices = indices_of(cov, info.position_weight)
    random_std = equivalent = None
    if compare:
        randoms = RandomCampaigns(info, np.random.default_rng([seed, 1]))
        j = int(np.argmax(std / info.scale))
        random_std = randoms.median(n_configs) * info.scale[j]
        equivalent = randoms.equivalent_size(indices["max-std"], n_configs)
    q = readings(candidates.world_R_ee[rows], candidates.world_t_ee[rows], robot)
    path = float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))
    return Plan(method=spec.describe(), criterion=criterion, robot=robot, rows=rows,
                world_R_ee=candidates.world_R_ee[rows], world_t_ee=candidates.world_t_ee[rows], q=q,
                lock=tuple(candidates.lock[i] for i in rows), lock_set=candidates.lock_set[rows],
                names=info.names, std=std, indices=indices, candidates=candidates.source,
                pool_size=candidates.n, noise=noise, passes=search.passes, exchanges=search.exchanges,
                path_length=path, random_std=None if random_std is None or not math.isfinite(random_std)
                else float(random_std), equivalent_random=equivalent, seconds=time.perf_counter() - start,
                frame=frame,
                curves={"info": info, "pool_t": candidates.world_t_ee})


# --- visiting order -----------------------------------------------------------------------------------

def visiting_order(robot: Robot, candidates: Candidates, rows) -> np.ndarray:
    """``rows`` reordered into a short path in joint space: nearest neighbour from home, then 2-opt.

    Lock sets are visited one after the other (in set id order), each as its own path.
    """
    rows = np.asarray(rows)
    q = readings(candidates.world_R_ee[rows], candidates.world_t_ee[rows], robot)
    R_home, t_home = home_pose(robot)
    q_home = readings(R_home[None], t_home[None], robot)[0]
    out = []
    for s in np.unique(candidates.lock_set[rows]):
        part = np.flatnonzero(candidates.lock_set[rows] == s)
        out.append(rows[part[_short_path(q[part], q_home)]])
    return np.concatenate(out)


def _short_path(q: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Open path through the rows of ``q`` ``(n, d)`` from the row nearest ``start``: nearest neighbour + 2-opt."""
    n = len(q)
    D = np.linalg.norm(q[:, None] - q[None], axis=-1)
    path = [int(np.argmin(np.linalg.norm(q - start, axis=1)))]
    left = np.ones(n, dtype=bool)
    left[path[0]] = False
    while left.any():
        cand = np.flatnonzero(left)
        nxt = int(cand[np.argmin(D[path[-1], cand])])
        path.append(nxt)
        left[nxt] = False
    path = np.array(path)
    improved = True
    while improved:
        improved = False
        for i in range(n - 2):
            a, b = path[i], path[i + 1]
            j = np.arange(i + 2, n)
            c = path[j]
            d_next = np.where(j + 1 < n, D[c, path[np.minimum(j + 1, n - 1)]], 0.0)
            new = D[a, c] + np.where(j + 1 < n, D[b, path[np.minimum(j + 1, n - 1)]], 0.0)
            gain = D[a, b] + d_next - new
            best = int(np.argmax(gain))
            if gain[best] > 1e-12:
                path[i + 1:j[best] + 1] = path[i + 1:j[best] + 1][::-1].copy()
                improved = True
    return path


# --- curves and drawings ----------------------------------------------------------------------------

def sigma_curves(plan: Plan, sizes=None) -> dict:
    """Predicted largest σ (m or rad, of the largest parameter in prior units) against ``n``.

    Returns ``{"n": (m,), "plan": (m,), "random_median": (m,), "random_low": (m,), "random_high": (m,)}``:
    a plan optimised for each ``n`` (NaN where ``n`` cannot identify the
    parameters) and the median, 10 % and 90 % quantiles of the random draws.
    """
    info = plan.curves["info"]
    n = len(plan.rows)
    if sizes is None:
        sizes = sorted({max(2, round(x)) for x in np.linspace(max(2, n // 3), 3 * n, 8)} | {n})
    randoms = RandomCampaigns(info, np.random.default_rng(1))
    unit = float(np.median(info.scale))
    out = {k: [] for k in ("n", "plan", "random_median", "random_low", "random_high")}
    for m in sizes:
        if m > randoms.max_n:
            continue
        try:
            cov = geometry_covariance(info, optimise(info, m, plan.criterion).rows)
            planned = float(np.sqrt(np.max(np.diag(cov)))) if cov is not None else np.nan
        except GcalInputError:
            planned = np.nan
        r = randoms.largest_std(m)
        out["n"].append(m)
        out["plan"].append(planned * unit)
        for key, p in (("random_median", 50), ("random_low", 10), ("random_high", 90)):
            out[key].append(float(np.percentile(r, p, method="nearest")) * unit)
    return {k: np.array(v, dtype=float) for k, v in out.items()}


def draw_sigma_curves(ax, curves: dict, plan: Plan):
    """Largest predicted σ against the number of configurations, plan and random (log scale)."""
    to_um = 1e6
    ax.fill_between(curves["n"], curves["random_low"] * to_um, curves["random_high"] * to_um, color="0.85",
                    label="random, 10–90 %")
    ax.plot(curves["n"], curves["random_median"] * to_um, "o-", color="0.4", label="random, median of 20")
    ax.plot(curves["n"], curves["plan"] * to_um, "s-", color="C0", label=f"plan ({plan.criterion})")
    if plan.equivalent_random is not None:
        ax.axhline(plan.largest[1] * to_um, color="C0", lw=0.8, ls=":")
        ax.annotate(f"{len(plan.rows)} planned ≈ {plan.equivalent_random} random",
                    (len(plan.rows), plan.largest[1] * to_um), textcoords="offset points", xytext=(8, 8))
    ax.set_yscale("log")
    ax.set_xlabel("configurations")
    ax.set_ylabel("largest predicted σ (µm or µrad)")
    ax.set_title(f"{plan.method}, {plan.robot.name}")
    ax.legend()
    return ax


def draw_planned_poses(ax, plan: Plan, pool_t: np.ndarray | None = None):
    """The planned platform origins in F_-1 (3-D axes), in visiting order, over the base joints."""
    base = plan.robot.base
    ring = np.vstack([base, base[:1]])
    ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], "k-", lw=1, label="base joints")
    if pool_t is not None:
        shown = pool_t[::max(1, len(pool_t) // 2000)]             # at most about 2000 dots
        ax.scatter(shown[:, 0], shown[:, 1], shown[:, 2], s=1, color="0.75", label="candidates")
    t = plan.world_t_ee
    ax.plot(t[:, 0], t[:, 1], t[:, 2], "-", color="C0", lw=0.8)
    points = ax.scatter(t[:, 0], t[:, 1], t[:, 2], c=np.arange(len(t)), cmap="viridis", s=18, label="planned")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{len(t)} planned configurations ({plan.criterion}), colour = visiting order")
    ax.legend(loc="upper left")
    return points


def write_plots(directory: Path, plan: Plan) -> list[Path]:
    """``sigma_vs_configurations.png`` and ``planned_poses.png`` in ``directory``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    directory.mkdir(parents=True, exist_ok=True)
    curves = sigma_curves(plan)
    written = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw_sigma_curves(ax, curves, plan)
    fig.tight_layout()
    written.append(directory / "sigma_vs_configurations.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    draw_planned_poses(ax, plan, plan.curves.get("pool_t"))
    fig.tight_layout()
    written.append(directory / "planned_poses.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    return written
