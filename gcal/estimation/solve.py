"""One linear step of the calibration, and the geometry's marginal information, with the poses eliminated in a batch.

The poses are eliminated by :mod:`gcal.estimation.schur` (a batched Schur complement,
:data:`gcal.estimation.schur.CHUNK` configurations at a time). The reduced rows of each
lock set (and of the configurations outside the lock sets) become one factor
on ``[L(s), G]`` (or ``[G]``), handed with the damping factors on ``G`` and
``L(s)`` to GTSAM, which eliminates the lock variables and solves for ``G``:

- ``"cholesky"`` (ordinary Levenberg-Marquardt steps): ``HessianFactor`` of
  the rows' normal equations, in variables scaled to unit column norm, with
  GTSAM's default ``EliminatePreferCholesky``. Its step carries the squared
  condition number: 1e-10 to 3e-9 relative to GTSAM's full QR elimination
  without lock sets, up to 1e-8 with one. When GTSAM finds such a system
  indeterminate (a single locked S-joint) the step is taken by QR.
- ``"qr"`` (where the rank matters: the covariance, and steps when asked):
  ``JacobianFactor`` of the ``R`` of blocked Householder QR (TSQR) of the rows,
  ``gtsam.EliminateQR``; equal to GTSAM's full elimination to 1e-10.

The poses are back-substituted in a batch. ``solver="gtsam"`` keeps the
reference route: the whole ``gaussian_graph`` eliminated by GTSAM with
``EliminateQR``.
"""
from dataclasses import dataclass, replace
from functools import wraps

import gtsam
import numpy as np

from gcal.factors import keys
from gcal.errors import GcalInputError
from gcal.estimation.graph import Block, Problem, Step, elimination_ordering, gaussian_graph, nuisance_ordering
from gcal.estimation.schur import Columns, Reduced, Workspace, back_substitute, columns, reduce_poses

SOLVERS = ("schur", "gtsam")
ELIMINATIONS = ("cholesky", "qr")
# |R_jj| of unit-norm columns above which Cholesky of the normal matrix may stand for QR: its pivot R_jj² is then
# 1e-10 or more, six decades above the rounding ε of the squared system (see marginalize).
CLEARLY_DETERMINED = 1e-5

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


def _graph(red: Reduced, damping):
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


def _lock_ordering(cols: Columns) -> gtsam.Ordering:
    order = gtsam.Ordering()
    for s in sorted(cols.lock_dims):
        order.push_back(keys.lock_set(s))
    return order


def _solve_reduced(red: Reduced, damping):
    """``(δG, {s: δL(s)})`` from GTSAM's elimination of the reduced graph, lock variables first."""
    gfg, scale = _graph(red, damping)
    order = _lock_ordering(red.cols)
    order.push_back(keys.GEOMETRY)
    delta = gfg.optimize(order, gtsam.EliminateQR) if red.root else gfg.optimize(order)   # default: PreferCholesky
    return (scale[keys.GEOMETRY] * np.asarray(delta.at(keys.GEOMETRY)),
            {s: scale[keys.lock_set(s)] * np.asarray(delta.at(keys.lock_set(s))) for s in red.cols.lock_dims})


