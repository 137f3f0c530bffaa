"""Identifiability of the geometry (§3): QR of the observation matrix in a priority order.

The campaign's factor graph is linearized in one batched pass and the
poses and lock set variables are eliminated, which leaves the paper's
observation matrix ``W`` (eq. 7) of the geometry, up to an orthogonal row
transform. Its columns, scaled to unit norm and placed in the priority
order, are QR-decomposed without pivoting: a column is identifiable when
``|R_jj|`` stays above the threshold.

:func:`campaign_identifiability` analyses a measured campaign the same way,
from its own marginal information (whitened by its noise, legs not exact),
the gauge of :func:`gcal.estimation.calibration.calibrate`; :func:`hold` checks a user's gauge.
"""
import math
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np

from gcal.errors import GcalInputError
from gcal.estimation.graph import (Problem, State, gaussian_graph, initial_state, nuisance_ordering, residual_blocks,
                        retract_state)
from gcal.estimation.schur import tsqr
from gcal.estimation.solve import marginal_information, one_blas_thread, solve_step
from gcal.factors.distance import MEASUREMENT as DISTANCE

# |R_jj| below this (columns of unit norm) means "depends on the columns before it".
# Analytic Jacobians leave dropped columns near 1e-14 and kept ones above 1e-4.
DEFAULT_THRESHOLD = 1e-8
# A delta (two rods per carriage): |R_jj| at or below this is non-identifiable in practice (docs/model.md,
# "What a delta's measurements identify"). On exact parallelograms the priority order meets columns that
# depend on the ones before to 1e-7 (a rail tilt against the offsets and other tilts: Gram-Schmidt's rounding
# over nearly dependent columns, the singular values there being 1e-16), while every column the singular
# values count stays above 1e-4 (probe, position, pose; measured, docs/model.md).
DELTA_THRESHOLD = 1e-5


def practical_threshold(layout, threshold: float = DEFAULT_THRESHOLD) -> float:
    """The |R_jj| threshold for ``layout``'s robot: :data:`DELTA_THRESHOLD` at least for a delta's legs."""
    return max(threshold, DELTA_THRESHOLD) if layout.leg_type.rods_per_actuator == 2 else threshold


def paper_observation_matrix(problem: Problem, state: State) -> np.ndarray:
    """The paper's ``W`` (eq. 7) up to an orthogonal row transform, ``(rows, P)``.

    Paper convention (§3): leg readings exact, unit weights on the other
    measurements. Where a configuration has a measured pose, the pose is exact
    instead and the leg readings are the measurements (§4.1, eq. 8). The exact
    rows fix the pose, so eliminating it is the direct kinematic model:
    ``W_k = H_G − H_T·(H_T^exact)⁻¹·H_G^exact``. With ``L > 6`` legs the
    exact leg rows fix the pose by least squares, and their ``L − 6``
    directions that no pose change reaches are equations of the geometry
    alone: they are rows of ``W`` too, with unit weight (docs/model.md). A
    lock set's shared variable is then eliminated by Householder QR of ``[H_L  W]``.

    (GTSAM's constrained-noise QR elimination does the same in one step but
    loses the rank on locked sets: it gave rank 31 for U1,S4, one more than
    can exist, so the exact rows are eliminated here by substitution.)
    """
    blocks = residual_blocks(problem, state)
    has_pose = problem.campaign.has_pose
    n, legs = problem.campaign.n, blocks[0]
    solve_rows = np.flatnonzero(~has_pose)
    if solve_rows.size == n:                                       # no exact pose: no copies
        K, redundant = exact_leg_elimination(legs.H_pose, legs.H_geom)   # (H_T^exact)⁻¹·H_G^exact
    else:
        K = np.zeros((n, 6, problem.layout.size))
        K[solve_rows], redundant = exact_leg_elimination(legs.H_pose[solve_rows], legs.H_geom[solve_rows])
        if problem.layout.frame:       # a pose measured in an instrument frame depends on the frames' charts
            pose = next(b for b in blocks if b.kind == "pose")
            K[pose.rows] = np.linalg.solve(pose.H_pose, pose.H_geom)
    plain, locked = [redundant.reshape(-1, problem.layout.size)], {}
    for b in blocks:
        if b.kind == "pose":
            continue                                               # exact; in F_-1 H_G = 0, K stays 0 there
        if b.kind == "q":                                          # measurements where the pose is exact
            rows = np.flatnonzero(has_pose[b.rows])
            W = b.H_geom[rows] - b.H_pose[rows] @ K[b.rows[rows]]
        else:
            W = b.H_geom - b.H_pose @ (K if np.array_equal(b.rows, np.arange(n)) else K[b.rows])
            if b.partner is not None:                              # a distance moves with both poses
                W = W - b.H_partner @ K[b.partner]
        if b.kind == "lock":
            locked[b.lock] = (b.H_lock.reshape(-1, b.H_lock.shape[2]), W.reshape(-1, W.shape[2]))
        else:
            plain.append(W.reshape(-1, W.shape[2]))
    for H_L, W in locked.values():
        d = H_L.shape[1]
        R = np.linalg.qr(np.hstack([H_L, W]), mode="r")
        plain.append(R[d:, d:])                                    # Schur complement of the set variable
    return np.vstack(plain)


