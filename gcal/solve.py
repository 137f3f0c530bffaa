"""One linear step of the calibration, and the geometry's marginal information, by a batched Schur complement.

The linearized calibration graph (:func:`gcal.graph.gaussian_graph`) ties each
pose ``X(k)`` only to the geometry ``G`` and, in a lock set, to that set's
variable ``L(s)``. Given ``G`` and the ``L(s)`` the poses are independent, so
they are eliminated here in numpy, :data:`CHUNK` configurations at a time,
straight from the :class:`gcal.graph.Block` of :func:`gcal.graph.residual_blocks`
(no per-configuration ``JacobianFactor``). A configuration's whitened rows are
``[A_p | A_r]``, ``A_r = [A_G | A_L | b]``; with its pose damping ``√λ·I``::

    H_pp = A_pᵀA_p + λI,    K = H_pp⁻¹·A_pᵀA_r           (6×6 per configuration)
    P = A_r − A_p·K,   and the damping rows −√λ·K         (what its best pose leaves)

``[P; −√λK]`` are the configuration's rows with its pose eliminated: their
``PᵀP + λKᵀK`` is the Schur complement ``A_rᵀA_r − (A_pᵀA_r)ᵀK``, but without
its cancellation (the poses absorb most of the geometry's information, and the
difference of the two large terms loses it).

The rows of each lock set (and of the configurations outside the lock sets)
become one factor on ``[L(s), G]`` (or ``[G]``), handed with the damping
factors on ``G`` and ``L(s)`` to GTSAM, which eliminates the lock variables and
solves for ``G``:

- ``"cholesky"`` (ordinary Levenberg-Marquardt steps): ``HessianFactor`` of
  the rows' normal equations, in variables scaled to unit column norm, with
  GTSAM's default ``EliminatePreferCholesky``. Its step carries the squared
  condition number: 1e-10 to 3e-9 relative to GTSAM's full QR elimination
  without lock sets, up to 1e-8 with one. When GTSAM finds such a system
  indeterminate (a single locked S-joint) the step is taken by QR.
- ``"qr"`` (where the rank matters: the covariance, and steps when asked):
  ``JacobianFactor`` of the ``R`` of blocked Householder QR (TSQR) of the rows,
  ``gtsam.EliminateQR``; equal to GTSAM's full elimination to 1e-10.

The poses are back-substituted in a batch, ``ξ_k = −K_k·[δG; δL; −1]``.
``solver="gtsam"`` keeps the reference route: the whole ``gaussian_graph``
eliminated by GTSAM with ``EliminateQR``.
"""
from dataclasses import dataclass
from functools import wraps

import gtsam
import numpy as np

from gcal import keys
from gcal.errors import GcalInputError
from gcal.graph import (Block, Problem, Step, block_key, elimination_ordering, gaussian_graph, nuisance_ordering,
                        row_sigmas)

SOLVERS = ("schur", "gtsam")
ELIMINATIONS = ("cholesky", "qr")
CHUNK = 512               # configurations eliminated together: their arrays stay in cache
_TSQR_ROWS = 4096         # rows per Householder QR in the blocked reduction

_controller = None