@one_blas_thread
def solve_step(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None, damping: float = 0.0,
               solver: str = "schur", elimination: str = "cholesky", workspace: Workspace | None = None) -> Step:
    """The Gauss-Newton / Levenberg-Marquardt step of the system :func:`gcal.estimation.graph.gaussian_graph` builds.

    ``blocks``: :func:`gcal.estimation.graph.residual_blocks` at the current state;
    ``free``: geometry columns that are variables; ``weights``: optional
    robust weights ``{block_key: (n_b,)}``; ``damping``: ``λ`` (rows ``√λ·I``
    on every variable). ``solver``: ``"schur"`` (poses eliminated in numpy,
    the reduced system solved by GTSAM with ``elimination`` ``"cholesky"`` or
    ``"qr"``) or ``"gtsam"`` (the full graph, ``EliminateQR``). ``workspace``: a
    :class:`gcal.estimation.schur.Workspace` the steps of one run share.
    Returns the tangent step of every variable (:class:`gcal.estimation.graph.Step`).
    """
    _check(solver, elimination)
    if solver == "gtsam":
        gfg = gaussian_graph(problem, blocks, free, weights=weights, damping=damping)
        return Step.from_values(problem, gfg.optimize(elimination_ordering(problem), gtsam.EliminateQR))
    cols = columns(problem, free)
    red = reduce_poses(problem, blocks, cols, weights, damping, elimination, workspace=workspace)
    try:
        dg, lock = _solve_reduced(red, damping)
    except RuntimeError:                            # GTSAM: normal equations indeterminate; QR holds the rank
        if elimination == "qr":
            raise
        red = reduce_poses(problem, blocks, cols, weights, damping, "qr", workspace=workspace)
        dg, lock = _solve_reduced(red, damping)
    return back_substitute(red, dg, lock)


@dataclass(frozen=True)
class Marginal:
    """The poses and lock set variables of a linearized campaign eliminated by QR, once, for two uses."""

    information: np.ndarray   # W (rows, len(free)): WᵀW is the marginal information of the free geometry
    response: object          # δG (len(free),) -> Step: the nuisance's response, as nuisance_response gives


@one_blas_thread
def marginalize(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None,
                solver: str = "schur") -> Marginal:
    """:func:`marginal_information` and :func:`nuisance_response` from one elimination (``"schur"``).

    Without lock sets the reduced rows' normal matrix is factored by
    Cholesky in unit-diagonal scaling, where every free parameter is clearly
    determined (each ``|R_jj|`` of the unit-norm columns above
    :data:`CLEARLY_DETERMINED`, six decades above rounding in the squared
    system); the covariance it gives has the same rounding as QR's
    (``κ²·ε`` either way). Otherwise, and with lock sets, the rows are
    reduced by QR, which resolves ``|R_jj|`` down to the rank threshold.
    ``solver="gtsam"``: each by its GTSAM route.
    """
    _check(solver, "qr")
    if solver == "gtsam":
        return Marginal(marginal_information(problem, blocks, free, weights=weights, solver="gtsam"),
                        _gtsam_response(problem, blocks, free, weights=weights))
    cols = columns(problem, free)
    if not cols.lock_dims:
        red = reduce_poses(problem, blocks, cols, weights, 0.0, "cholesky")
        W = _cholesky_root(red.normal.get(-1))
        if W is not None:
            return Marginal(W, _response(red))
    red = reduce_poses(problem, blocks, cols, weights, 0.0, "qr")
    return Marginal(_information(red), _response(red))


def _cholesky_root(M) -> np.ndarray | None:
    """Upper ``W`` with ``WᵀW`` the ``G`` block of ``M`` (columns ``[G, b]``); None unless clearly full rank."""
    if M is None or M.shape[0] < 2:
        return None
    N = M[:-1, :-1]
    diag = np.diag(N)
    if not np.all(diag > 0):
        return None
    D = 1.0 / np.sqrt(diag)
    try:
        R = np.linalg.cholesky(N * np.outer(D, D)).T
    except np.linalg.LinAlgError:
        return None
    return R / D if np.all(np.abs(np.diag(R)) > CLEARLY_DETERMINED) else None


@one_blas_thread
def nuisance_response(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None,
                      solver: str = "schur"):
    """``δG (len(free),) -> Step``: the least-squares poses and lock variables of the undamped system, ``δG`` held.

    What GTSAM's conditionals of the poses and lock variables given ``G`` give.
    The poses are eliminated by QR once; a call solves each lock set's ``R``
    rows for ``δL(s)`` and back-substitutes the poses. With ``free`` empty
    (``δG`` of size 0): the Gauss-Newton step with the geometry held.
    ``solver="gtsam"``: the conditionals of GTSAM's elimination of the whole graph.
    """
    _check(solver, "qr")
    if solver == "gtsam":
        return _gtsam_response(problem, blocks, free, weights=weights)
    return _response(reduce_poses(problem, blocks, columns(problem, free), weights, 0.0, "qr"))


