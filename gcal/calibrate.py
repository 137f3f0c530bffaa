"""Calibration: Levenberg-Marquardt on the campaign's factor graph, with uncertainty.

The gauge comes from the identifiability analysis at the nominal robot: the
non-identifiable parameters are held at their nominal values (the paper's
convention) and only the identifiable ones are variables. Each iteration
linearizes the graph in one batched pass (:func:`gcal.graph.residual_blocks`)
and solves the damped system with :func:`gcal.solve.solve_step`: the poses
eliminated in a batch, the reduced system over the geometry and the lock
sets solved by GTSAM (``solver="gtsam"``: GTSAM eliminates the whole graph).
"""
import math
import time
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
from scipy import stats

from gcal import keys
from gcal.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.factors.registry import BY_NAME
from gcal.frame import EstimatedFrame, registration
from gcal.graph import (Block, Problem, State, Step, block_key, gaussian_graph, initial_state, nuisance_ordering,
                        residual_blocks, retract_state, row_sigmas)
from gcal.identify import Identifiability, identify_problem, r_diagonal
from gcal.lie import Frames
from gcal.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES
from gcal.robot import Robot
from gcal.simulate import simulate_design
from gcal.solve import marginal_information, solve_step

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
CONSISTENT_NOISE_SCALE = (0.5, 2.0)   # a-posteriori noise scale accepted as consistent with the stated noise
LINEARITY_TOLERANCE = 0.2             # cost rise at ±1σ may differ from ½ by this fraction (see _linearity)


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