def one_blas_thread(fn):
    """Run ``fn`` with BLAS limited to one thread (threadpoolctl).

    gcal's matrices are small (6×6 blocks, ~50 columns): threads only add
    synchronisation, and on a shared machine an OpenBLAS thread that waits
    for a busy core multiplies the time.
    """
    @wraps(fn)
    def pinned(*args, **kwargs):
        global _controller
        if _controller is None:
            from threadpoolctl import ThreadpoolController
            _controller = ThreadpoolController()
        with _controller.limit(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return pinned


@dataclass(frozen=True)
class _Columns:
    """Columns of ``A_r = [A_G (free) | A_L (d_max: the configuration's own lock set) | b]``."""

    free: np.ndarray          # geometry columns that are variables
    lock_dims: dict           # set id -> 2 (U-joint) or 3 (S-joint)
    set_of: np.ndarray        # (n,) lock set of each configuration, -1 outside

    @property
    def runs(self):
        return _runs(self.free)

    @property
    def n_free(self):
        return len(self.free)

    @property
    def width(self):
        return self.n_free + max(self.lock_dims.values(), default=0) + 1

    @property
    def groups(self):
        """Lock set ids, then -1 for the configurations outside every lock set."""
        return sorted(self.lock_dims) + [-1]

    def of_group(self, s):
        """Columns of ``A_r`` in the factor of group ``s``: ``[L(s), G, b]``, or ``[G, b]``."""
        geometry = np.arange(self.n_free)
        if s < 0:
            return np.r_[geometry, self.width - 1]
        return np.r_[self.n_free + np.arange(self.lock_dims[s]), geometry, self.width - 1]


def _columns(problem: Problem, free) -> _Columns:
    n = problem.campaign.n
    set_of = np.full(n, -1)
    count = np.zeros(n, dtype=int)
    dims = {}
    for s, (kind, _, rows) in problem.lock_sets.items():
        dims[s] = 2 if kind == "U" else 3
        set_of[rows] = s
        count[rows] += 1
    if np.any(count > 1):
        k = int(np.flatnonzero(count > 1)[0])
        raise GcalInputError(f"configuration {k + 1} belongs to more than one lock set")
    return _Columns(np.asarray(free, dtype=int), dims, set_of)


def _runs(free):
    """``[(first, stop, at)]``: ``free`` as runs of consecutive columns, ``at`` their place among the free ones."""
    free = np.asarray(free)
    if free.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(free) != 1) + 1
    starts, stops = np.r_[0, breaks], np.r_[breaks, free.size]
    return [(int(free[i]), int(free[j - 1]) + 1, int(i)) for i, j in zip(starts, stops)]


def _whiten_into(A_p, A_r, problem: Problem, b: Block, cols: _Columns, sl: slice, weight):
    """Rows ``sl`` of block ``b``, whitened by σ and √w, into ``A_p (n_b, m, 6)`` and ``A_r (n_b, m, width)``."""
    scale = 1.0 / row_sigmas(b, problem.noise)
    scale = scale if weight is None else np.sqrt(weight[sl])[:, None] * scale
    scale = scale[..., None]
    np.multiply(b.H_pose[sl], scale, out=A_p)
    # Positions and poses in the base frame measure the pose alone (H_geom is zero, Block.geometry
    # False); in an instrument frame they depend on the frame's chart columns.
    if b.geometry:
        H = b.H_geom[sl]
        for first, stop, at in cols.runs:
            np.multiply(H[..., first:stop], scale, out=A_r[..., at:at + stop - first])
    if b.lock >= 0:
        nf = cols.n_free
        np.multiply(b.H_lock[sl], scale, out=A_r[..., nf:nf + cols.lock_dims[b.lock]])
    np.multiply(b.error[sl][..., None], -scale, out=A_r[..., -1:])


@dataclass
class _Reduced:
    """The poses eliminated: back-substitution matrices and the reduced rows' factors per group."""

    cols: _Columns
    K: np.ndarray | None      # (n, 6, width) H_pp⁻¹·[H_pG | H_pL | h_p], or None
    normal: dict              # group -> (c, c) XᵀX of the rows X = [P; −√λK] over its columns ("cholesky")
    root: dict                # group -> R with RᵀR = XᵀX ("qr")


def tsqr(X: np.ndarray) -> np.ndarray:
    """``R`` with ``RᵀR = XᵀX``: Householder QR of blocks of rows, then of their stacked ``R``s."""
    while X.shape[0] > _TSQR_ROWS:
        X = np.vstack([np.linalg.qr(X[i:i + _TSQR_ROWS], mode="r") for i in range(0, X.shape[0], _TSQR_ROWS)])
    return np.linalg.qr(X, mode="r") if X.shape[0] > X.shape[1] else X


