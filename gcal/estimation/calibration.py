"""Calibration: Levenberg-Marquardt on the campaign's factor graph, with uncertainty.

The gauge comes from the campaign's own information at the nominal robot
(:func:`gcal.estimation.identifiability.campaign_identifiability`): the parameters it cannot
determine are held at their nominal values (the paper's convention), or the
user's admissible choice is; only the others are variables. The loop is
:mod:`gcal.estimation.lm`; the goodness of fit and the linearity check :mod:`gcal.estimation.fit`.
"""
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors.registry import BY_NAME, geometry_vector
from gcal.estimation.fit import Fit, covariance_of_information, finite_or_none, linearity_rises
from gcal.estimation.frame import EstimatedFrame, registration
from gcal.estimation.graph import Block, Problem, State, initial_state, residual_blocks
from gcal.estimation.gauge import Reference, campaign_gauge
from gcal.estimation.goodness import goodness_of_fit
from gcal.estimation.identifiability import Identifiability, r_diagonal
from gcal.model.lie import Frames
from gcal.estimation.lm import (ROBUST_KERNELS, STATUSES, Robust, Settings, block_norms,  # noqa: F401 (tests)
                                cost_and_weights, all_finite, levenberg_marquardt, scaled_gradient)
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES
from gcal.model.robot import Robot
from gcal.estimation.solve import marginalize

__all__ = ["CalibrationResult", "Fit", "Robust", "Settings", "STATUSES", "ROBUST_KERNELS", "calibrate",
           "goodness_of_fit", "residual_rms", "scaled_gradient"]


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
        """Converged, the residuals agree with the stated noise, and the base stayed where the robot file has it."""
        return self.converged and self.fit.consistent and self.frame_advice is None

    @property
    def frame_advice(self) -> str | None:
        """Why the measurements look like they are in another frame than the base (:mod:`gcal.estimation.base_motion`), or None."""
        from gcal.estimation.base_motion import frame_advice
        return frame_advice(self)

    @property
    def correlation(self) -> np.ndarray:
        s = np.sqrt(np.diag(self.covariance))
        return self.covariance / np.outer(s, s)

    @property
    def frames(self) -> Frames | None:
        """The estimated instrument and target frames as :class:`gcal.estimation.frame.Frames`, None in ``F_-1``."""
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
            "frame_advice": self.frame_advice,
            "noise_scale_applied": self.noise_scale_applied,
            "parameters": {n: {"nominal": float(self.nominal_vector[j]), "estimate": float(self.estimate[j]),
                               "std": finite_or_none(self.std[j]), "identifiable": bool(self.identifiable[j])}
                           for j, n in enumerate(self.names) if n not in charts},
            "residuals": {k: finite_or_none(v) for k, v in self.residual_rms.items()},
            "downweighted": [{"configuration": k + 1, "type": t, "weight": w} for k, t, w in self.downweighted],
        }
        if self.measurement_frame is not None:
            out["measurement_frame"] = self.measurement_frame.to_json()
        if self.target_frame is not None:
            out["target_frame"] = self.target_frame.to_json()
        return out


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


