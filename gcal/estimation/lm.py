"""Levenberg-Marquardt on the campaign's factor graph: the robust kernels, the stopping rule and the loop.

Each iteration linearizes the graph in one batched pass
(:func:`gcal.estimation.graph.residual_blocks`) and solves the damped system with
:func:`gcal.estimation.solve.solve_step`: the poses eliminated in a batch, the reduced
system over the geometry and the lock sets solved by GTSAM
(``solver="gtsam"``: GTSAM eliminates the whole graph).
"""
import math
from dataclasses import dataclass, field

import numpy as np

from gcal.errors import GcalInputError
from gcal.estimation.graph import Block, Problem, State, block_key, residual_blocks, retract_state, row_sigmas
from gcal.estimation.schur import Workspace
from gcal.estimation.solve import solve_step

ROBUST_KERNELS = ("huber", "cauchy")


@dataclass(frozen=True)
class Robust:
    """A robust kernel on the whitened norm ``r`` of each measurement (one block of one configuration)."""

    kernel: str = "huber"     # "huber" or "cauchy"
    threshold: float = 3.0    # k, in standard deviations

    def __post_init__(self):
        if self.kernel not in ROBUST_KERNELS:
            raise GcalInputError(f"--robust must be one of {', '.join(ROBUST_KERNELS)}, got {self.kernel!r}")
        if not (self.threshold > 0):
            raise GcalInputError(f"robust threshold must be positive, got {self.threshold!r}")

    def weight(self, r):
        k = self.threshold
        if self.kernel == "huber":
            return np.where(r <= k, 1.0, k / np.maximum(r, 1e-300))
        return 1.0 / (1.0 + (r / k) ** 2)

    def rho(self, r):
        k = self.threshold
        if self.kernel == "huber":
            return np.where(r <= k, 0.5 * r**2, k * (r - 0.5 * k))
        return 0.5 * k**2 * np.log1p((r / k) ** 2)


STATUSES = ("converged", "max-iterations", "no-descent", "non-finite")


@dataclass(frozen=True)
class Settings:
    """Stopping rule of the Levenberg-Marquardt loop.

    Converged means both tests pass: the step test (a step changes the cost
    by less than ``relative_tolerance`` of itself, or moves no geometry
    parameter by more than ``step_tolerance``) and the gradient test (the
    scaled gradient, :func:`scaled_gradient`, is at most
    ``gradient_tolerance``; or the data are fitted exactly, the RMS whitened
    residual below ``exact_fit``, where the residuals are rounding and their
    angle with the Jacobian means nothing).
    """

    max_iterations: int = 100
    relative_tolerance: float = 1e-10   # stop when a step changes the cost by less than this fraction
    step_tolerance: float = 1e-13       # or when no geometry parameter moves more than this (m, rad)
    gradient_tolerance: float = 1e-5    # and the scaled gradient is below this
    exact_fit: float = 1e-6             # or the RMS whitened residual is below this (noise-free data)
    # Damping λ·I in whitened units (see gaussian_graph), as GTSAM's LM: raised ×10 after a
    # failed step, lowered ÷10 after a good one.
    initial_lambda: float = 1e-5
    min_lambda: float = 1e-9
    max_lambda: float = 1e10


def block_norms(problem: Problem, b: Block) -> np.ndarray:
    return np.linalg.norm(b.error / row_sigmas(b, problem.noise), axis=1)


def cost_and_weights(problem, blocks, robust):
    if robust is None:
        return 0.5 * sum(float(np.sum(block_norms(problem, b) ** 2)) for b in blocks), None
    cost, weights = 0.0, {}
    for b in blocks:
        r = block_norms(problem, b)
        cost += float(np.sum(robust.rho(r)))
        weights[block_key(b)] = robust.weight(r)
    return cost, weights


@dataclass
class _Run:
    """Where one Levenberg-Marquardt run ended."""

    state: State
    blocks: list
    cost: float
    weights: dict | None
    status: str
    message: str
    iterations: int


@dataclass(frozen=True)
class _Loop:
    """What stays fixed during one Levenberg-Marquardt run."""

    problem: Problem
    free: np.ndarray
    robust: Robust | None
    settings: Settings
    solver: str
    evaluate: object           # (problem, state) -> list[Block], :func:`gcal.estimation.graph.residual_blocks`
    workspace: Workspace = field(default_factory=Workspace)   # the steps' elimination arrays, reused


