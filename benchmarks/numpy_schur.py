"""Baseline 4, the bare batched numpy route: gcal's problem, each pose's 6×6 block eliminated in numpy.

- Unknowns and residuals: those of gcal (every pose and the identifiable
  geometry; whitened leg readings and measured quantity, noisy legs), from the
  factors' vectorised residual functions, poses retracted as gcal does
  (:func:`gcal.model.kinematics.retract`), starting at the nominal DKM poses.
- Step: Levenberg-Marquardt with gcal's damping ``λ·I`` on every variable,
  solved by normal equations and a batched Schur complement: per
  configuration ``H_pp = A_pᵀA_p + λI`` (6×6), ``K = H_pp⁻¹[H_pG | h_p]``;
  ``S = Σ A_GᵀA_G − Σ H_pGᵀK_G + λI``; ``δG = S⁻¹(Σ A_Gᵀb − Σ H_pGᵀK_b)``;
  ``ξ_k = K_b − K_G·δG``. Everything is numpy; no GTSAM.
- Identify: as :mod:`benchmarks.paper_analytic` (analytic ``W`` at the
  nominal poses, legs exact, QR in the priority order).
- Covariance: ``S⁻¹`` at the solution, without damping.

The normal equations square the condition number; on the position and
encoder campaigns benchmarked here that still leaves the step accurate to
about 1e-8 relative, enough for LM (a locked S-joint campaign is where
it breaks, and why gcal reduces by QR where the rank matters).
"""
from dataclasses import dataclass

import numpy as np

from benchmarks import paper_analytic
from benchmarks.common import Case, measurement_residual, measurement_sigma
from gcal.factors.registry import geometry_vector
from gcal.factors.leg_length import residual_leg_readings
from gcal.model.kinematics import retract

RELATIVE_TOLERANCE = 1e-10
STEP_TOLERANCE = 1e-13
MAX_ITERATIONS = 100


@dataclass(frozen=True)
class SchurResult:
    estimate: np.ndarray        # (P,) layout order, held parameters at nominal
    identifiable: np.ndarray    # (P,) bool
    covariance: np.ndarray      # (b, b)
    iterations: int


def identify(case: Case):
    return paper_analytic.identify(case)


def _linearize(case, free, R, t, g):
    """Whitened ``A_p (n, m, 6)``, ``A_G (n, m, b)``, ``b (n, m)`` and the cost."""
    sq, sm = case.problem.noise.q, measurement_sigma(case)
    eL, HLp, HLg = residual_leg_readings(R, t, g, case.layout, case.problem.campaign.q)
    eM, HMp, HMg = measurement_residual(case, R, t, g)
    A_p = np.concatenate([HLp / sq, HMp / sm], axis=1)
    A_g = np.concatenate([HLg[..., free] / sq, HMg[..., free] / sm], axis=1)
    b = -np.concatenate([eL / sq, eM / sm], axis=1)
    return A_p, A_g, b, 0.5 * float(np.sum(b * b))


def _schur(A_p, A_g, b, lam):
    """``(S, s, K)``: the reduced normal equations of the geometry and the pose back-substitution."""
    nb = A_g.shape[2]
    A_pT = A_p.transpose(0, 2, 1)
    H_pp = A_pT @ A_p + lam * np.eye(6)
    A_r = np.concatenate([A_g, b[..., None]], axis=2)               # (n, m, nb + 1)
    H_pr = A_pT @ A_r
    K = np.linalg.inv(H_pp) @ H_pr
    A_r = A_r.reshape(-1, nb + 1)
    M = A_r.T @ A_r - H_pr.reshape(-1, nb + 1).T @ K.reshape(-1, nb + 1)
    return M[:nb, :nb] + lam * np.eye(nb), M[:nb, nb], K


def calibrate(case: Case) -> SchurResult:
    lay = case.layout
    g = geometry_vector(case.problem.robot, lay)
    R, t = paper_analytic._dkm(case, g)
    ident = paper_analytic._identify(case, R, t, g)
    free = np.array(sorted(lay.names.index(n) for n in ident.identifiable), dtype=int)
    A_p, A_g, b, cost = _linearize(case, free, R, t, g)
    lam, it = 1e-5, 0
    for it in range(1, MAX_ITERATIONS + 1):
        while True:
            S, s, K = _schur(A_p, A_g, b, lam)
            dg = np.linalg.solve(S, s)
            xi = K[..., -1] - K[..., :-1] @ dg
            g_trial = g.copy()
            g_trial[free] += dg
            R_trial, t_trial = retract(R, t, xi)
            trial = _linearize(case, free, R_trial, t_trial, g_trial)
            if trial[3] <= cost or lam > 1e10 or abs(trial[3] - cost) < RELATIVE_TOLERANCE * cost:
                break
            lam *= 10.0
        if trial[3] > cost:
            break
        decrease = cost - trial[3]
        g, R, t = g_trial, R_trial, t_trial
        A_p, A_g, b, cost = trial
        lam = max(lam / 10.0, 1e-9)
        if decrease <= RELATIVE_TOLERANCE * (cost + decrease) or np.abs(dg).max() < STEP_TOLERANCE:
            break
    S, _, _ = _schur(A_p, A_g, b, 0.0)
    mask = np.zeros(lay.size, bool)
    mask[free] = True
    return SchurResult(g, mask, np.linalg.inv(S), it)
