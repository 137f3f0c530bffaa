"""The poses of a linearized campaign eliminated in a batch: a Schur complement in numpy, chunk by chunk.

The linearized calibration graph (:func:`gcal.estimation.graph.gaussian_graph`) ties each
pose ``X(k)`` only to the geometry ``G`` and, in a lock set, to that set's
variable ``L(s)``. Given ``G`` and the ``L(s)`` the poses are independent, so
they are eliminated here in numpy, :data:`CHUNK` configurations at a time,
straight from the :class:`gcal.estimation.graph.Block` of :func:`gcal.estimation.graph.residual_blocks`
(no per-configuration ``JacobianFactor``). A configuration's whitened rows are
``[A_p | A_r]``, ``A_r = [A_G | A_L | b]``; with its pose damping ``√λ·I``::

    H_pp = A_pᵀA_p + λI,    K = H_pp⁻¹·A_pᵀA_r           (6×6 per configuration)
    P = A_r − A_p·K,   and the damping rows −√λ·K         (what its best pose leaves)

``[P; −√λK]`` are the configuration's rows with its pose eliminated: their
``PᵀP + λKᵀK`` is the Schur complement ``A_rᵀA_r − (A_pᵀA_r)ᵀK``, but without
its cancellation (the poses absorb most of the geometry's information, and the
difference of the two large terms loses it). The rows of each lock set (and of
the configurations outside the lock sets) are summed into one factor on
``[L(s), G]`` (or ``[G]``): their normal matrix (``"cholesky"``) or the ``R``
of their blocked Householder QR (``"qr"``, :func:`tsqr`). :mod:`gcal.estimation.solve`
hands these to GTSAM. The poses are back-substituted in a batch,
``ξ_k = −K_k·[δG; δL; −1]`` (:func:`back_substitute`).

A block over two poses (a distance, ``Block.partner``) ties configuration
``k`` to ``j``: given ``G`` they are no longer independent, so the pair is
eliminated as one: its rows ``[A_k 0; 0 A_j; a_k a_j]`` with a 12-column pose
block, and ``K`` of 12 rows split between the two (:func:`_reduce_pairs`).
Each configuration is in at most one pair, so this is exact.
"""
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gcal.factors.locked_joint import lock_dimension
from gcal.errors import GcalInputError
from gcal.estimation.graph import Block, Problem, Step, block_key, row_sigmas

CHUNK = 512               # configurations eliminated together: their arrays stay in cache
_TSQR_ROWS = 4096         # rows per Householder QR in the blocked reduction


@dataclass(frozen=True)
class Columns:
    """Columns of ``A_r = [A_G (free) | A_L (d_max: the configuration's own lock set) | b]``.

    ``b`` has ``n_rhs`` columns when several right-hand sides share one
    linearization (the blocks' errors then have a last axis of that size).
    """

    free: np.ndarray          # geometry columns that are variables
    lock_dims: dict           # set id -> 2 (U-joint) or 3 (S-joint)
    set_of: np.ndarray        # (n,) lock set of each configuration, -1 outside
    n_rhs: int = 1            # columns of b

    @cached_property
    def runs(self):
        """``free`` as runs of consecutive columns (:func:`_runs`), for the whitening of every block and chunk."""
        return _runs(self.free)

    @property
    def n_free(self):
        return len(self.free)

    @property
    def width(self):
        return self.n_free + max(self.lock_dims.values(), default=0) + self.n_rhs

    @property
    def groups(self):
        """Lock set ids, then -1 for the configurations outside every lock set."""
        return sorted(self.lock_dims) + [-1]

    def of_group(self, s):
        """Columns of ``A_r`` in the factor of group ``s``: ``[L(s), G, b]``, or ``[G, b]``."""
        geometry, rhs = np.arange(self.n_free), np.arange(self.width - self.n_rhs, self.width)
        if s < 0:
            return np.r_[geometry, rhs]
        return np.r_[self.n_free + np.arange(self.lock_dims[s]), geometry, rhs]


def columns(problem: Problem, free, n_rhs: int = 1) -> Columns:
    n = problem.campaign.n
    set_of = np.full(n, -1)
    count = np.zeros(n, dtype=int)
    dims = {}
    for s, (kind, _, rows) in problem.lock_sets.items():
        dims[s] = lock_dimension(kind)
        set_of[rows] = s
        count[rows] += 1
    if np.any(count > 1):
        k = int(np.flatnonzero(count > 1)[0])
        raise GcalInputError(f"configuration {k + 1} belongs to more than one lock set")
    return Columns(np.asarray(free, dtype=int), dims, set_of, n_rhs)