@dataclass(frozen=True)
class Fit:
    """Goodness of fit: are the residuals what the stated noise predicts?

    ``chi2`` is the sum of the squared whitened residuals (with a robust
    kernel, of the measurements it kept: those with whitened norm up to 2k);
    ``dof`` = scalar measurements − free unknowns (6 per pose, the lock set
    variables, the identifiable parameters). ``noise_scale`` = √(chi2/dof) is
    the a-posteriori noise scale of least squares: 1 when the stated noise is
    right. ``consistent``: ``noise_scale`` in [0.5, 2] (users rarely know their
    noise better than a factor two; with thousands of residuals the strict test,
    ``p_value`` two-sided, flags a 10 % error in σ). ``linear``: the cost rises
    by ½ (within 20 %) at ±1σ along the principal axes of the covariance, so
    the linearized σ can be trusted. ``None`` where a number does not exist
    (no redundancy, a non-finite residual).
    """

    chi2: float | None
    dof: int
    reduced_chi2: float | None
    noise_scale: float | None
    p_value: float | None
    consistent: bool
    linear: bool
    advice: str = ""       # plain English, "" when all is well

    def to_json(self) -> dict:
        return {"chi2": self.chi2, "dof": self.dof, "reduced_chi2": self.reduced_chi2,
                "noise_scale": self.noise_scale, "p_value": self.p_value, "consistent": self.consistent,
                "linear": self.linear, "advice": self.advice}


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of :func:`calibrate`, like SciPy's ``OptimizeResult``: a status and a message.

    ``status`` is one of :data:`STATUSES`; ``converged`` is ``status == "converged"``.
    """

    status: str
    message: str
    iterations: int
    method: str
    nominal: Robot
    robot: Robot                      # the calibrated robot
    names: tuple[str, ...]            # parameter names, storage order
    nominal_vector: np.ndarray        # (P,)
    estimate: np.ndarray              # (P,)
    std: np.ndarray                   # (P,) 1-σ, 0 for held parameters
    identifiable: np.ndarray          # (P,) bool
    covariance: np.ndarray            # (b, b) of the identifiable parameters, storage order
    identifiability: Identifiability
    residual_rms: dict                # measurement type -> RMS of the unwhitened residual (m or rad)
    cost: float                       # final ½Σρ(r) in whitened units
    downweighted: list                # [(configuration (0-based), measurement type, weight)] with whitened norm > 2k
    fit: Fit
    state: State = field(repr=False)
    blocks: list = field(repr=False)  # residual blocks at the solution
    seconds: float = 0.0
    # With an instrument frame (layout.frame): instrument_T_base, a point p of F_-1 is measured as
    # R·p + t; std of ε in instrument_T_base·Exp(ε), [ω, v] in F_-1 axes (rad, m).
    measurement_frame: EstimatedFrame | None = None
    target_frame: EstimatedFrame | None = None      # ee_T_target of a measured pose, std likewise in F_T axes
    frame_origin: Frames | None = None         # the chart origins the estimate's frame parameters refer to
    noise_scale_applied: bool = False  # covariance multiplied by fit.reduced_chi2 (--noise-scale estimate)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def trusted(self) -> bool:
        """Converged, and the residuals agree with the stated noise."""
        return self.converged and self.fit.consistent

    @property
    def correlation(self) -> np.ndarray:
        s = np.sqrt(np.diag(self.covariance))
        return self.covariance / np.outer(s, s)

    @property
    def frames(self) -> Frames | None:
        """The estimated instrument and target frames as :class:`gcal.frame.Frames`, None in ``F_-1``."""
        if self.measurement_frame is None:
            return None
        m, t = self.measurement_frame, self.target_frame
        target = (t.rotation, t.translation) if t is not None else (self.frame_origin.ee_R_target,
                                                                      self.frame_origin.ee_t_target)
        return Frames(m.rotation, m.translation, *target)

    @property
    def rank(self) -> int:
        return int(self.identifiable.sum())

    def to_json(self) -> dict:
        """The result as JSON.

        The frames' chart coordinates are not in ``parameters`` but given as
        ``measurement_frame`` and ``target_frame`` (rotation, translation, std);
        ``rank`` counts them (39 of 48 for positions in a tracker's frame).
        """
        charts = set(INSTRUMENT_FRAME_NAMES + TARGET_FRAME_NAMES)
        out = {
            "method": self.method,
            "rank": self.rank,
            "status": self.status,
            "converged": self.converged,
            "message": self.message,
            "iterations": self.iterations,
            "fit": self.fit.to_json(),
            "noise_scale_applied": self.noise_scale_applied,
            "parameters": {n: {"nominal": float(self.nominal_vector[j]), "estimate": float(self.estimate[j]),
                               "std": _finite_or_none(self.std[j]), "identifiable": bool(self.identifiable[j])}
                           for j, n in enumerate(self.names) if n not in charts},
            "residuals": {k: _finite_or_none(v) for k, v in self.residual_rms.items()},
            "downweighted": [{"configuration": k + 1, "type": t, "weight": w} for k, t, w in self.downweighted],
        }
        if self.measurement_frame is not None:
            out["measurement_frame"] = self.measurement_frame.to_json()
        if self.target_frame is not None:
            out["target_frame"] = self.target_frame.to_json()
        return out


def _block_norms(problem: Problem, b: Block) -> np.ndarray:
    return np.linalg.norm(b.error / row_sigmas(b, problem.noise), axis=1)


def _cost_and_weights(problem, blocks, robust):
    if robust is None:
        return 0.5 * sum(float(np.sum(_block_norms(problem, b) ** 2)) for b in blocks), None
    cost, weights = 0.0, {}
    for b in blocks:
        r = _block_norms(problem, b)
        cost += float(np.sum(robust.rho(r)))
        weights[block_key(b)] = robust.weight(r)
    return cost, weights


def residual_rms(problem: Problem, blocks: list[Block]) -> dict:
    """RMS of the residuals per measurement type: ``q``, ``position``, ``orientation``, ``angle``, ``encoder``, ``lock``."""
    sq, count = {}, {}

    def add(kind, e):
        sq[kind] = sq.get(kind, 0.0) + float(np.sum(e**2))
        count[kind] = count.get(kind, 0) + e.size

    for b in blocks:
        for kind, e in BY_NAME[b.kind].summary(b):     # a full pose: its orientation and position apart
            add(kind, e)
    return {k: math.sqrt(sq[k] / count[k]) for k in sq}


# A design gets this many equations per parameter from each kind of row (its rank has saturated
# long before: the position method gains two ranks per configuration after the seventh).
SATURATION = 8


def saturating_rows(campaign: Campaign, n_params: int) -> np.ndarray:
    """Rows of ``campaign`` that give a design the rank of the whole campaign's design.

    Rows are grouped by what they measure (pose, position, inclinometers,
    which encoder angles, which lock set); of each group the first rows are
    kept, up to :data:`SATURATION` equations per parameter. A larger design
    of the same kinds of rows has the same rank; it only costs more.
    """
    n = campaign.n
    eq = (6 * campaign.has_pose + 3 * (campaign.has_position & ~campaign.has_pose) + 2 * campaign.has_alpha
          + campaign.encoder_mask.reshape(n, -1).sum(axis=1))
    lock_dims = np.zeros(n, dtype=int)
    for kind, _, rows in campaign.lock_sets().values():
        lock_dims[rows] = 2 if kind == "U" else 3
    bits = np.column_stack([campaign.has_pose, campaign.has_position, campaign.has_alpha,
                            campaign.encoder_mask.reshape(n, -1)]).astype(np.int64)
    key = bits @ (1 << np.arange(bits.shape[1], dtype=np.int64)) + (campaign.lock_set.astype(np.int64) + 1 << 15)
    _, group = np.unique(key, return_inverse=True)
    order = np.argsort(group, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(group[order]) > 0])
    rank_in_group = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    cap = np.ceil(SATURATION * n_params / np.maximum(eq + lock_dims, 1)[order]).astype(int)
    return np.sort(order[rank_in_group < cap])


def design_identifiability(problem: Problem, *, method: str, order=None, seed: int = 0,
                           repeat: int = 1) -> Identifiability:
    """Identifiability of the campaign's design at the nominal robot.

    A noise-free campaign of random configurations that measures what the
    campaign measures (:func:`gcal.simulate.simulate_design`) is analysed, as
    the paper does, on the rows :func:`saturating_rows` keeps. The measured
    campaign itself cannot be used as it is: linearized at the nominal robot
    its lock sets are not quite locked, which hides the extra
    non-identifiable parameter of a single locked joint (§4.4.4).
    """
    template = problem.campaign
    rows = saturating_rows(template, problem.layout.size)
    if rows.size < template.n:
        template = template.subset(rows)
    design, R, t = simulate_design(problem.robot, template, np.random.default_rng(seed), repeat=repeat)
    dp = Problem(problem.robot, design, problem.layout, problem.noise)
    return identify_problem(dp, initial_state(dp, guess=(R, t)), method=method, order=order)


def check_enough_data(problem: Problem, ident: Identifiability, *, method: str, order=None) -> None:
    """One clear error when the campaign identifies fewer parameters than its method can.

    The reference is a design of the campaign's rows, taken in turn, with at
    least as many configurations as the campaign and about eight equations
    per parameter. The number of configurations needed is found by growing
    such a design until it reaches the reference rank: counting equations is
    not enough (the position method gains only two ranks per configuration
    after the seventh). A campaign that already has the reference's size is
    its own reference: ``ident`` is its design's rank.
    """
    template = problem.campaign
    n_eq = sum(v for k, v in template.measurement_counts().items() if k != "q")
    per_row = max(n_eq / template.n, 1e-9)

    def design_of(n, seed):
        sub = replace(problem, campaign=template.subset(np.arange(n) % template.n))
        return design_identifiability(sub, method=method, order=order, seed=seed)

    n_full = max(template.n, math.ceil(SATURATION * problem.layout.size / per_row))
    if n_full == template.n:
        return
    full = design_of(n_full, seed=1)
    if ident.rank >= full.rank:
        return
    lo, hi = template.n, n_full                         # rank at lo < full.rank <= rank at hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if design_of(mid, seed=2).rank >= full.rank else (mid, hi)
    raise GcalInputError(f"too few configurations for method {method}: {template.n} configurations "
                         f"identify {ident.rank} parameters, the method identifies {full.rank}; "
                         f"it needs at least {hi} configurations (about "
                         f"{math.ceil(4 * problem.layout.size / per_row)} for four equations per parameter)")


def calibrate(problem: Problem, *, method: str, robust: Robust | None = None, settings: Settings = Settings(),
              order=None, design: Identifiability | None = None, progress=None,
              noise_scale: str = "stated", solver: str = "schur") -> CalibrationResult:
    """Estimate the geometry of ``problem``: the nominal robot is the start and the gauge.

    ``design``: the identifiability of this campaign's design, if already
    known (a Monte-Carlo run repeats one design); by default it is computed
    with :func:`design_identifiability` and the data are checked to be enough.
    ``progress``: optional callable ``(iteration, cost)`` after each step.
    With an instrument frame (``problem.layout.frame``) the frames' charts
    start at a rigid registration of the nominal robot to the measurements
    (:func:`gcal.frame.registration`) unless ``problem.frame_origin`` is given.

    ``noise_scale``: ``"stated"`` (the covariance follows the problem's noise
    as given) or ``"estimate"`` (the covariance is multiplied by the
    a-posteriori variance factor ``fit.reduced_chi2``).

    A run that did not converge, or whose residuals disagree with the noise,
    is returned, not raised: see ``status``, ``fit`` and ``trusted``.

    ``solver``: ``"schur"`` (poses eliminated in a batch, :mod:`gcal.solve`)
    or ``"gtsam"`` (GTSAM's elimination of the whole graph).
    Raises :class:`GcalInputError` for readings out of reach, too few
    configurations, degenerate positions for a registration, or a campaign
    whose configurations cannot estimate the parameters its design should.
    """
    if noise_scale not in ("stated", "estimate"):
        raise GcalInputError(f"--noise-scale must be 'stated' or 'estimate', got {noise_scale!r}")
    start = time.perf_counter()
    if problem.layout.frame and problem.frame_origin is None:
        problem = replace(problem, frame_origin=registration(problem.robot, problem.campaign,
                                                             target=problem.layout.target))
    state = initial_state(problem)
    ident = design
    if ident is None:
        ident = design_identifiability(problem, method=method, order=order)
        check_enough_data(problem, ident, method=method, order=order)
    names = problem.layout.names
    free = np.array(sorted(names.index(n) for n in ident.identifiable), dtype=int)

    if robust is not None:
        # A kernel switched on at the nominal robot sees every measurement as an outlier (the
        # geometry's millimetres against micrometres of noise); start it from the least-squares fit.
        state = _levenberg_marquardt(problem, state, free, None, settings, solver, progress).state
    lm = _levenberg_marquardt(problem, state, free, robust, settings, solver, progress)
    state, blocks, cost, weights, status, message, it = (lm.state, lm.blocks, lm.cost, lm.weights, lm.status,
                                                          lm.message, lm.iterations)

    ident_mask = np.zeros(len(names), bool)
    ident_mask[free] = True
    b = len(free)
    cov = np.full((b, b), np.nan)
    finite = _finite(blocks)
    if finite:
        W = marginal_information(problem, blocks, free, weights=weights, solver=solver)
        d = r_diagonal(W, ident.threshold)
        if np.any(d <= ident.threshold) and status == "converged":
            weak = [names[j] for j, dj in zip(free, d) if dj <= ident.threshold]
            raise GcalInputError(f"the campaign's configurations cannot estimate {', '.join(weak)}, although its "
                                 "design should; add configurations that move the robot more")
        if not np.any(d <= ident.threshold):
            cov = _covariance(W)
    rises = (_linearity(problem, state, blocks, free, weights, cov, robust)
             if finite and np.all(np.isfinite(cov)) else (math.inf, math.inf))
    fit = goodness_of_fit(problem, blocks, free, robust, rises, status)
    applied = noise_scale == "estimate" and fit.reduced_chi2 is not None
    if applied:
        cov = cov * fit.reduced_chi2
    std = np.zeros(len(names))
    std[free] = np.sqrt(np.diag(cov))
    down = []
    if robust is not None:
        for blk in blocks:
            w = robust.weight(_block_norms(problem, blk))
            for i in np.flatnonzero(w < robust.weight(2.0 * robust.threshold)):   # norm > 2k, either kernel
                down.append((int(blk.rows[i]), _type_name(blk), float(w[i])))
        down.sort()
    nominal_vector = problem.robot.vector(problem.layout)
    calibrated = problem.robot.with_vector(problem.layout, state.g, name=f"{problem.robot.name}-calibrated")
    frames = _estimated_frames(problem, state.g, free, cov)
    return CalibrationResult(
        status=status, message=message, iterations=it, method=method, nominal=problem.robot,
        robot=calibrated, names=names, nominal_vector=nominal_vector, estimate=state.g.copy(), std=std,
        identifiable=ident_mask, covariance=cov, identifiability=ident, residual_rms=residual_rms(problem, blocks),
        cost=cost, downweighted=down, fit=fit, state=state, blocks=blocks, seconds=time.perf_counter() - start,
        noise_scale_applied=applied, measurement_frame=frames[0], target_frame=frames[1],
        frame_origin=problem.frame_origin)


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


def _levenberg_marquardt(problem: Problem, state: State, free: np.ndarray, robust: Robust | None,
                         settings: Settings, solver: str, progress) -> _Run:
    """Levenberg-Marquardt from ``state`` with damping ``λ·I`` in whitened units, as GTSAM's.

    Ends with a status: ``converged`` only when the step or cost test and the
    gradient test (:func:`scaled_gradient`) both pass; ``no-descent`` when no
    step decreases the cost (rounding, or the damping at its cap) while the
    gradient is not small; ``non-finite``; or ``max-iterations``.
    """
    blocks = residual_blocks(problem, state)
    cost, weights = _cost_and_weights(problem, blocks, robust)
    lam = settings.initial_lambda
    status, it = "max-iterations", 0
    message = f"maximum number of iterations ({settings.max_iterations}) reached"
    iterations = range(1, settings.max_iterations + 1)
    if not (np.isfinite(cost) and _finite(blocks)):
        status, message = "non-finite", "a residual or Jacobian is NaN or infinite at the start"
        iterations = ()
    for it in iterations:
        accepted = stalled = False
        all_non_finite = True
        while True:
            step = solve_step(problem, blocks, free, weights=weights, damping=lam, solver=solver)
            trial = retract_state(state, step, free)
            trial_blocks = residual_blocks(problem, trial)
            trial_cost, trial_weights = _cost_and_weights(problem, trial_blocks, robust)
            finite = bool(np.isfinite(trial_cost)) and _finite(trial_blocks)
            all_non_finite &= not finite
            if finite and trial_cost <= cost:
                accepted = True
                break
            # As GTSAM's LM (tryLambda): a cost that moved by less than the tolerance has
            # reached rounding; raising λ would only repeat the solve (12 times at 20000
            # configurations) until rounding lets a step through.
            stalled = finite and abs(trial_cost - cost) < settings.relative_tolerance * cost
            if stalled:
                break
            lam *= 10.0
            if lam > settings.max_lambda:
                break
        if not accepted:
            grad = scaled_gradient(problem, blocks, free, weights)
            if _stationary(grad, cost, blocks, settings):
                status, message = "converged", f"converged: no step decreases the cost, scaled gradient {grad:.1e}"
            elif all_non_finite:
                status, message = "non-finite", "every trial step gave a NaN or infinite residual or Jacobian"
            elif stalled:
                status, message = "no-descent", ("no-descent: no step decreases the cost by more than rounding, "
                                                 f"but the scaled gradient is {grad:.1e}")
            else:
                status, message = "no-descent", (f"no-descent: the damping reached its cap ({settings.max_lambda:g}) "
                                                 f"with the scaled gradient at {grad:.1e}")
            break
        moved = float(np.abs(step.geometry).max()) if free.size else 0.0
        decrease = cost - trial_cost
        state, blocks, cost, weights = trial, trial_blocks, trial_cost, trial_weights
        lam = max(lam / 10.0, settings.min_lambda)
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


def _estimated_frames(problem: Problem, g, free, cov):
    """``(measurement_frame, target_frame)`` as :class:`EstimatedFrame` (None where not estimated)."""
    lay, origin = problem.layout, problem.frame_origin
    out = []
    for what, on, sl, R0, t0 in (("instrument", lay.frame, lay.frame_slice, "instrument_R_base", "instrument_t_base"),
                                 ("target", lay.target, lay.target_slice, "ee_R_target", "ee_t_target")):
        if not on:
            out.append(None)
            continue
        idx = np.arange(lay.size)[sl]
        where = np.searchsorted(free, idx)
        if not np.array_equal(free[np.minimum(where, len(free) - 1)], idx):
            raise GcalInputError(f"the campaign cannot estimate the {what} frame; if its measurements are in "
                                 "the robot's base frame, use --frame base")
        out.append(EstimatedFrame.from_chart(getattr(origin, R0), getattr(origin, t0), g[sl],
                                             cov[np.ix_(where, where)]))
    return out


def _stationary(grad: float, cost: float, blocks: list[Block], settings: Settings) -> bool:
    """The gradient test: a small scaled gradient, or residuals that are rounding (an exact fit)."""
    rows = sum(b.error.size for b in blocks)
    return grad <= settings.gradient_tolerance or math.sqrt(2.0 * cost / max(rows, 1)) <= settings.exact_fit


def _covariance(W: np.ndarray) -> np.ndarray:
    """``(WᵀW)⁻¹`` from the whitened marginal information ``W`` of the free parameters, by QR."""
    Rf = np.linalg.qr(W, mode="r")
    Rinv = np.linalg.solve(Rf, np.eye(W.shape[1]))
    return Rinv @ Rinv.T


def _finite(blocks: list[Block]) -> bool:
    """Every residual and Jacobian entry finite."""
    return all(np.all(np.isfinite(b.error)) and np.all(np.isfinite(b.H_pose)) and np.all(np.isfinite(b.H_geom))
               and (b.H_lock is None or np.all(np.isfinite(b.H_lock))) for b in blocks)


def _finite_or_none(x):
    return float(x) if x is not None and math.isfinite(x) else None


def _whitened(problem: Problem, b: Block, weights) -> np.ndarray:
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
    g_geom, c_geom = np.zeros(len(free)), np.zeros(len(free))
    g_lock, c_lock = {}, {}
    rr = 0.0
    for b in blocks:
        s = _whitened(problem, b, weights)
        r = b.error * s
        rr += float(np.sum(r**2))
        A = b.H_pose * s[..., None]
        g_pose[b.rows] += np.einsum("nmi,nm->ni", A, r)
        c_pose[b.rows] += np.einsum("nmi,nmi->ni", A, A)
        A = b.H_geom[..., free] * s[..., None]
        g_geom += np.einsum("nmj,nm->j", A, r)
        c_geom += np.einsum("nmj,nmj->j", A, A)
        if b.H_lock is not None:
            A = b.H_lock * s[..., None]
            g_lock[b.lock] = g_lock.get(b.lock, 0.0) + np.einsum("nmi,nm->i", A, r)
            c_lock[b.lock] = c_lock.get(b.lock, 0.0) + np.einsum("nmi,nmi->i", A, A)
    g = np.concatenate([g_pose.ravel(), g_geom, *g_lock.values()])
    c = np.concatenate([c_pose.ravel(), c_geom, *c_lock.values()])
    if rr == 0.0:
        return 0.0
    used = c > 0
    return float(np.max(np.abs(g[used]) / np.sqrt(c[used] * rr), initial=0.0))


def _linearity(problem: Problem, state: State, blocks: list[Block], free: np.ndarray, weights, cov: np.ndarray,
               robust: Robust | None, axes: int = 4) -> tuple[float, float]:
    """The smallest and largest cost rise ``ΔS`` at ±1σ; ½ for both when the problem is linear.

    Along each of the ``axes`` principal axes of the correlation matrix with
    the largest eigenvalues (the least determined combinations), the
    geometry is moved by ±1σ (``Δg = D·√λ·u``, so that ``ΔgᵀC⁻¹Δg = 1``); the
    poses and lock set variables follow their linear response (the
    conditional least-squares solution given ``Δg``) and then one
    Gauss-Newton step with the geometry held, so that what is measured is the
    curvature of the geometry's profile cost, not the poses' own (a pose
    moved linearly by millimetres is off its leg readings by micrometres).
    A linear problem gives ``ΔS = ½`` exactly, and so does one with no free parameter.
    """
    if not free.size:
        return 0.5, 0.5
    sd = np.sqrt(np.diag(cov))
    lam, U = np.linalg.eigh(cov / np.outer(sd, sd))

    def conditionals_at(blocks):
        """The poses and lock set variables given the geometry, as a Gaussian Bayes net at ``blocks``."""
        gfg = gaussian_graph(problem, blocks, free, weights=weights)
        return gfg.eliminatePartialSequential(nuisance_ordering(problem), gtsam.EliminateQR)[0]

    def nuisance_step(conditionals, dg):
        """Poses and lock set variables of the least-squares solution given the geometry step ``dg``."""
        given = gtsam.VectorValues()
        given.insert(keys.GEOMETRY, dg)
        delta = conditionals.optimize(given)
        n = problem.campaign.n
        pose = np.asarray(delta.vector([keys.pose(k) for k in range(n)])).reshape(n, 6)
        return Step(pose, dg, {s: np.asarray(delta.at(keys.lock_set(s))) for s in problem.lock_sets})

    at_solution = conditionals_at(blocks)
    cost0 = _cost_and_weights(problem, blocks, robust)[0]
    rises = []
    for j in np.argsort(lam)[::-1][:axes]:
        for sign in (1.0, -1.0):
            dg = sign * sd * math.sqrt(max(lam[j], 0.0)) * U[:, j]
            moved = retract_state(state, nuisance_step(at_solution, dg), free)
            moved_blocks = residual_blocks(problem, moved)
            if _finite(moved_blocks):
                step = nuisance_step(conditionals_at(moved_blocks), np.zeros(free.size))
                moved_blocks = residual_blocks(problem, retract_state(moved, step, free))
            rise = _cost_and_weights(problem, moved_blocks, robust)[0] - cost0
            rises.append(rise if math.isfinite(rise) else math.inf)
    return min(rises), max(rises)


def goodness_of_fit(problem: Problem, blocks: list[Block], free: np.ndarray,
                    robust: Robust | None, rises: tuple[float, float], status: str) -> Fit:
    """χ², degrees of freedom, p-value and advice at the solution (see :class:`Fit`).

    ``rises``: the smallest and largest cost rise at ±1σ (:func:`_linearity`).
    """
    if not _finite(blocks):
        return Fit(chi2=None, dof=0, reduced_chi2=None, noise_scale=None, p_value=None, consistent=False,
                   linear=False, advice="a residual or Jacobian is NaN or infinite: no fit to judge")
    # Each pose's 6 unknowns take their share of the redundancy of its rows by leverage,
    # h = aᵀ(Σ AᵀA)⁻¹a over the configuration's whitened pose rows a.
    info = np.zeros((problem.campaign.n, 6, 6))
    for b in blocks:
        A = b.H_pose * _whitened(problem, b, None)[..., None]
        info[b.rows] += np.einsum("nmi,nmj->nij", A, A)
    info_inv = np.linalg.pinv(info)
    chi2, m, by_type = 0.0, 0, {}                   # type -> (χ², redundancy after the poses)
    for b in blocks:
        r = _block_norms(problem, b)
        keep = np.ones(r.shape, bool) if robust is None else r <= 2.0 * robust.threshold
        A = b.H_pose * _whitened(problem, b, None)[..., None]
        leverage = np.einsum("nmi,nij,nmj->nm", A, info_inv[b.rows], A)
        kind = "lock" if b.kind == "lock" else b.kind
        x, k = float(np.sum(r[keep] ** 2)), int(keep.sum()) * b.error.shape[1]
        chi2, m = chi2 + x, m + k
        total = by_type.get(kind, (0.0, 0.0))
        by_type[kind] = (total[0] + x, total[1] + float(np.sum(1.0 - leverage[keep])))
    dims = {"U": 2, "S": 3}
    shared = sum(dims[kind] for kind, _, _ in problem.lock_sets.values()) + free.size
    unknowns = 6 * problem.campaign.n + shared
    dof = m - unknowns
    left = sum(red for _, red in by_type.values())
    by_type = {t: (x, red * (1.0 - shared / left) if left > 0 else 0.0) for t, (x, red) in by_type.items()}
    linear = all(abs(rise / 0.5 - 1.0) <= LINEARITY_TOLERANCE for rise in rises)
    if not math.isfinite(chi2) or dof <= 0:
        why = ("a residual is not finite" if not math.isfinite(chi2) else
               f"the campaign has {m} measurements for {unknowns} unknowns: nothing is left to check the fit with")
        return Fit(chi2=_finite_or_none(chi2), dof=dof, reduced_chi2=None, noise_scale=None, p_value=None,
                   consistent=False, linear=linear, advice=why)
    reduced = chi2 / dof
    scale = math.sqrt(reduced)
    p = min(1.0, 2.0 * min(stats.chi2.cdf(chi2, dof), stats.chi2.sf(chi2, dof)))
    lo, hi = CONSISTENT_NOISE_SCALE
    consistent = lo <= scale <= hi
    advice = []
    if scale > hi:
        advice.append(f"residuals are {scale:.3g}× larger than the stated noise: check --noise, the robot file, "
                      "or outliers")
        advice += _likely_causes(problem, blocks, robust, by_type)
    elif scale < lo:
        advice.append(f"residuals are {1 / scale:.3g}× smaller than the stated noise: σ is too pessimistic; give "
                      "--noise closer to the sensors' noise, or --noise-scale estimate")
    if not all(math.isfinite(rise) for rise in rises):
        advice.append("σ could not be computed: the free parameters are not determined at this estimate")
    elif not linear and (status == "converged" or consistent):   # far from the minimum it says nothing
        advice.append("the problem is not linear at the scale of its uncertainty (the cost at ±1σ rises by "
                      f"{rises[0]:.3g} to {rises[1]:.3g} instead of 0.5), so σ cannot be trusted: add "
                      "configurations, or for a locked joint a second lock set")
    return Fit(chi2=chi2, dof=dof, reduced_chi2=reduced, noise_scale=scale, p_value=float(p), consistent=consistent,
               linear=linear, advice="; ".join(advice))


def _likely_causes(problem: Problem, blocks: list[Block], robust, by_type: dict) -> list[str]:
    """Plain-English guesses at why the residuals are too large, from the patterns that give them away.

    Units: measured inclinometer angles about 57.3× (degrees) or positions about
    1000× (millimetres) the values predicted at the nominal robot. Outliers:
    the worst 2 % of the measurements hold over half of χ².
    Otherwise the measurement type with the largest misfit is named.
    ``by_type``: ``{type: (χ², redundancy)}`` (:func:`goodness_of_fit`).
    """
    causes = []
    c = problem.campaign
    for b in residual_blocks(problem, initial_state(problem)):
        if b.kind not in ("angle", "position"):
            continue
        measured = (c.alpha if b.kind == "angle" else c.position)[b.rows]
        ratio = float(np.linalg.norm(measured) / max(np.linalg.norm(measured + b.error), 1e-300))
        if b.kind == "angle" and abs(ratio / math.degrees(1.0) - 1) < 0.15:
            causes.append(f"the inclinometer angles look like degrees ({ratio:.3g}× the values predicted at the "
                          "nominal robot): give them in radians")
        if b.kind == "position" and abs(ratio / 1000.0 - 1) < 0.15:
            causes.append(f"the positions look like millimetres ({ratio:.4g}× the values predicted at the nominal "
                          "robot): give metres")
    if robust is None and not causes:
        r2 = np.sort(np.concatenate([_block_norms(problem, b) ** 2 for b in blocks]))[::-1]
        few = max(1, r2.size // 50)                     # the worst 2 % of the measurements
        if r2[:few].sum() > 0.5 * r2.sum():             # hold over half of χ² (about a tenth for Gaussian noise)
            causes.append(f"the worst {few} of {r2.size} measurements hold {100 * r2[:few].sum() / r2.sum():.0f} % "
                          "of χ²: outliers? try --robust huber")
    if not causes:
        share = {k: x / red for k, (x, red) in by_type.items() if red > 0.5}
        worst = max(share, key=share.get)
        scale = math.sqrt(share[worst])
        key = BY_NAME[worst].noise_key() if worst in BY_NAME else None
        if scale < 10 and key is not None:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there): if that "
                          f"is their noise, give --noise {key}={scale * getattr(problem.noise, key):.2g}")
        else:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there); a "
                          "wrong robot file (--robot), swapped or mislabelled columns, or wrong units give this")
    return causes


def _type_name(b: Block) -> str:
    return f"lock set {b.lock}" if b.kind == "lock" else b.kind