def _response(red: Reduced, rhs: int = 0):
    """``δG -> Step`` of a QR reduction, for column ``rhs`` of its ``b``."""
    nr = red.cols.n_rhs

    def given(dg):
        dg = np.asarray(dg, dtype=float)
        lock = {}
        for s, d in red.cols.lock_dims.items():
            R = red.root[s]                             # columns [L(s), G, b]
            lock[s] = np.linalg.lstsq(R[:, :d], R[:, rhs - nr] - R[:, d:-nr] @ dg, rcond=None)[0]
        return back_substitute(red, dg, lock, rhs)
    return given


@one_blas_thread
def held_steps(problem: Problem, blocks: list[Block], free: np.ndarray, errors: list, *, weights=None,
               solver: str = "schur") -> list[Step]:
    """Gauss-Newton steps of the poses and lock variables, the geometry held, for several errors at once.

    ``blocks``: the linearization (its Jacobians and whitening), with the
    geometry columns ``free``; ``errors``: a list of right-hand sides, each a
    list of one array per block shaped as its ``error`` (the residuals at
    points near the linearization). ``"schur"``: one elimination of the poses
    serves them all; ``"gtsam"``: GTSAM eliminates the whole graph for each.
    """
    _check(solver, "qr")
    if not errors:
        return []
    if solver == "gtsam":
        return [_gtsam_response(problem, [replace(b, error=e) for b, e in zip(blocks, rhs)], free,
                                weights=weights)(np.zeros(len(free))) for rhs in errors]
    stacked = [replace(b, error=np.stack([rhs[i] for rhs in errors], axis=-1)) for i, b in enumerate(blocks)]
    red = reduce_poses(problem, stacked, columns(problem, free[:0], n_rhs=len(errors)), weights, 0.0, "qr")
    return [_response(red, j)(np.zeros(0)) for j in range(len(errors))]


def _gtsam_response(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None):
    """:func:`nuisance_response` by GTSAM: the poses' and lock variables' Gaussian Bayes net given ``G``."""
    gfg = gaussian_graph(problem, blocks, free, weights=weights)
    conditionals = gfg.eliminatePartialSequential(nuisance_ordering(problem), gtsam.EliminateQR)[0]

    def given(dg):
        values = gtsam.VectorValues()
        values.insert(keys.GEOMETRY, dg)
        delta = conditionals.optimize(values)
        n = problem.campaign.n
        pose = np.asarray(delta.vector([keys.pose(k) for k in range(n)])).reshape(n, 6)
        return Step(pose, dg, {s: np.asarray(delta.at(keys.lock_set(s))) for s in problem.lock_sets})
    return given


@one_blas_thread
def marginal_information(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None,
                         solver: str = "schur") -> np.ndarray:
    """``W (rows, len(free))`` with ``WᵀW`` the marginal information of the free geometry.

    Whitened by the problem's noise and the optional robust ``weights``, with
    the poses and the lock set variables eliminated by QR (the rank of ``W``
    is what matters here: see :func:`gcal.estimation.identifiability.r_diagonal`); the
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
    return _information(reduce_poses(problem, blocks, columns(problem, free), weights, 0.0, "qr",
                                     back_substitution=False))


def _information(red: Reduced) -> np.ndarray:
    """``W`` of a QR reduction: its factors in a graph, the lock variables eliminated by GTSAM's QR."""
    gfg, _ = _graph(red, 0.0)
    if red.cols.lock_dims:
        _, gfg = gfg.eliminatePartialSequential(_lock_ordering(red.cols), gtsam.EliminateQR)
    return gfg.jacobian()[0]


def _check(solver, elimination):
    if solver not in SOLVERS:
        raise GcalInputError(f"--solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if elimination not in ELIMINATIONS:
        raise ValueError(f"elimination must be one of {', '.join(ELIMINATIONS)}, got {elimination!r}")