def _fill_chunk(A_p, A_r, problem: Problem, blocks, w, cols: _Columns, k0: int, k1: int) -> None:
    """Whitened rows of configurations ``k0:k1``, block after block, into ``A_p (c, m, 6)``, ``A_r (c, m, width)``.

    ``w``: each block's robust weights or None. Rows a configuration does not
    have are left as they are (zero).
    """
    c = k1 - k0
    top = np.zeros(c, dtype=int)
    for b, wb in zip(blocks, w):
        i0, i1 = np.searchsorted(b.rows, (k0, k1))
        if i0 == i1:
            continue
        rows = b.error.shape[1]
        if i1 - i0 == c and np.all(top == top[0]):  # every configuration: write in place
            r = slice(top[0], top[0] + rows)
            _whiten_into(A_p[:, r], A_r[:, r], problem, b, cols, slice(i0, i1), wb)
            top += rows
            continue
        part_p, part_r = np.zeros((i1 - i0, rows, 6)), np.zeros((i1 - i0, rows, cols.width))
        _whiten_into(part_p, part_r, problem, b, cols, slice(i0, i1), wb)
        at = b.rows[i0:i1] - k0
        where = (at[:, None], top[at][:, None] + np.arange(rows))
        A_p[where] = part_p
        A_r[where] = part_r
        top[at] += rows


def _reduce(problem: Problem, blocks, cols: _Columns, weights, damping, elimination, back_substitution=True):
    """Eliminate every pose, :data:`CHUNK` configurations at a time (see the module's docstring).

    ``elimination``: ``"cholesky"`` sums the rows' normal matrices per group,
    ``"qr"`` their ``R`` factors. ``back_substitution``: also keep ``K (n, 6, width)``.
    """
    n = problem.campaign.n
    w = [None if weights is None else weights.get(block_key(b)) for b in blocks]
    n_rows = np.zeros(n, dtype=int)
    for b in blocks:
        n_rows[b.rows] += b.error.shape[1]
    m = int(n_rows.max())
    K = np.empty((n, 6, cols.width)) if back_substitution else None
    normal, root = {}, {}
    A_p = np.zeros((CHUNK, m, 6))                  # each configuration's rows [A_p | A_r], zero-padded
    A_r = np.zeros((CHUNK, m, cols.width))
    P = np.empty((CHUNK, m, cols.width))           # what is left of them once the pose is eliminated
    K_chunk = np.empty((CHUNK, 6, cols.width))
    eye = damping * np.eye(6)
    # Where every block covers every configuration, each chunk overwrites the same entries: no zeroing.
    uniform = all(len(b.rows) == n for b in blocks)
    for k0 in range(0, n, CHUNK):
        k1 = min(n, k0 + CHUNK)
        c = k1 - k0
        if c < CHUNK:
            A_p, A_r, P, K_chunk = A_p[:c], A_r[:c], P[:c], K_chunk[:c]
        if k0 and not uniform:
            A_p[:] = 0.0
            A_r[:] = 0.0
        _fill_chunk(A_p, A_r, problem, blocks, w, cols, k0, k1)
        A_pT = A_p.transpose(0, 2, 1)
        Kc = K[k0:k1] if back_substitution else K_chunk
        np.matmul(np.linalg.inv(A_pT @ A_p + eye), A_pT @ A_r, out=Kc)
        np.matmul(A_p, Kc, out=P)
        np.subtract(A_r, P, out=P)                     # the residual rows of each configuration's best pose
        set_of = cols.set_of[k0:k1]
        for s in cols.groups:
            ks = np.flatnonzero(set_of == s) if cols.lock_dims else np.arange(c)
            if ks.size == 0:
                continue
            g = cols.of_group(s)
            parts = [P if ks.size == c else P[ks]]
            if damping > 0:                             # the pose's damping rows: 0 − √λ·K
                parts.append(np.sqrt(damping) * (Kc if ks.size == c else Kc[ks]))
            parts = [(X if not cols.lock_dims else X[..., g]).reshape(-1, len(g)) for X in parts]
            if elimination == "qr":
                root.setdefault(s, []).append(tsqr(np.vstack(parts)))
            else:
                normal[s] = normal.get(s, 0.0) + sum(X.T @ X for X in parts)
    root = {s: tsqr(np.vstack(parts)) for s, parts in root.items()}
    return _Reduced(cols, K, normal, root)


