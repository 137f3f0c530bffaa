"""Which configurations to measure: optimal experiment design on the predicted covariance.

A plan picks ``N`` configurations out of a pool of candidates (sampled in the
workspace, or read from a file) so that the covariance that
:func:`gcal.estimation.calibration.calibrate` would report is as small as a criterion says.
docs/planning.md defines the criteria and gives their references.

The work is in four modules: :mod:`gcal.planning.candidates` (the pool, the
poses the true robot reaches, the visiting order), :mod:`gcal.planning.information`
(each candidate's information, the criteria), :mod:`gcal.planning.search` (the
exchange algorithm) and :mod:`gcal.planning.random_campaigns` (the comparison with random
campaigns). This module reads and writes the plan file and assembles the
:class:`Plan`; the figures are in :mod:`gcal.report.plan_plots`.
"""
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcal.io.campaign import MAX_CONFIGURATIONS, MAX_FILE_BYTES, parse_lock_label
from gcal.io.campaign_sigmas import read_sigmas
from gcal.io.csv_table import check_columns, check_rows, csv_text, numbers, read_table, unit_quaternions
from gcal.analysis.design import frame_layout, identify_method
from gcal.errors import GcalInputError
from gcal.factors.encoders import predict_ujoint_angles
from gcal.factors.rod_frame import robot_rod_frame
from gcal.model.kinematics import in_reach, leg_jacobian, readings, strokes
from gcal.model.lie import base_frame, matrix_to_quaternion, quaternion_to_matrix, rot_x, rot_y
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import Robot
from gcal.simulation.simulator import Workspace
# Re-exported: the planner's public names stay importable from gcal.planning.plan.
from gcal.planning.candidates import Candidates, commanded_poses, sample_candidates, visiting_order, short_path  # noqa: F401
from gcal.planning.information import (ANGLE_SCALE, CHUNK, CRITERIA, LENGTH_SCALE, Information,  # noqa: F401
                                   candidate_information, geometry_covariance, geometry_covariance_of,
                                   indices_of, parameter_scale, position_weight)
from gcal.planning.random_campaigns import RANDOM_DRAWS, RandomCampaigns, sigma_curves  # noqa: F401
from gcal.planning.search import MAX_PASSES, RIDGE, SHORTLIST, Search, Design, optimise  # noqa: F401