# Configurations whose rows of W are formed and reduced together (their arrays stay in cache).
OBSERVATION_CHUNK = 1024


def observation_root(problem: Problem, state: State) -> np.ndarray:
    """:func:`paper_observation_matrix` reduced as it is formed: ``(rows, P)`` with the same ``WᵀW``.

    :data:`OBSERVATION_CHUNK` configurations at a time, each chunk's rows
    replaced by their ``R`` factor (Householder QR, :func:`gcal.estimation.schur.tsqr`):
    an orthogonal row transform of ``W``, which is all :func:`analyse` needs,
    without the whole campaign's ``W`` in memory. A lock set ties its
    configurations together through its shared variable: a campaign with
    lock sets is formed whole.
    """
    n = problem.campaign.n
    if problem.lock_sets or n <= OBSERVATION_CHUNK or DISTANCE.present(problem.campaign):   # rows that tie poses
        return paper_observation_matrix(problem, state)
    parts = []
    for k0 in range(0, n, OBSERVATION_CHUNK):
        rows = np.arange(k0, min(n, k0 + OBSERVATION_CHUNK))
        sub = replace(problem, campaign=problem.campaign.subset(rows))
        poses = State(state.world_R_ee[rows], state.world_t_ee[rows], state.g, {}, {})
        parts.append(tsqr(paper_observation_matrix(sub, poses)))
    return np.vstack(parts)


def exact_leg_elimination(H_pose: np.ndarray, H_geom: np.ndarray):
    """Legs exact: the pose change of each configuration, and what is left for the geometry.

    ``H_pose`` ``(n, L, 6)``, ``H_geom`` ``(n, L, P)`` of the leg rows. The
    rows ``H_pose·dξ + H_geom·dg = 0`` give ``dξ = −K·dg`` with ``K`` ``(n, 6, P)``:
    ``H_pose⁻¹·H_geom`` for six legs, the least-squares solution for more. With
    ``Q = [Q1 Q2]`` the full QR of ``H_pose``, the ``L − 6`` rows ``Q2ᵀ·H_geom``
    ``(n, L − 6, P)`` are the equations the readings put on the geometry alone
    (empty for six legs).
    """
    n, L, P = H_geom.shape
    if L == 6:
        return np.linalg.inv(H_pose) @ H_geom, np.zeros((n, 0, P))
    Q, R = np.linalg.qr(H_pose, mode="complete")                 # (n, L, L), (n, L, 6)
    QtG = np.swapaxes(Q, 1, 2) @ H_geom
    return np.linalg.solve(R[:, :6], QtG[:, :6]), QtG[:, 6:]


def geometry_jacobian(problem: Problem, state: State, weights=None) -> np.ndarray:
    """Whitened information of the geometry, ``(rows, P)``, after QR elimination of every other variable.

    The graph is whitened by the problem's noise and the optional robust
    ``weights`` (``{block_key: (n_b,)}``); ``gtsam.EliminateQR`` eliminates the
    poses and lock set variables and leaves ``W_r`` with ``W_rᵀW_r`` the
    marginal information of the geometry.
    """
    blocks = residual_blocks(problem, state)
    gfg = gaussian_graph(problem, blocks, np.arange(problem.layout.size), weights=weights)
    _, remaining = gfg.eliminatePartialSequential(nuisance_ordering(problem), gtsam.EliminateQR)
    A, _ = remaining.jacobian()
    if A.shape[1] != problem.layout.size:   # no equation touched the geometry
        return np.zeros((0, problem.layout.size))
    return A


# A column this much smaller than the largest is rounding (a probe's x offset under a level effector: 1e-14
# of the largest), not information: scaled to unit norm it would pass for an identifiable direction.
ZERO_COLUMN = 1e-10


