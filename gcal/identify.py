"""Identifiability of the geometry (§3): QR of the observation matrix in a priority order.

The campaign's factor graph is linearized in one batched pass and the
poses and lock set variables are eliminated, which leaves the paper's
observation matrix ``W`` (eq. 7) of the geometry, up to an orthogonal row
transform. Its columns, scaled to unit norm and placed in the priority
order, are QR-decomposed without pivoting: a column is identifiable when
``|R_jj|`` stays above the threshold.
"""
import math
from dataclasses import dataclass, field

import gtsam
import numpy as np

from gcal.errors import GcalInputError
from gcal.graph import Problem, State, gaussian_graph, nuisance_ordering, residual_blocks
from gcal.solve import tsqr, one_blas_thread

# |R_jj| below this (columns of unit norm) means "depends on the columns before it".
# Analytic Jacobians leave dropped columns near 1e-14 and kept ones above 1e-4.
DEFAULT_THRESHOLD = 1e-8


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
        if b.kind == "lock":
            locked[b.lock] = (b.H_lock.reshape(-1, b.H_lock.shape[2]), W.reshape(-1, W.shape[2]))
        else:
            plain.append(W.reshape(-1, W.shape[2]))
    for H_L, W in locked.values():
        d = H_L.shape[1]
        R = np.linalg.qr(np.hstack([H_L, W]), mode="r")
        plain.append(R[d:, d:])                                    # Schur complement of the set variable
    return np.vstack(plain)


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


def _unit_columns(W):
    norms = np.linalg.norm(W, axis=0)
    return W / np.where(norms > 0, norms, 1.0), norms > 0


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
        }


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
    W = paper_observation_matrix(problem, state)
    names = problem.layout.names
    counts = problem.campaign.measurement_counts()
    # Pose rows are exact where measured, and their L leg rows count instead; elsewhere the legs are exact
    # and L − 6 of their rows are equations of the geometry (paper_observation_matrix).
    n_eq = sum(v for k, v in counts.items() if k != "q") + (problem.campaign.n_legs - 6) * problem.campaign.n
    return analyse(W, names, order or problem.layout.priority_order(), method=method,
                   n_configurations=problem.campaign.n, n_equations=n_eq, threshold=threshold)
