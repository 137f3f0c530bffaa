"""Goodness of fit and the linearity check of a calibration: are the residuals and σ what they should be?"""
import math
from dataclasses import dataclass

import gtsam
import numpy as np

from gcal import keys
from gcal.graph import Block, Problem, State, Step, gaussian_graph, nuisance_ordering, residual_blocks, retract_state
from gcal.lm import Robust, _cost_and_weights, _finite
from gcal.solve import nuisance_response

CONSISTENT_NOISE_SCALE = (0.5, 2.0)   # a-posteriori noise scale accepted as consistent with the stated noise
LINEARITY_TOLERANCE = 0.2             # cost rise at ±1σ may differ from ½ by this fraction (see _linearity)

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


def _covariance(W: np.ndarray) -> np.ndarray:
    """``(WᵀW)⁻¹`` from the whitened marginal information ``W`` of the free parameters, by QR."""
    Rf = np.linalg.qr(W, mode="r")
    Rinv = np.linalg.solve(Rf, np.eye(W.shape[1]))
    return Rinv @ Rinv.T


def _finite_or_none(x):
    return float(x) if x is not None and math.isfinite(x) else None


def _linearity(problem: Problem, state: State, blocks: list[Block], free: np.ndarray, weights, cov: np.ndarray,
               robust: Robust | None, axes: int = 4, solver: str = "schur") -> tuple[float, float]:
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
    ``solver``: ``"schur"`` (:func:`gcal.solve.nuisance_response`, the poses
    eliminated in a batch) or ``"gtsam"`` (GTSAM's elimination of the whole graph).
    """
    if not free.size:
        return 0.5, 0.5
    sd = np.sqrt(np.diag(cov))
    lam, U = np.linalg.eigh(cov / np.outer(sd, sd))
    response = nuisance_response if solver == "schur" else _gtsam_response
    held = free[:0] if solver == "schur" else free     # GTSAM's graph keeps the geometry's columns
    at_solution = response(problem, blocks, free, weights=weights)
    cost0 = _cost_and_weights(problem, blocks, robust)[0]
    rises = []
    for j in np.argsort(lam)[::-1][:axes]:
        for sign in (1.0, -1.0):
            dg = sign * sd * math.sqrt(max(lam[j], 0.0)) * U[:, j]
            moved = retract_state(state, at_solution(dg), free)
            moved_blocks = residual_blocks(problem, moved)
            if _finite(moved_blocks):
                step = response(problem, moved_blocks, held, weights=weights)(np.zeros(held.size))
                moved_blocks = residual_blocks(problem, retract_state(moved, step, held))
            rise = _cost_and_weights(problem, moved_blocks, robust)[0] - cost0
            rises.append(rise if math.isfinite(rise) else math.inf)
    return min(rises), max(rises)


def _gtsam_response(problem: Problem, blocks: list[Block], free: np.ndarray, *, weights=None):
    """:func:`gcal.solve.nuisance_response` by GTSAM: the poses' and lock variables' Gaussian Bayes net given ``G``."""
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
