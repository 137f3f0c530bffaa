"""Baseline 3, the paper's estimator written as well as numpy allows: legs exact, analytic derivatives.

- Poses: the direct kinematic model of every configuration, all at once
  (:func:`gcal.model.kinematics.direct_kinematics`, Newton on the six leg
  equations), warm-started from the last accepted poses.
- Observation matrix: analytic, by the implicit-function theorem on the leg
  equations (the legs are exact, so the pose is a function of the geometry):
  ``W_k = H_G^m − H_T^m·(H_T^legs)⁻¹·H_G^legs``, one batched 6×6 inverse,
  from the factors' vectorised residual functions.
- Identify: ``W`` of all parameters at the nominal DKM poses, QR in the
  priority order (:func:`gcal.estimation.identifiability.analyse`, gcal's threshold).
- Calibrate: identify, then Levenberg-Marquardt over the identifiable
  parameters only (the others held at nominal), on the whitened measurement
  residual with ``J = W/σ``: the normal equations ``(JᵀJ + λ·diag(JᵀJ))·δ = −Jᵀr``
  (Marquardt's scaling), λ ×10 after a failed step and ÷10 after a good one;
  the stopping rule is gcal's (relative cost decrease 1e-10, or no parameter
  moving more than 1e-13). Covariance ``(JᵀJ)⁻¹`` at the solution.

As in the paper's route, the legs are exact here, so with noisy readings the
estimate differs from gcal's by the statistical difference of the two
estimators; on exact data both find the truth.
"""
from dataclasses import dataclass

import numpy as np

from benchmarks.common import Case, measurement_error, measurement_residual, measurement_sigma, predict
from gcal.factors.registry import geometry_vector
from gcal.factors.leg_length import residual_leg_readings
from gcal.estimation.identifiability import DEFAULT_THRESHOLD, Identifiability, analyse
from gcal.model.kinematics import direct_kinematics

DKM_TOL = 1e-13
RELATIVE_TOLERANCE = 1e-10
STEP_TOLERANCE = 1e-13
MAX_ITERATIONS = 100


def _dkm(case: Case, g, R=None, t=None):
    robot = case.problem.robot.with_vector(case.layout, g)
    R, t, ok = direct_kinematics(case.problem.campaign.q, robot, R, t, tol=DKM_TOL)
    if not ok.all():
        raise RuntimeError(f"DKM did not converge at configuration {int(np.flatnonzero(~ok)[0]) + 1}")
    return R, t


def observation_matrix(case: Case, R, t, g, columns=None):
    """``(n·m, len(columns))``: derivative of the measured quantity along the DKM (legs exact)."""
    _, HL_pose, HL_geom = residual_leg_readings(R, t, g, case.layout, case.problem.campaign.q)
    _, HM_pose, HM_geom = measurement_residual(case, R, t, g)
    if columns is not None:
        HL_geom, HM_geom = HL_geom[..., columns], HM_geom[..., columns]
    W = HM_geom - (HM_pose @ np.linalg.inv(HL_pose)) @ HL_geom
    return W.reshape(-1, W.shape[-1])


def identify(case: Case) -> Identifiability:
    """Analytic ``W`` at the nominal DKM poses, QR in the priority order."""
    g = geometry_vector(case.problem.robot, case.layout)
    R, t = _dkm(case, g)
    return _identify(case, R, t, g)


def _identify(case, R, t, g):
    W = observation_matrix(case, R, t, g)
    lay = case.layout
    return analyse(W, lay.names, lay.priority_order(), method=case.spec.describe(), n_configurations=case.n,
                   n_equations=W.shape[0], threshold=DEFAULT_THRESHOLD)


@dataclass(frozen=True)
class AnalyticResult:
    estimate: np.ndarray        # (P,) layout order, held parameters at nominal
    identifiable: np.ndarray    # (P,) bool
    covariance: np.ndarray      # (b, b) of the free parameters
    iterations: int             # accepted LM steps
    dkm_solves: int             # full DKM passes over the campaign


def calibrate(case: Case) -> AnalyticResult:
    """Identify, then LM over the identifiable parameters with the analytic observation matrix."""
    lay = case.layout
    g = geometry_vector(case.problem.robot, lay)
    R, t = _dkm(case, g)
    ident = _identify(case, R, t, g)
    free = np.array(sorted(lay.names.index(n) for n in ident.identifiable), dtype=int)
    sigma = measurement_sigma(case)

    def residual(g, R, t):
        return measurement_error(case, predict(case, g, R, t)).ravel() / sigma

    r = residual(g, R, t)
    cost = 0.5 * r @ r
    lam, solves, it = 1e-6, 1, 0     # the residual is nearly linear: start close to Gauss-Newton
    J = observation_matrix(case, R, t, g, free) / sigma
    for it in range(1, MAX_ITERATIONS + 1):
        A, grad = J.T @ J, J.T @ r
        while True:
            step = np.linalg.solve(A + lam * np.diag(np.diag(A)), -grad)
            g_trial = g.copy()
            g_trial[free] += step
            R_trial, t_trial = _dkm(case, g_trial, R, t)
            solves += 1
            r_trial = residual(g_trial, R_trial, t_trial)
            trial = 0.5 * r_trial @ r_trial
            # As gcal and GTSAM's LM: a cost that moved by less than the tolerance has reached rounding.
            if trial <= cost or lam > 1e10 or abs(trial - cost) < RELATIVE_TOLERANCE * cost:
                break
            lam *= 10.0
        if trial > cost:
            break
        decrease = cost - trial
        g, R, t, r, cost = g_trial, R_trial, t_trial, r_trial, trial
        lam = max(lam / 10.0, 1e-12)
        if decrease <= RELATIVE_TOLERANCE * (cost + decrease) or np.abs(step).max() < STEP_TOLERANCE:
            break
        J = observation_matrix(case, R, t, g, free) / sigma
    Rf = np.linalg.qr(J, mode="r")
    Rinv = np.linalg.solve(Rf, np.eye(len(free)))
    mask = np.zeros(lay.size, bool)
    mask[free] = True
    return AnalyticResult(g, mask, Rinv @ Rinv.T, it, solves)