def _runs(free):
    """``[(first, stop, at)]``: ``free`` as runs of consecutive columns, ``at`` their place among the free ones."""
    free = np.asarray(free)
    if free.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(free) != 1) + 1
    starts, stops = np.r_[0, breaks], np.r_[breaks, free.size]
    return [(int(free[i]), int(free[j - 1]) + 1, int(i)) for i, j in zip(starts, stops)]


def _scale(problem: Problem, b: Block, sl, weight):
    """``(n_b, m, 1)`` whitening factors of the rows ``sl`` of block ``b``: 1/σ, times √w with robust weights."""
    scale = 1.0 / row_sigmas(b, problem.noise)[sl]
    scale = scale if weight is None else np.sqrt(weight[sl])[:, None] * scale
    return scale[..., None]


def _whiten_into(A_p, A_r, problem: Problem, b: Block, cols: Columns, sl, weight):
    """Rows ``sl`` (a slice or indices) of block ``b``, whitened by σ and √w, into ``A_p (n_b, m, 6)`` and
    ``A_r (n_b, m, width)``."""
    scale = _scale(problem, b, sl, weight)
    np.multiply(b.H_pose[sl], scale, out=A_p)
    # Positions and poses in the base frame measure the pose alone (H_geom is zero, Block.geometry
    # False); in an instrument frame they depend on the frame's chart columns.
    if b.geometry:
        b.whiten_geom_into(A_r[..., :cols.n_free], scale, sl, cols.free, cols.runs)
    if b.lock >= 0:
        nf = cols.n_free
        np.multiply(b.H_lock[sl], scale, out=A_r[..., nf:nf + cols.lock_dims[b.lock]])
    e = b.error[sl]
    np.multiply(e[..., None] if e.ndim == 2 else e, -scale, out=A_r[..., -cols.n_rhs:])


class Workspace:
    """The back-substitution array ``K`` kept from one elimination of a campaign to the next.

    ``K`` is ``(n, 6, width)``: 200 MB at 100000 configurations, whose pages
    the kernel maps and zeroes again at the first touch of every fresh array
    (a tenth of a second each). The steps of one Levenberg-Marquardt run
    share one; a :class:`Reduced` made with it is valid until the next
    elimination into it.
    """

    def __init__(self):
        self._K = None

    def K(self, shape) -> np.ndarray:
        """An uninitialised float64 array of ``shape``, the one of the last call when the shape is the same."""
        if self._K is None or self._K.shape != tuple(shape):
            self._K = None                             # the old one freed before the new one is mapped
            self._K = np.empty(shape)
        return self._K


@dataclass
class Reduced:
    """The poses eliminated: back-substitution matrices and the reduced rows' factors per group."""

    cols: Columns
    K: np.ndarray | None      # (n, 6, width) H_pp⁻¹·[H_pG | H_pL | h_p], or None
    normal: dict              # group -> (c, c) XᵀX of the rows X = [P; −√λK] over its columns ("cholesky")
    root: dict                # group -> R with RᵀR = XᵀX ("qr")


def spd_inverse(H: np.ndarray) -> np.ndarray:
    """Inverses of a stack ``(c, d, d)`` of symmetric positive definite matrices, by Cholesky.

    Vectorised over the stack, entry by entry (``d`` small): twice as fast
    as ``np.linalg.inv``, which calls LAPACK once per 6×6 matrix. A matrix
    that is not positive definite gives NaN, not an exception.
    """
    d = H.shape[-1]
    T = np.moveaxis(H, 0, -1).copy()               # (d, d, c): entry (i, j) of every matrix, contiguous
    L = np.zeros_like(T)
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(d):
            L[j, j] = np.sqrt(T[j, j] - (L[j, :j] ** 2).sum(axis=0))
            L[j + 1:, j] = (T[j + 1:, j] - (L[j + 1:, :j] * L[j, :j]).sum(axis=1)) / L[j, j]
        M = np.zeros_like(T)                        # L⁻¹, lower triangular, row by row
        for i in range(d):
            M[i, i] = 1.0 / L[i, i]
            M[i, :i] = -(L[i, :i, None] * M[:i, :i]).sum(axis=0) * M[i, i]
    M = np.moveaxis(M, -1, 0)
    return np.swapaxes(M, 1, 2) @ M                # H⁻¹ = L⁻ᵀ·L⁻¹


def tsqr(X: np.ndarray) -> np.ndarray:
    """``R`` with ``RᵀR = XᵀX``: Householder QR of blocks of rows, then of their stacked ``R``s."""
    while X.shape[0] > _TSQR_ROWS:
        X = np.vstack([np.linalg.qr(X[i:i + _TSQR_ROWS], mode="r") for i in range(0, X.shape[0], _TSQR_ROWS)])
    return np.linalg.qr(X, mode="r") if X.shape[0] > X.shape[1] else X