@dataclass
class _Trial:
    """The outcome of the damped steps of one iteration (:func:`_damped_step`)."""

    lam: float
    accepted: bool = False
    stalled: bool = False
    all_non_finite: bool = True
    step: object = None
    state: State | None = None
    blocks: list | None = None
    cost: float = math.inf
    weights: dict | None = None


def levenberg_marquardt(problem: Problem, state: State, free: np.ndarray, robust: Robust | None,
                         settings: Settings, solver: str, progress, evaluate=residual_blocks) -> _Run:
    """Levenberg-Marquardt from ``state`` with damping ``λ·I`` in whitened units, as GTSAM's.

    Ends with a status: ``converged`` only when the step or cost test and the
    gradient test (:func:`scaled_gradient`) both pass; ``no-descent`` when no
    step decreases the cost (rounding, or the damping at its cap) while the
    gradient is not small; ``non-finite``; or ``max-iterations``.
    ``evaluate``: the linearization, :func:`gcal.estimation.graph.residual_blocks` by default.
    """
    loop = _Loop(problem, free, robust, settings, solver, evaluate)
    blocks = evaluate(problem, state)
    cost, weights = cost_and_weights(problem, blocks, robust)
    lam = settings.initial_lambda
    status, it = "max-iterations", 0
    message = f"maximum number of iterations ({settings.max_iterations}) reached"
    iterations = range(1, settings.max_iterations + 1)
    if not (np.isfinite(cost) and all_finite(blocks)):
        status, message = "non-finite", "a residual or Jacobian is NaN or infinite at the start"
        iterations = ()
    for it in iterations:
        trial = _damped_step(loop, state, blocks, cost, weights, lam)
        if not trial.accepted:
            status, message = _without_a_step(loop, blocks, cost, weights, trial)
            break
        moved = float(np.abs(trial.step.geometry).max()) if free.size else 0.0
        decrease = cost - trial.cost
        state, blocks, cost, weights = trial.state, trial.blocks, trial.cost, trial.weights
        lam = max(trial.lam / 10.0, settings.min_lambda)
        if progress is not None:
            progress(it, cost)
        relative = decrease / max(cost + decrease, 1e-300)
        if relative <= settings.relative_tolerance or moved < settings.step_tolerance:
            grad = scaled_gradient(problem, blocks, free, weights)
            if _stationary(grad, cost, blocks, settings):
                status = "converged"
                message = (f"converged: relative cost decrease {relative:.1e}, largest geometry step {moved:.1e}, "
                           f"scaled gradient {grad:.1e}")
                break
    return _Run(state, blocks, cost, weights, status, message, it)


def _damped_step(loop: _Loop, state: State, blocks: list[Block], cost: float, weights, lam: float) -> _Trial:
    """Steps with ``λ`` raised ×10 until one does not increase the cost, or rounding or the cap stop it."""
    out = _Trial(lam)
    while True:
        step = solve_step(loop.problem, blocks, loop.free, weights=weights, damping=out.lam, solver=loop.solver,
                          workspace=loop.workspace)
        trial = retract_state(state, step, loop.free)
        trial_blocks = loop.evaluate(loop.problem, trial)
        trial_cost, trial_weights = cost_and_weights(loop.problem, trial_blocks, loop.robust)
        finite = bool(np.isfinite(trial_cost)) and all_finite(trial_blocks)
        out.all_non_finite &= not finite
        if finite and trial_cost <= cost:
            out.accepted, out.step, out.state, out.blocks = True, step, trial, trial_blocks
            out.cost, out.weights = trial_cost, trial_weights
            return out
        # As GTSAM's LM (tryLambda): a cost that moved by less than the tolerance has
        # reached rounding; raising λ would only repeat the solve (12 times at 20000
        # configurations) until rounding lets a step through.
        out.stalled = finite and abs(trial_cost - cost) < loop.settings.relative_tolerance * cost
        if out.stalled:
            return out
        out.lam *= 10.0
        if out.lam > loop.settings.max_lambda:
            return out