def calibrate(problem: Problem, *, method: str, robust: Robust | None = None, settings: Settings = Settings(),
              order=None, design: Identifiability | None = None, gauge=None, reference: Reference | None = None,
              progress=None,
              noise_scale: str = "stated", solver: str = "schur") -> CalibrationResult:
    """Estimate the geometry of ``problem``: the nominal robot is the start and the gauge.

    The parameters held at their nominal values (the gauge) are those the
    campaign's own marginal information cannot determine, by QR in the
    priority ``order``, and the campaign is checked to identify as much as
    its method can when a ``reference`` is given (:func:`gcal.estimation.gauge.campaign_gauge`;
    the API gives :data:`gcal.analysis.design.SIMULATED_REFERENCE`). ``gauge``: the
    user's own choice of parameters to hold (names), checked as admissible
    on the campaign's information (:func:`gcal.estimation.identifiability.hold`).
    ``design``: an identifiability already known whose identifiable set is
    used as is, unchecked (a Monte-Carlo run repeats one design).
    ``progress``: optional callable ``(iteration, cost)`` after each step.
    With an instrument frame (``problem.layout.frame``) the frames' charts
    start at a rigid registration of the nominal robot to the measurements
    (:func:`gcal.estimation.frame.registration`) unless ``problem.frame_origin`` is given.

    ``noise_scale``: ``"stated"`` (the covariance follows the problem's noise
    as given) or ``"estimate"`` (the covariance is multiplied by the
    a-posteriori variance factor ``fit.reduced_chi2``).

    A run that did not converge, or whose residuals disagree with the noise,
    is returned, not raised: see ``status``, ``fit`` and ``trusted``.

    ``solver``: ``"schur"`` (poses eliminated in a batch) or ``"gtsam"`` (GTSAM's whole graph).
    Raises :class:`GcalInputError` for readings out of reach, too few or too
    clustered configurations, a gauge that is not admissible, degenerate
    positions for a registration, or a campaign whose configurations cannot
    estimate at the solution what they could at the nominal robot.
    """
    if noise_scale not in ("stated", "estimate"):
        raise GcalInputError(f"--noise-scale must be 'stated' or 'estimate', got {noise_scale!r}")
    start = time.perf_counter()
    if problem.layout.frame and problem.frame_origin is None:
        problem = replace(problem, frame_origin=registration(problem.robot, problem.campaign,
                                                             target=problem.layout.target))
    state = initial_state(problem)
    ident = design or campaign_gauge(problem, state, method=method, order=order, gauge=gauge, reference=reference)
    names = problem.layout.names
    free = np.array(sorted(names.index(n) for n in ident.identifiable), dtype=int)
    if robust is not None:
        # A kernel switched on at the nominal robot sees every measurement as an outlier (the
        # geometry's millimetres against micrometres of noise); start it from the least-squares fit.
        state = levenberg_marquardt(problem, state, free, None, settings, solver, progress, residual_blocks).state
    lm = levenberg_marquardt(problem, state, free, robust, settings, solver, progress, residual_blocks)
    cov, fit, applied = _uncertainty(problem, lm, free, ident, robust, noise_scale, solver)
    std = np.zeros(len(names))
    std[free] = np.sqrt(np.diag(cov))
    frames = _estimated_frames(problem, lm.state.g, free, cov)
    return CalibrationResult(
        status=lm.status, message=lm.message, iterations=lm.iterations, method=method, nominal=problem.robot,
        robot=problem.robot.with_vector(problem.layout, lm.state.g, name=f"{problem.robot.name}-calibrated"),
        names=names, nominal_vector=geometry_vector(problem.robot, problem.layout), estimate=lm.state.g.copy(), std=std,
        identifiable=np.isin(np.arange(len(names)), free), covariance=cov, identifiability=ident,
        residual_rms=residual_rms(problem, lm.blocks), cost=lm.cost, downweighted=_downweighted(problem, lm, robust),
        fit=fit, state=lm.state, blocks=lm.blocks, seconds=time.perf_counter() - start, noise_scale_applied=applied,
        measurement_frame=frames[0], target_frame=frames[1], frame_origin=problem.frame_origin)


def _uncertainty(problem: Problem, lm, free: np.ndarray, ident: Identifiability, robust: Robust | None,
                 noise_scale: str, solver: str):
    """``(covariance (b, b), Fit, noise scale applied)`` at the end of ``lm`` (see :func:`calibrate`).

    One elimination of the poses at the solution gives both the covariance and
    the nuisance response the linearity check starts from.
    """
    cov, rises = np.full((len(free), len(free)), np.nan), (math.inf, math.inf)
    if all_finite(lm.blocks):
        marginal = marginalize(problem, lm.blocks, free, weights=lm.weights, solver=solver)
        cov = _covariance_at(problem, lm, free, ident, marginal.information)
        if np.all(np.isfinite(cov)):
            rises = linearity_rises(problem, lm.state, lm.blocks, free, lm.weights, cov, robust, solver=solver,
                               at_solution=marginal.response)
    fit = goodness_of_fit(problem, lm.blocks, free, robust, rises, lm.status)
    applied = noise_scale == "estimate" and fit.reduced_chi2 is not None
    return (cov * fit.reduced_chi2 if applied else cov), fit, applied


def _covariance_at(problem: Problem, lm, free: np.ndarray, ident: Identifiability, W: np.ndarray) -> np.ndarray:
    """``(b, b)`` covariance of the free parameters from ``W`` at the end of ``lm``; NaN where it does not exist.

    Raises :class:`GcalInputError` when a converged run's free parameters are
    not all determined at the solution (the campaign moved too little).
    """
    d = r_diagonal(W, ident.threshold)
    weak = [problem.layout.names[j] for j, dj in zip(free, d) if dj <= ident.threshold]
    if weak and lm.status == "converged":
        raise GcalInputError(f"the campaign's configurations cannot estimate {', '.join(weak)} at the solution, "
                             "although they could at the nominal robot; add configurations that move the robot more")
    return np.full((len(free), len(free)), np.nan) if weak else covariance_of_information(W)


def _downweighted(problem: Problem, lm, robust: Robust | None) -> list:
    """``[(configuration (0-based), measurement type, weight)]`` of the measurements with whitened norm > 2k."""
    down = []
    if robust is not None:
        for blk in lm.blocks:
            w = robust.weight(block_norms(problem, blk))
            for i in np.flatnonzero(w < robust.weight(2.0 * robust.threshold)):   # norm > 2k, either kernel
                down.append((int(blk.rows[i]), _type_name(blk), float(w[i])))
        down.sort()
    return down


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


def _type_name(b: Block) -> str:
    return f"lock set {b.lock}" if b.kind == "lock" else b.kind