def _fill(A_p, A_r, problem: Problem, blocks, w, cols: Columns, ks: np.ndarray) -> None:
    """Whitened rows of the configurations ``ks``, block after block, into ``A_p (c, m, 6)``, ``A_r (c, m, width)``.

    ``w``: each block's robust weights or None. Rows a configuration does not
    have are left as they are (zero).
    """
    c = len(ks)
    top = np.zeros(c, dtype=int)
    for b, wb in zip(blocks, w):
        pos = np.searchsorted(b.rows, ks)
        hit = b.rows[np.minimum(pos, len(b.rows) - 1)] == ks
        if not hit.any():
            continue
        rows = b.error.shape[1]
        if hit.all() and pos[-1] - pos[0] == c - 1 and np.all(top == top[0]):   # a run of the block: in place
            r = slice(top[0], top[0] + rows)
            _whiten_into(A_p[:, r], A_r[:, r], problem, b, cols, slice(pos[0], pos[-1] + 1), wb)
            top += rows
            continue
        at = np.flatnonzero(hit)
        part_p, part_r = np.zeros((at.size, rows, 6)), np.zeros((at.size, rows, cols.width))
        _whiten_into(part_p, part_r, problem, b, cols, pos[at], wb)
        where = (at[:, None], top[at][:, None] + np.arange(rows))
        A_p[where] = part_p
        A_r[where] = part_r
        top[at] += rows


def _eliminate(A_p, A_r, Kc, P, set_of, cols: Columns, damping, elimination, normal, root) -> None:
    """Eliminate the poses of rows ``[A_p | A_r]`` (``A_p (c, m, d)``, ``d`` = 6 or 12 for a pair) into ``Kc``
    ``(c, d, width)`` and ``P``, and add what is left to each group's factor (``normal``, ``root``)."""
    A_pT = A_p.transpose(0, 2, 1)
    np.matmul(spd_inverse(A_pT @ A_p + damping * np.eye(A_p.shape[-1])), A_pT @ A_r, out=Kc)
    np.matmul(A_p, Kc, out=P)
    np.subtract(A_r, P, out=P)                     # the residual rows of each configuration's best pose
    c = len(set_of)
    for s in cols.groups:
        ks = np.flatnonzero(set_of == s) if cols.lock_dims else np.arange(c)
        if ks.size == 0 or (s < 0 and cols.n_free == 0):   # no rows, or no unknown left in them
            continue
        g = cols.of_group(s)
        parts = [P if ks.size == c else P[ks]]
        if damping > 0:                             # the pose's damping rows: 0 − √λ·K
            parts.append(Kc if ks.size == c else Kc[ks])
        parts = [(X if not cols.lock_dims else X[..., g]).reshape(-1, len(g)) for X in parts]
        if elimination == "qr":
            scaled = parts[:1] + [np.sqrt(damping) * X for X in parts[1:]]
            root.setdefault(s, []).append(tsqr(np.vstack(scaled)))
        else:
            M = parts[0].T @ parts[0]
            if damping > 0:
                M += damping * (parts[1].T @ parts[1])
            normal[s] = normal.get(s, 0.0) + M


