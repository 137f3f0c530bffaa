"""Goodness of fit and the linearity check of a calibration: are the residuals and σ what they should be?"""
import math
from dataclasses import dataclass, replace

import numpy as np

from gcal.estimation.graph import Block, Problem, State, Step, residual_errors, retract_state
from gcal.estimation.lm import Robust, cost_and_weights
from gcal.estimation.solve import held_steps, nuisance_response

CONSISTENT_NOISE_SCALE = (0.5, 2.0)   # a-posteriori noise scale accepted as consistent with the stated noise
LINEARITY_TOLERANCE = 0.2             # cost rise at ±1σ may differ from ½ by this fraction (see linearity_rises)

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


def covariance_of_information(W: np.ndarray) -> np.ndarray:
    """``(WᵀW)⁻¹`` from the whitened marginal information ``W`` of the free parameters, by QR."""
    Rf = np.linalg.qr(W, mode="r")
    Rinv = np.linalg.solve(Rf, np.eye(W.shape[1]))
    return Rinv @ Rinv.T


def finite_or_none(x):
    return float(x) if x is not None and math.isfinite(x) else None


def linearity_rises(problem: Problem, state: State, blocks: list[Block], free: np.ndarray, weights, cov: np.ndarray,
               robust: Robust | None, axes: int = 4, solver: str = "schur", at_solution=None) -> tuple[float, float]:
    """The smallest and largest cost rise ``ΔS`` at ±1σ; ½ for both when the problem is linear.

    Along each of the ``axes`` principal axes of the correlation matrix with
    the largest eigenvalues (the least determined combinations), the
    geometry is moved by ±1σ (``Δg = D·√λ·u``, so that ``ΔgᵀC⁻¹Δg = 1``); the
    poses and lock set variables follow their linear response (the
    conditional least-squares solution given ``Δg``), and the residuals are
    evaluated there. The poses and lock variables then take one Gauss-Newton
    step with the geometry held, in the linearization at the solution, and
    the cost is that of the residuals linearized after it. What is measured
    is so the curvature of the geometry's profile cost, not the poses' own
    (a pose moved linearly by millimetres is off its leg readings by
    micrometres). The step is itself of second order in ``Δg``, so taking
    its Jacobians at the solution instead of at the moved point changes the
    rise only at higher order; one elimination of the poses serves all the
    points (:func:`gcal.estimation.solve.held_steps`). A linear problem gives
    ``ΔS = ½`` exactly, and so does one with no free parameter.
    ``solver``: ``"schur"`` (the poses eliminated in a batch,
    :mod:`gcal.estimation.schur`) or ``"gtsam"`` (GTSAM's elimination of the whole
    graph). ``at_solution``: the response of
    :func:`gcal.estimation.solve.nuisance_response` at ``state`` if already computed.
    """
    if not free.size:
        return 0.5, 0.5
    sd = np.sqrt(np.diag(cov))
    lam, U = np.linalg.eigh(cov / np.outer(sd, sd))
    at_solution = at_solution or nuisance_response(problem, blocks, free, weights=weights, solver=solver)
    points = []                     # the errors at each point, one array per block; None where not finite
    for j in np.argsort(lam)[::-1][:axes]:
        for sign in (1.0, -1.0):
            dg = sign * sd * math.sqrt(max(lam[j], 0.0)) * U[:, j]
            errors = residual_errors(problem, retract_state(state, at_solution(dg), free))
            points.append(errors if all(np.isfinite(e).all() for e in errors) else None)
    steps = iter(held_steps(problem, blocks, free, [e for e in points if e is not None], weights=weights,
                            solver=solver))
    cost0 = cost_and_weights(problem, blocks, robust)[0]
    rises = []
    for errors in points:
        rise = math.inf if errors is None else cost_and_weights(problem, _stepped(blocks, errors, next(steps)),
                                                                 robust)[0] - cost0
        rises.append(rise if math.isfinite(rise) else math.inf)
    return min(rises), max(rises)


def _stepped(blocks: list[Block], errors: list, step: Step) -> list[Block]:
    """``blocks`` with ``errors`` (one array per block) linearized after ``step`` of the poses and lock variables."""
    out = []
    for b, e in zip(blocks, errors):
        e = e + np.einsum("nmj,nj->nm", b.H_pose, step.pose[b.rows])
        if b.partner is not None:
            e = e + np.einsum("nmj,nj->nm", b.H_partner, step.pose[b.partner])
        if b.lock >= 0:
            e = e + b.H_lock @ step.lock[b.lock]
        out.append(replace(b, error=e))
    return out
