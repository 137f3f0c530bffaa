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

from gcal.estimation.repeats import drift_advice
from gcal.estimation.chi2 import cdf as chi2_cdf, sf as chi2_sf
from gcal.errors import GcalInputError
from gcal.factors.registry import BY_NAME
from gcal.estimation.fit import Fit, _covariance, _finite_or_none, _linearity, CONSISTENT_NOISE_SCALE, LINEARITY_TOLERANCE
from gcal.estimation.frame import EstimatedFrame, registration
from gcal.estimation.graph import Block, Problem, State, initial_state, residual_blocks
from gcal.estimation.gauge import Reference, campaign_gauge
from gcal.estimation.identifiability import Identifiability, r_diagonal
from gcal.model.lie import Frames
from gcal.estimation.lm import (ROBUST_KERNELS, STATUSES, Robust, Settings, _block_norms, _cost_and_weights, _finite,
                     _levenberg_marquardt, _whitened, scaled_gradient)
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES
from gcal.model.robot import Robot
from gcal.estimation.schur import spd_inverse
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
        state = _levenberg_marquardt(problem, state, free, None, settings, solver, progress, residual_blocks).state
    lm = _levenberg_marquardt(problem, state, free, robust, settings, solver, progress, residual_blocks)
    cov, fit, applied = _uncertainty(problem, lm, free, ident, robust, noise_scale, solver)
    std = np.zeros(len(names))
    std[free] = np.sqrt(np.diag(cov))
    frames = _estimated_frames(problem, lm.state.g, free, cov)
    return CalibrationResult(
        status=lm.status, message=lm.message, iterations=lm.iterations, method=method, nominal=problem.robot,
        robot=problem.robot.with_vector(problem.layout, lm.state.g, name=f"{problem.robot.name}-calibrated"),
        names=names, nominal_vector=problem.robot.vector(problem.layout), estimate=lm.state.g.copy(), std=std,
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
    if _finite(lm.blocks):
        marginal = marginalize(problem, lm.blocks, free, weights=lm.weights, solver=solver)
        cov = _covariance_at(problem, lm, free, ident, marginal.information)
        if np.all(np.isfinite(cov)):
            rises = _linearity(problem, lm.state, lm.blocks, free, lm.weights, cov, robust, solver=solver,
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
    return np.full((len(free), len(free)), np.nan) if weak else _covariance(W)


def _downweighted(problem: Problem, lm, robust: Robust | None) -> list:
    """``[(configuration (0-based), measurement type, weight)]`` of the measurements with whitened norm > 2k."""
    down = []
    if robust is not None:
        for blk in lm.blocks:
            w = robust.weight(_block_norms(problem, blk))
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
    whitened = [b.H_pose * _whitened(problem, b, None)[..., None] for b in blocks]
    for b, A in zip(blocks, whitened):
        info[b.rows] += A.transpose(0, 2, 1) @ A
    info_inv = _pose_inverse(info)
    chi2, m, by_type = 0.0, 0, {}                   # type -> (χ², redundancy after the poses)
    for b, A in zip(blocks, whitened):
        r = _block_norms(problem, b)
        keep = np.ones(r.shape, bool) if robust is None else r <= 2.0 * robust.threshold
        leverage = np.sum((A @ info_inv[b.rows]) * A, axis=-1)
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
    p = min(1.0, 2.0 * min(chi2_cdf(chi2, dof), chi2_sf(chi2, dof)))
    lo, hi = CONSISTENT_NOISE_SCALE
    consistent = lo <= scale <= hi
    advice = []
    if scale > hi:
        advice.append(f"residuals are {scale:.3g}× larger than the stated noise: check --noise, the robot file, "
                      "or outliers")
        drifted = None if problem.layout.drift else drift_advice(problem.campaign, problem.noise)
        advice += [drifted] if drifted else _likely_causes(problem, blocks, robust, by_type)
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


def _pose_inverse(info: np.ndarray) -> np.ndarray:
    """``(n, 6, 6)`` inverses of the poses' information; the pseudo-inverse where a pose is not determined."""
    inv = spd_inverse(info)
    bad = ~np.isfinite(inv).all(axis=(1, 2))
    if bad.any():
        inv[bad] = np.linalg.pinv(info[bad])
    return inv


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
        own = [c for c in BY_NAME[worst].sigma_columns(problem.campaign.n_legs) if c in problem.campaign.sigmas] \
            if worst in BY_NAME else []
        if scale < 10 and own:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there): if that "
                          f"is their noise, their σ columns ({', '.join(dict.fromkeys(own))}) are {scale:.3g} times "
                          "too small (for an import, check --coverage-factor)")
        elif scale < 10 and key is not None:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there): if that "
                          f"is their noise, give --noise {key}={scale * getattr(problem.noise, key):.2g}")
        else:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there); a "
                          "wrong robot file (--robot), swapped or mislabelled columns, or wrong units give this")
    return causes


def _type_name(b: Block) -> str:
    return f"lock set {b.lock}" if b.kind == "lock" else b.kind