def _without_a_step(loop: _Loop, blocks: list[Block], cost: float, weights, trial: _Trial) -> tuple[str, str]:
    """``(status, message)`` of a run that found no step decreasing the cost."""
    grad = scaled_gradient(loop.problem, blocks, loop.free, weights)
    if _stationary(grad, cost, blocks, loop.settings):
        return "converged", f"converged: no step decreases the cost, scaled gradient {grad:.1e}"
    if trial.all_non_finite:
        return "non-finite", "every trial step gave a NaN or infinite residual or Jacobian"
    if trial.stalled:
        return "no-descent", ("no-descent: no step decreases the cost by more than rounding, "
                              f"but the scaled gradient is {grad:.1e}")
    return "no-descent", (f"no-descent: the damping reached its cap ({loop.settings.max_lambda:g}) "
                          f"with the scaled gradient at {grad:.1e}")


def _stationary(grad: float, cost: float, blocks: list[Block], settings: Settings) -> bool:
    """The gradient test: a small scaled gradient, or residuals that are rounding (an exact fit)."""
    rows = sum(b.error.size for b in blocks)
    return grad <= settings.gradient_tolerance or math.sqrt(2.0 * cost / max(rows, 1)) <= settings.exact_fit


def all_finite(blocks: list[Block]) -> bool:
    """Every residual and Jacobian entry finite (``H_geom`` of a pose-only measurement is zero by definition)."""
    return all(np.isfinite(b.error).all() and np.isfinite(b.H_pose).all()
               and (not b.geometry or b.geom_finite())
               and (b.H_lock is None or np.isfinite(b.H_lock).all())
               and (b.H_partner is None or np.isfinite(b.H_partner).all()) for b in blocks)


def whitening_factors(problem: Problem, b: Block, weights) -> np.ndarray:
    """``(n_b, m)`` factor that whitens the rows of block ``b``: 1/σ, times √w with a robust kernel."""
    scale = np.broadcast_to(1.0 / row_sigmas(b, problem.noise), b.error.shape)
    if weights is not None and block_key(b) in weights:
        scale = scale * np.sqrt(weights[block_key(b)])[:, None]
    return scale


def scaled_gradient(problem: Problem, blocks: list[Block], free: np.ndarray, weights=None) -> float:
    """The gradient test of the LM loop, in whitened units: ``max_j |J_jᵀr| / (‖J_j‖·‖r‖)``.

    ``r`` is the whitened residual vector, ``J_j`` a column of the whitened
    Jacobian (every pose, lock set variable and free parameter). This is the
    cosine of the angle between the residuals and each direction the
    unknowns can move them in (MINPACK's ``gtol`` measure): 0 at a
    stationary point, at most 1, independent of units and of the noise level.
    """
    n = problem.campaign.n
    g_pose, c_pose = np.zeros((n, 6)), np.zeros((n, 6))
    g_geom, c_geom = np.zeros(problem.layout.size), np.zeros(problem.layout.size)
    g_lock, c_lock = {}, {}
    rr = 0.0
    for b in blocks:
        s = whitening_factors(problem, b, weights)
        r = b.error * s
        rr += float(np.sum(r**2))
        A = b.H_pose * s[..., None]
        g_pose[b.rows] += np.einsum("nmi,nm->ni", A, r)
        c_pose[b.rows] += np.einsum("nmi,nmi->ni", A, A)
        if b.partner is not None:                      # a distance moves with its second pose too
            B = b.H_partner * s[..., None]
            np.add.at(g_pose, b.partner, np.einsum("nmi,nm->ni", B, r))
            np.add.at(c_pose, b.partner, np.einsum("nmi,nmi->ni", B, B))
        if b.geometry:                                 # every column at once: one pass over the geometry Jacobian
            g, c = b.geom_gradient(r, s)
            g_geom += g
            c_geom += c
        if b.H_lock is not None:
            A = b.H_lock * s[..., None]
            g_lock[b.lock] = g_lock.get(b.lock, 0.0) + np.einsum("nmi,nm->i", A, r)
            c_lock[b.lock] = c_lock.get(b.lock, 0.0) + np.einsum("nmi,nmi->i", A, A)
    g_geom, c_geom = g_geom[free], c_geom[free]
    g = np.concatenate([g_pose.ravel(), g_geom, *g_lock.values()])
    c = np.concatenate([c_pose.ravel(), c_geom, *c_lock.values()])
    if rr == 0.0:
        return 0.0
    used = c > 0
    return float(np.max(np.abs(g[used]) / np.sqrt(c[used] * rr), initial=0.0))