def reduce_poses(problem: Problem, blocks, cols: Columns, weights, damping, elimination, back_substitution=True,
                 workspace: Workspace | None = None):
    """Eliminate every pose, :data:`CHUNK` configurations at a time (see the module's docstring).

    ``elimination``: ``"cholesky"`` sums the rows' normal matrices per group,
    ``"qr"`` their ``R`` factors. ``back_substitution``: also keep ``K (n, 6, width)``,
    in ``workspace`` when one is given.
    The two poses of a block over two configurations (a distance) are eliminated together (:func:`_reduce_pairs`).
    """
    n = problem.campaign.n
    w = [None if weights is None else weights.get(block_key(b)) for b in blocks]
    pairs = [(b, wb) for b, wb in zip(blocks, w) if b.partner is not None]
    w = [wb for b, wb in zip(blocks, w) if b.partner is None]
    blocks = [b for b in blocks if b.partner is None]
    n_rows = np.zeros(n, dtype=int)
    for b in blocks:
        n_rows[b.rows] += b.error.shape[1]
    m = int(n_rows.max())
    shape = (n, 6, cols.width)
    K = (np.empty(shape) if workspace is None else workspace.K(shape)) if back_substitution or pairs else None
    normal, root = {}, {}
    single = np.ones(n, dtype=bool)
    for b, _ in pairs:
        single[b.rows] = single[b.partner] = False
    single = np.arange(n) if single.all() else np.flatnonzero(single)
    A_p = np.zeros((CHUNK, m, 6))                  # each configuration's rows [A_p | A_r], zero-padded
    A_r = np.zeros((CHUNK, m, cols.width))
    P = np.empty((CHUNK, m, cols.width))           # what is left of them once the pose is eliminated
    K_chunk = np.empty((CHUNK, 6, cols.width))
    # Where every block covers every configuration, each chunk overwrites the same entries: no zeroing.
    uniform = all(len(b.rows) == n for b in blocks)
    for i0 in range(0, len(single), CHUNK):
        ks = single[i0:i0 + CHUNK]
        c = len(ks)
        if c < CHUNK:
            A_p, A_r, P, K_chunk = A_p[:c], A_r[:c], P[:c], K_chunk[:c]
        if i0 and not uniform:
            A_p[:] = 0.0
            A_r[:] = 0.0
        _fill(A_p, A_r, problem, blocks, w, cols, ks)
        Kc = K[ks[0]:ks[-1] + 1] if back_substitution and c == ks[-1] - ks[0] + 1 else K_chunk
        _eliminate(A_p, A_r, Kc, P, cols.set_of[ks], cols, damping, elimination, normal, root)
        if back_substitution and Kc is K_chunk:
            K[ks] = Kc
    for b, wb in pairs:
        _reduce_pairs(problem, blocks, w, b, wb, cols, m, damping, elimination, K, normal, root)
    root = {s: tsqr(np.vstack(parts)) for s, parts in root.items()}
    return Reduced(cols, K if back_substitution else None, normal, root)


def _reduce_pairs(problem: Problem, blocks, w, pair: Block, w_pair, cols: Columns, m, damping, elimination, K,
                  normal, root) -> None:
    """Eliminate the two poses of each row of ``pair`` together: a 12-column pose block per pair.

    A pair's rows are its first configuration's rows (columns ``ξ_k``), its second's (``ξ_j``) and the
    pair's own row (both): ``[A_k 0; 0 A_j; a_k a_j]``, so the elimination is exact, as GTSAM's of the
    whole graph. Their ``K`` (12 rows) gives each pose's back-substitution.
    """
    if cols.lock_dims:
        raise GcalInputError("a distance between two configurations cannot be combined with lock sets")
    n_pair, extra = len(pair.rows), pair.error.shape[1]
    for i0 in range(0, n_pair, CHUNK):
        sl = slice(i0, min(n_pair, i0 + CHUNK))
        first, second = pair.rows[sl], pair.partner[sl]
        c = len(first)
        A_p, A_r = np.zeros((c, 2 * m + extra, 12)), np.zeros((c, 2 * m + extra, cols.width))
        for half, ks in enumerate((first, second)):
            order = np.argsort(ks)
            part_p, part_r = np.zeros((c, m, 6)), np.zeros((c, m, cols.width))
            _fill(part_p, part_r, problem, blocks, w, cols, ks[order])
            A_p[order, half * m:(half + 1) * m, 6 * half:6 * half + 6] = part_p
            A_r[order, half * m:(half + 1) * m] = part_r
        _whiten_into(A_p[:, 2 * m:, :6], A_r[:, 2 * m:], problem, pair, cols, sl, w_pair)
        A_p[:, 2 * m:, 6:] = pair.H_partner[sl] * _scale(problem, pair, sl, w_pair)
        Kc = np.empty((c, 12, cols.width))
        _eliminate(A_p, A_r, Kc, np.empty_like(A_r), np.full(c, -1), cols, damping, elimination, normal, root)
        K[first], K[second] = Kc[:, :6], Kc[:, 6:]


def back_substitute(red: Reduced, dg, lock, rhs: int = 0) -> Step:
    """Every pose from ``δG`` and the ``δL(s)``: ``ξ_k = −K_k·[δG; δL; −1]``, in a batch.

    ``rhs``: which column of ``b`` (the others get 0).
    """
    cols, (n, _, width) = red.cols, red.K.shape
    x = np.zeros(width)                             # [δG, 0, −1]: the lock columns below, set by set
    x[:cols.n_free] = dg
    x[width - cols.n_rhs + rhs] = -1.0
    pose = -(red.K.reshape(-1, width) @ x).reshape(n, 6)
    for s, d in cols.lock_dims.items():
        rows = cols.set_of == s
        pose[rows] -= red.K[rows, :, cols.n_free:cols.n_free + d] @ lock[s]
    return Step(pose, dg, lock)