def _graph(red: _Reduced, damping):
    """The reduced system as a ``GaussianFactorGraph`` on ``L(s)`` and ``G``, and the column scales ``D``.

    ``"cholesky"`` factors are in variables ``z`` with ``δ = D·z``, ``D`` the
    inverse column norms: without it the lock variables (σ 1e-6) and the
    geometry differ in scale by many decades. Returns ``(graph, {key: D})``.
    """
    cols = red.cols
    scale = {keys.GEOMETRY: np.ones(cols.n_free)}
    scale.update({keys.lock_set(s): np.ones(d) for s, d in cols.lock_dims.items()})
    if red.normal:
        geometry = sum(np.diag(M)[-cols.n_free - 1:-1] for M in red.normal.values())
        scale[keys.GEOMETRY] = 1.0 / np.sqrt(np.where(geometry > 0, geometry, 1.0))
        for s, M in red.normal.items():
            if s >= 0:
                diag = np.diag(M)[:cols.lock_dims[s]]
                scale[keys.lock_set(s)] = 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0))
    gfg = gtsam.GaussianFactorGraph()
    for s, R in red.root.items():
        d = cols.lock_dims.get(s, 0)
        unit = gtsam.noiseModel.Unit.Create(R.shape[0])
        if s < 0:
            gfg.add(gtsam.JacobianFactor(keys.GEOMETRY, R[:, :-1], R[:, -1], unit))
        else:
            gfg.add(gtsam.JacobianFactor(keys.lock_set(s), R[:, :d], keys.GEOMETRY, R[:, d:-1], R[:, -1], unit))
    for s, M in red.normal.items():
        d = cols.lock_dims.get(s, 0)
        D = np.r_[scale[keys.lock_set(s)] if d else [], scale[keys.GEOMETRY], 1.0]
        M = M * np.outer(D, D)
        f = float(M[-1, -1])
        if s < 0:
            gfg.add(gtsam.HessianFactor(keys.GEOMETRY, M[:-1, :-1], M[:-1, -1], f))
        else:
            gfg.add(gtsam.HessianFactor(keys.lock_set(s), keys.GEOMETRY, M[:d, :d], M[:d, d:-1], M[:d, -1],
                                        M[d:-1, d:-1], M[d:-1, -1], f))
    if damping > 0:                                 # rows √λ·I on δ = D·z
        for key, D in scale.items():
            gfg.add(gtsam.JacobianFactor(key, np.diag(np.sqrt(damping) * D), np.zeros(len(D)),
                                         gtsam.noiseModel.Unit.Create(len(D))))
    return gfg, scale


def _lock_ordering(cols: _Columns) -> gtsam.Ordering:
    order = gtsam.Ordering()
    for s in sorted(cols.lock_dims):
        order.push_back(keys.lock_set(s))
    return order


def _solve_reduced(red: _Reduced, damping):
    """``(δG, {s: δL(s)})`` from GTSAM's elimination of the reduced graph, lock variables first."""
    gfg, scale = _graph(red, damping)
    order = _lock_ordering(red.cols)
    order.push_back(keys.GEOMETRY)
    delta = gfg.optimize(order, gtsam.EliminateQR) if red.root else gfg.optimize(order)   # default: PreferCholesky
    return (scale[keys.GEOMETRY] * np.asarray(delta.at(keys.GEOMETRY)),
            {s: scale[keys.lock_set(s)] * np.asarray(delta.at(keys.lock_set(s))) for s in red.cols.lock_dims})