def _unit_columns(W):
    norms = np.linalg.norm(W, axis=0)
    nonzero = norms > ZERO_COLUMN * (norms.max() if norms.size else 0.0)
    return W / np.where(nonzero, norms, 1.0), nonzero


def r_diagonal(W: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """``|R_jj|`` of QR without pivoting of ``W`` with unit-norm columns, in column order.

    A column whose ``|R_jj|`` falls to ``threshold`` or below is dropped, and
    the later columns are orthogonalised against the kept ones only. (Plain
    Householder QR goes on using the dropped column's round-off as a
    direction; with few spare rows that under-counted the rank: 33 instead
    of 36 for 20 inclinometer configurations.) An all-zero column gives 0.
    """
    Wn, nonzero = _unit_columns(W)
    if Wn.shape[0] > Wn.shape[1]:
        Wn = np.linalg.qr(Wn, mode="r")     # the same inner products in a square matrix
    basis = np.zeros((Wn.shape[0], 0))
    d = np.zeros(Wn.shape[1])
    for j in range(Wn.shape[1]):
        v = Wn[:, j]
        for _ in range(2):                   # Gram-Schmidt twice is as accurate as Householder
            v = v - basis @ (basis.T @ v)
        d[j] = np.linalg.norm(v) if nonzero[j] else 0.0
        if d[j] > threshold:
            basis = np.column_stack([basis, v / d[j]])
    return d


@dataclass(frozen=True)
class Identifiability:
    """Result of :func:`analyse`: what a campaign can estimate."""

    method: str                       # measurement method, as described by MethodSpec.describe()
    priority_order: tuple[str, ...]   # column order used for QR
    n_configurations: int
    n_equations: int                  # rows of W (scalar equations, legs exact)
    rank: int
    identifiable: tuple[str, ...]     # in priority order
    non_identifiable: tuple[str, ...] # in priority order
    r_diag: np.ndarray                # |R_jj| per column of priority_order (unit-norm columns)
    threshold: float                  # |R_jj| threshold used
    grouping: dict                    # {identifiable: {non-identifiable: β}}, from R1⁻¹R2
    condition_number: float           # of the identifiable columns of W (unscaled)
    rank_gap_decades: float           # log10(min kept |R_jj| / max dropped |R_jj|); inf if none dropped
    W: np.ndarray = field(repr=False) # (rows, P) reduced observation matrix, columns in priority order, up to an
                                      # orthogonal row transform (its R factor when it has more rows than columns)
    directions: object = field(default=None, repr=False)   # a delta's weak space named (gcal.analysis.directions)

    def admissible_gauge(self, names) -> bool:
        """True when fixing ``names`` leaves the other columns with full rank equal to ``rank``."""
        unknown = [n for n in names if n not in self.priority_order]
        if unknown:
            raise GcalInputError(f"gauge names unknown parameters: {', '.join(unknown)}")
        rest = [j for j, n in enumerate(self.priority_order) if n not in set(names)]
        if len(rest) != self.rank:
            return False
        return int(np.sum(r_diagonal(self.W[:, rest], self.threshold) > self.threshold)) == self.rank

    def to_json(self) -> dict:
        return {
            "method": self.method,
            "n_params": len(self.priority_order),
            "n_configurations": self.n_configurations,
            "n_equations": self.n_equations,
            "rank": self.rank,
            "priority_order": list(self.priority_order),
            "identifiable": list(self.identifiable),
            "non_identifiable": list(self.non_identifiable),
            "grouping": self.grouping,
            "condition_number": self.condition_number,
            # JSON has no infinity: null when nothing is dropped (or a dropped column is exactly zero).
            "rank_gap_decades": self.rank_gap_decades if math.isfinite(self.rank_gap_decades) else None,
            "rank_threshold": self.threshold,      # |R_jj| of a unit column at or below which a column is dropped
        } | ({} if self.directions is None else self.directions.to_json())


def analyse(W_storage: np.ndarray, names, order, *, method: str, n_configurations: int, n_equations: int,
            threshold: float = DEFAULT_THRESHOLD) -> Identifiability:
    """QR analysis of ``W_storage`` (columns in ``names`` order) in the priority ``order``."""
    order = tuple(order)
    if sorted(order) != sorted(names):
        missing = sorted(set(names) - set(order))
        extra = sorted(set(order) - set(names))
        raise GcalInputError("priority order must list every parameter once"
                             + (f"; missing {', '.join(missing)}" if missing else "")
                             + (f"; unknown {', '.join(extra)}" if extra else "")
                             + ("; duplicates" if not missing and not extra else ""))
    W = W_storage[:, [list(names).index(n) for n in order]]
    if W.shape[0] > W.shape[1]:
        W = tsqr(W)       # R with RᵀR = WᵀW: every quantity below depends on WᵀW only
    d = r_diagonal(W, threshold)
    keep = d > threshold
    ident = tuple(n for n, k in zip(order, keep) if k)
    non = tuple(n for n, k in zip(order, keep) if not k)
    W1, W2 = W[:, keep], W[:, ~keep]
    grouping = {}
    if non and ident:
        R = np.linalg.qr(np.hstack([W1, W2]), mode="r")
        b = len(ident)
        beta = np.linalg.solve(R[:b, :b], R[:b, b:])
        scale = np.abs(beta).max()
        for i, name in enumerate(ident):
            row = {nn: float(beta[i, j]) for j, nn in enumerate(non) if abs(beta[i, j]) > 1e-9 * max(scale, 1.0)}
            if row:
                grouping[name] = row
    s = np.linalg.svd(W1, compute_uv=False) if ident else np.array([1.0])
    gap = float(np.log10(d[keep].min() / d[~keep].max())) if non and d[~keep].max() > 0 else float("inf")
    return Identifiability(method=method, priority_order=order, n_configurations=n_configurations,
                           n_equations=n_equations, rank=len(ident), identifiable=ident, non_identifiable=non,
                           r_diag=d, threshold=threshold, grouping=grouping,
                           condition_number=float(s[0] / s[-1]), rank_gap_decades=gap, W=W)


@one_blas_thread
def identify_problem(problem: Problem, state: State, *, method: str, order=None,
                     threshold: float = DEFAULT_THRESHOLD) -> Identifiability:
    """Identifiability of a campaign at ``state`` (usually the nominal robot and its poses)."""
    W = observation_root(problem, state)
    return analyse(W, problem.layout.names, order or problem.layout.priority_order(), method=method,
                   n_configurations=problem.campaign.n, n_equations=equations(problem.campaign),
                   threshold=practical_threshold(problem.layout, threshold))


def equations(campaign) -> int:
    """Scalar measurements besides the leg readings: the rows of the paper's ``W`` (legs exact).

    Pose rows are exact where measured, and their leg rows count instead; elsewhere the legs are exact
    and ``n_legs − 6`` of their rows per configuration are equations of the geometry
    (:func:`paper_observation_matrix`).
    """
    counts = campaign.measurement_counts()
    return sum(v for k, v in counts.items() if k != "q") + (campaign.n_legs - 6) * campaign.n


# While a lock set's poses are re-solved (:func:`locked_consistently`) its lock rows weigh this much more than their
# stated noise. What is left of the lock's spread falls as its square (1e-4 rad at 1, 1e-10 or less at 1e4), and the
# rank gap with it; beyond 1e4 the whitened rows span too many decades for the pose's 6×6 solve.
LOCK_TIGHTENING = 1e4
LOCK_ITERATIONS = 10       # Gauss-Newton iterations at most; four or five from the DKM poses
LOCK_STEP = 1e-12          # m, rad: a step this small has converged


def locked_consistently(problem: Problem, state: State) -> State:
    """``state`` with the poses and variables of each lock set re-solved so that the lock holds exactly.

    With the geometry held at ``state.g``, the poses of the configurations
    in lock sets and the sets' shared variables are fitted to their
    measurements by Gauss-Newton, with the lock rows weighted
    :data:`LOCK_TIGHTENING` times more than their noise: the locked joint of
    one set then has one orientation to 1e-10 rad or better, and the other
    measurements (the leg readings) take the misfit. Linearized at the DKM
    poses of a robot that is not the one measured, a set is locked only to
    the robot's error (a millimetre of geometry gives about 1e-3 rad of
    spread), and that spread breaks the symmetry behind the extra
    non-identifiable parameter of a single locked joint (§4.4.4): the rank
    comes out one or more higher than the campaign can identify (30 instead
    of 29 for U1, 33 for S4). The spread is a property of the linearization
    point, not of the data's information, so the point is moved onto the
    model's constraint instead. (Analysing after the first LM iterations
    does not do it: a fitted lock set is shared only to the noise, 1e-6 rad.)
    Returns a new state; the configurations outside lock sets keep their poses.
    """
    sets = problem.lock_sets
    if not sets:
        return state
    rows = np.sort(np.concatenate([r for _, _, r in sets.values()]))
    strict = replace(problem.noise, lock=problem.noise.lock / LOCK_TIGHTENING)
    sub = replace(problem, campaign=problem.campaign.subset(rows), noise=strict)
    held = np.zeros(0, dtype=int)
    part = State(state.world_R_ee[rows], state.world_t_ee[rows], state.g, dict(state.lock_theta), dict(state.lock_R))
    for _ in range(LOCK_ITERATIONS):
        step = solve_step(sub, residual_blocks(sub, part), held, elimination="qr")
        part = retract_state(part, step, held)
        if float(np.abs(step.pose).max()) <= LOCK_STEP:
            break
    R, t = state.world_R_ee.copy(), state.world_t_ee.copy()
    R[rows], t[rows] = part.world_R_ee, part.world_t_ee
    return State(R, t, state.g.copy(), part.lock_theta, part.lock_R)


def campaign_identifiability(problem: Problem, state: State | None = None, *, method: str, order=None,
                             threshold: float = DEFAULT_THRESHOLD, solver: str = "schur") -> Identifiability:
    """What the campaign itself can estimate: QR, in the priority order, of its own marginal information.

    The campaign's graph is linearized at ``state`` (default: the nominal
    robot and its DKM poses, :func:`gcal.estimation.graph.initial_state`), with each
    lock set first made exactly locked (:func:`locked_consistently`);
    whitened by the problem's noise, its poses and lock set variables are
    eliminated by QR (``solver="schur"``: :func:`gcal.estimation.solve.marginal_information`,
    the poses in a batch; ``"gtsam"``: :func:`geometry_jacobian`, GTSAM's
    ``EliminateQR`` of the whole graph; the two give the same rank). The
    ``W_r`` left, ``W_rᵀW_r`` the geometry's marginal information, is
    analysed as the paper's ``W`` (:func:`analyse`). ``n_equations`` counts
    the scalar measurements besides the leg readings, as :func:`identify_problem`.
    """
    state = locked_consistently(problem, initial_state(problem) if state is None else state)
    if solver == "gtsam":
        W = geometry_jacobian(problem, state)
    else:
        W = marginal_information(problem, residual_blocks(problem, state), np.arange(problem.layout.size),
                                 solver=solver)
    return analyse(W, problem.layout.names, order or problem.layout.priority_order(), method=method,
                   n_configurations=problem.campaign.n, n_equations=equations(problem.campaign),
                   threshold=practical_threshold(problem.layout, threshold))


def hold(ident: Identifiability, gauge) -> Identifiability:
    """``ident`` with the user's ``gauge`` (parameter names) held instead of the priority order's choice.

    The gauge is admissible when holding it leaves the other columns with
    full column rank equal to the rank (docs/model.md): QR with the held
    parameters last must drop exactly them. Raises :class:`GcalInputError`
    naming a parameter that the gauge leaves undetermined, or one it holds
    though the campaign determines it with the others held.
    """
    gauge = tuple(gauge)
    unknown = [n for n in gauge if n not in ident.priority_order]
    if unknown or len(set(gauge)) != len(gauge):
        raise GcalInputError(f"gauge names unknown parameters: {', '.join(unknown)}" if unknown else
                             f"gauge names a parameter twice: {', '.join(gauge)}")
    order = tuple(n for n in ident.priority_order if n not in set(gauge)) + gauge
    held = analyse(ident.W, ident.priority_order, order, method=ident.method,
                   n_configurations=ident.n_configurations, n_equations=ident.n_equations,
                   threshold=ident.threshold)
    loose = [n for n in held.non_identifiable if n not in set(gauge)]
    if loose:
        raise GcalInputError(f"gauge {' '.join(gauge)} is not admissible: it leaves {', '.join(loose)} "
                             f"undetermined; the campaign identifies {ident.rank} of {len(order)} parameters, "
                             f"so hold {len(order) - ident.rank}, e.g. {' '.join(ident.non_identifiable)}")
    extra = [n for n in gauge if n in set(held.identifiable)]
    if extra:
        raise GcalInputError(f"gauge {' '.join(gauge)} is not admissible: {', '.join(extra)} need not be held "
                             f"(the campaign determines {'it' if len(extra) == 1 else 'them'} with the others "
                             f"held); hold {len(order) - ident.rank} parameters, e.g. "
                             f"{' '.join(ident.non_identifiable)}")
    return held