DEFAULT_POOL = 5000
TARGET_COLUMNS = ("target_px", "target_py", "target_pz", "target_qw", "target_qx", "target_qy", "target_qz")
LOCK_TOLERANCE = 1e-6   # rad: how far a candidate file's lock set may be from locked on the nominal robot
Q_TOLERANCE = 1e-6      # m: how far a candidate file's q may be from the nominal readings at its target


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
    Longer than 60 lines: the checks run in the order a user fixes a file
    (columns, cells, then the poses), and one function keeps that order visible.
    """
    path = Path(path)
    where = f"{what} {path}"
    table = read_table(path, where, MAX_FILE_BYTES, MAX_CONFIGURATIONS)
    qcols = q_columns(robot)
    check_columns(table.header, TARGET_COLUMNS + (qcols if need_q else ()), where)
    strange = [h for h in table.header if re.fullmatch(r"q\d+", h) and h not in qcols]
    if strange:       # as a campaign: a leg reading of a leg this robot does not have
        raise GcalInputError(f"{where}: column {strange[0]!r} names no leg of this robot "
                             f"(legs 1…{robot.n_legs}: q1…q{robot.n_legs})")
    col = check_rows(table, where)
    target = numbers(table, TARGET_COLUMNS, where, required="a target pose is required on every row")
    t, quat = target[:, :3], target[:, 3:]
    unit_quaternions(quat, TARGET_COLUMNS[3:], where)
    R = quaternion_to_matrix(quat)
    lengths = strokes(R, t, robot)
    lo, hi = robot.leg_length
    out = np.argwhere(~(in_reach(lengths, robot) <= 0))                  # NaN: the leg cannot close at all
    if out.size:
        i, leg = out[0]
        unit = "rad" if robot.leg_type.angular else "m"
        raise GcalInputError(f"{where} row {i + 1}: the target pose needs leg {leg + 1} at {lengths[i, leg]:.6f} {unit}, "
                             f"outside the robot's {robot.leg_type.range_key} [{lo:g}, {hi:g}] {unit}")
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.linalg.cond(leg_jacobian(R, t, robot))
    bad = np.flatnonzero(~(cond < workspace.max_condition))
    if bad.size:
        raise GcalInputError(f"{where} row {bad[0] + 1}: the target pose is too close to a singular configuration "
                             f"(leg Jacobian condition {cond[bad[0]]:.3g} ≥ {workspace.max_condition:g})")
    q = None
    if all(c in col for c in qcols):
        q = numbers(table, qcols, where, required="give the leg readings on every row or none")
        nominal = readings(R, t, robot)
        off = np.argwhere(np.abs(q - nominal) > Q_TOLERANCE)
        if off.size:
            i, leg = off[0]
            raise GcalInputError(f"{where} row {i + 1}: {qcols[leg]!r} = {q[i, leg]:.9g} differs from the nominal "
                                 f"robot's reading at the target pose ({nominal[i, leg]:.9g}) by more than "
                                 f"{Q_TOLERANCE * 1e6:g} µm; was the file made for another robot?")
    elif any(c in col for c in qcols):
        raise GcalInputError(f"{where}: give all of {', '.join(qcols)} or none")
    lock, lock_set = _read_locks(where, table, spec)
    sigmas = read_sigmas(table, where, robot.n_legs, beside_readings=False)
    candidates = Candidates(R, t, lock, lock_set, str(path), sigmas)
    _check_lock_sets(where, robot, candidates)
    config = table.text("config") if "config" in col else None
    return candidates, q, config


def _read_locks(where, table, spec):
    n = table.n
    has = ("lock" in table.header, "lock_set" in table.header)
    if has[0] != has[1]:
        raise GcalInputError(f"{where}: columns 'lock' and 'lock_set' must be given together")
    if spec.method != "locked":
        if has[0] and any(table.text("lock")):
            raise GcalInputError(f"{where}: the file has lock sets but the method is {spec.method!r}")
        return ("",) * n, np.full(n, -1)
    if not has[0]:
        raise GcalInputError(f"{where}: method 'locked' needs the columns 'lock' and 'lock_set'")
    lock, ids = [], np.empty(n, dtype=int)
    for i, (label, cell) in enumerate(zip(table.text("lock"), table.text("lock_set"))):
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
        if robot.leg_type.fixed_base_joint:
            theta = predict_ujoint_angles(c.world_R_ee[rows], c.world_t_ee[rows], a, b, R0)
            R_leg = R0 @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1])
        else:
            theta, R_leg = robot_rod_frame(robot, c.world_R_ee[rows], c.world_t_ee[rows], leg - 1)
        if kind == "U":
            off = np.abs(theta - theta[0]).max(axis=1)
        else:
            R_rel = np.swapaxes(R_leg, -1, -2) @ c.world_R_ee[rows]
            off = np.linalg.norm(R_rel - R_rel[0], axis=(1, 2))
        bad = np.flatnonzero(off > LOCK_TOLERANCE)
        if bad.size:
            raise GcalInputError(f"{where} row {rows[bad[0]] + 1}: joint {kind}{leg} is not locked in lock set {s} "
                                 f"on the nominal robot (off by {off[bad[0]]:.3g} rad from the set's first row)")


def plan_csv(plan: "Plan") -> str:
    """The plan file: ``config``, ``q1…``, ``target_*``, and ``lock lock_set`` for lock methods."""
    qcols = q_columns(plan.robot)
    quat = matrix_to_quaternion(plan.world_R_ee)
    columns = {"config": np.arange(1, len(plan.rows) + 1).astype(str).tolist()}
    columns |= {c: plan.q[:, j] for j, c in enumerate(qcols)}
    columns |= {c: x for c, x in zip(TARGET_COLUMNS, np.column_stack([plan.world_t_ee, quat]).T)}
    if plan.method.startswith("locked"):
        columns |= {"lock": list(plan.lock), "lock_set": np.asarray(plan.lock_set, dtype=int).astype(str).tolist()}
    return csv_text(columns)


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
        j = int(np.argmax(self.std / parameter_scale(self.names, self.robot.architecture)))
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
              compare: bool = True, frame: str = "base", ident=None) -> Plan:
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
    orders of the same pool, seeded by ``seed``). ``ident``: the Identifiability
    the plan is for (default: identify's on the workspace; a delta's on the bed).
    """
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
    if ident is None:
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