@one_blas_thread
def solve_step(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None, damping: float = 0.0,
               solver: str = "schur", elimination: str = "cholesky") -> Step:
    """The Gauss-Newton / Levenberg-Marquardt step of the system :func:`gcal.graph.gaussian_graph` builds.

    ``blocks``: :func:`gcal.graph.residual_blocks` at the current state;
    ``free``: geometry columns that are variables; ``weights``: optional
    robust weights ``{block_key: (n_b,)}``; ``damping``: ``λ`` (rows ``√λ·I``
    on every variable). ``solver``: ``"schur"`` (poses eliminated in numpy,
    the reduced system solved by GTSAM with ``elimination`` ``"cholesky"`` or
    ``"qr"``) or ``"gtsam"`` (the full graph, ``EliminateQR``).
    Returns the tangent step of every variable (:class:`gcal.graph.Step`).
    """
    _check(solver, elimination)
    if solver == "gtsam":
        gfg = gaussian_graph(problem, blocks, free, weights=weights, damping=damping)
        return Step.from_values(problem, gfg.optimize(elimination_ordering(problem), gtsam.EliminateQR))
    cols = _columns(problem, free)
    red = _reduce(problem, blocks, cols, weights, damping, elimination)
    try:
        dg, lock = _solve_reduced(red, damping)
    except RuntimeError:                            # GTSAM: normal equations indeterminate; QR holds the rank
        if elimination == "qr":
            raise
        red = _reduce(problem, blocks, cols, weights, damping, "qr")
        dg, lock = _solve_reduced(red, damping)
    return _back_substitute(red, dg, lock)


def _back_substitute(red: _Reduced, dg, lock) -> Step:
    """Every pose from ``δG`` and the ``δL(s)``: ``ξ_k = −K_k·[δG; δL; −1]``, in a batch."""
    cols = red.cols
    x = np.zeros((len(cols.set_of), cols.width))   # [δG, δL of the configuration's set, −1]
    x[:, :cols.n_free] = dg
    x[:, -1] = -1.0
    for s, d in cols.lock_dims.items():
        x[cols.set_of == s, cols.n_free:cols.n_free + d] = lock[s]
    return Step(-np.einsum("nij,nj->ni", red.K, x), dg, lock)


@one_blas_thread
def nuisance_response(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None):
    """``δG (len(free),) -> Step``: the least-squares poses and lock variables of the undamped system, ``δG`` held.

    What GTSAM's conditionals of the poses and lock variables given ``G`` give.
    The poses are eliminated by QR once; a call solves each lock set's ``R``
    rows for ``δL(s)`` and back-substitutes the poses. With ``free`` empty
    (``δG`` of size 0): the Gauss-Newton step with the geometry held.
    """
    red = _reduce(problem, blocks, _columns(problem, free), weights, 0.0, "qr")

    def given(dg):
        dg = np.asarray(dg, dtype=float)
        lock = {}
        for s, d in red.cols.lock_dims.items():
            R = red.root[s]                             # columns [L(s), G, b]
            lock[s] = np.linalg.lstsq(R[:, :d], R[:, -1] - R[:, d:-1] @ dg, rcond=None)[0]
        return _back_substitute(red, dg, lock)
    return given


@one_blas_thread
def marginal_information(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None,
                         solver: str = "schur") -> np.ndarray:
    """``W (rows, len(free))`` with ``WᵀW`` the marginal information of the free geometry.

    Whitened by the problem's noise and the optional robust ``weights``, with
    the poses and the lock set variables eliminated by QR (the rank of ``W``
    is what matters here: see :func:`gcal.identify.r_diagonal`); the
    covariance of the free parameters is ``(WᵀW)⁻¹``. ``solver="gtsam"``: the
    full graph of every geometry column eliminated by ``gtsam.EliminateQR``,
    the free columns kept.
    """
    _check(solver, "qr")
    if solver == "gtsam":
        gfg = gaussian_graph(problem, blocks, np.arange(problem.layout.size), weights=weights)
        _, remaining = gfg.eliminatePartialSequential(nuisance_ordering(problem), gtsam.EliminateQR)
        A, _ = remaining.jacobian()
        if A.shape[1] != problem.layout.size:   # no equation touched the geometry
            return np.zeros((0, len(free)))
        return A[:, free]
    cols = _columns(problem, free)
    gfg, _ = _graph(_reduce(problem, blocks, cols, weights, 0.0, "qr", back_substitution=False), 0.0)
    if cols.lock_dims:
        _, gfg = gfg.eliminatePartialSequential(_lock_ordering(cols), gtsam.EliminateQR)
    A, _ = gfg.jacobian()
    return A


def _check(solver, elimination):
    if solver not in SOLVERS:
        raise GcalInputError(f"--solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if elimination not in ELIMINATIONS:
        raise ValueError(f"elimination must be one of {', '.join(ELIMINATIONS)}, got {elimination!r}")
