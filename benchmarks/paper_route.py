"""Baseline 1, the paper's numerical route (§3, §4; its Matlab ``leastsq`` pipeline).

- Poses: the direct kinematic model (DKM) is solved numerically, Newton's
  method on the six leg equations ``‖A_i − T·B_i‖ = q_i + qoff_i``, for every
  configuration: :func:`dkm_per_configuration` is a plain loop over the
  configurations, one small Newton solve each (the paper's way). Each solve
  starts from the configuration's last pose (warm start), and the tolerance is
  that of :func:`gcal.model.kinematics.direct_kinematics` (1e-13 m on every leg).
  ``batched=True`` solves all configurations at once with
  :func:`gcal.model.kinematics.direct_kinematics` instead, a stronger baseline than
  the paper's, reported beside it.
- Observation matrix ``W``: forward finite differences with ε = 1e-6: perturb
  one parameter, re-solve the DKM of every configuration, take the change of
  the measured quantity (position, or encoder angle), divide by ε.
- Identify: ``W`` of all parameters at the nominal robot, QR in the priority
  order (:func:`gcal.estimation.identifiability.analyse`). Forward differences leave the
  dependent columns at ``|R_jj|`` ≈ 1e-7…1e-6 (the ε-sized curvature term),
  not at rounding level, so the rank threshold is :data:`FD_THRESHOLD` instead
  of gcal's 1e-8; the kept columns stay above 1e-3.
- Calibrate: identify, then ``scipy.optimize.least_squares(method="lm")``
  (MINPACK) over the identifiable parameters only, the others held at nominal;
  residual = measured quantity predicted by the DKM from the leg readings −
  measured; Jacobian = the finite-difference ``W`` above; covariance
  ``s²(WᵀW)⁻¹`` from the last ``W``.

The leg readings are exact in this route (the DKM fixes the pose), so with
noisy readings its estimate differs from gcal's by the statistical difference
of the two estimators; on exact data both find the truth.
"""
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from benchmarks.common import GTOL_LM, TOLERANCES, Case, measurement_error, predict
from gcal.factors.registry import geometry_vector
from gcal.factors._custom import wrap_angle
from gcal.estimation.identifiability import Identifiability, analyse
from gcal.model.kinematics import direct_kinematics, home_pose
from gcal.model.lie import expmap

EPS = 1e-6
FD_THRESHOLD = 1e-5
DKM_TOL = 1e-13


def _dkm_one(length, base, platform, R, t, tol=DKM_TOL, max_iter=50):
    """Newton on the leg equations ``‖A_i − R·B_i − t‖ = length_i`` of one pose: ``(R, t, converged)``.

    The same iteration as :func:`gcal.model.kinematics.direct_kinematics`, for one pose.
    """
    for _ in range(max_iter):
        v = base - platform @ R.T - t                    # A_i − T·B_i, (6, 3)
        lengths = np.sqrt(np.einsum("ij,ij->i", v, v))
        e = lengths - length
        if np.abs(e).max() < tol:
            return R, t, True
        uR = (v / lengths[:, None]) @ R                  # uᵀR per leg
        J = np.hstack([np.cross(uR, platform), -uR])     # dl/dξ, ξ = [ω, v]
        step = -np.linalg.solve(J, e)
        step *= min(1.0, 0.2 / max(np.abs(step).max(), 1e-300))
        R, t = R @ expmap(step[:3]), t + R @ step[3:]
    return R, t, False


def dkm_per_configuration(case: Case, g, world_R_ee, world_t_ee):
    """DKM of every configuration, one Newton solve each, from the given poses. Returns ``(R, t)``."""
    base, platform, offsets = g[:18].reshape(6, 3), g[18:36].reshape(6, 3), g[36:42]
    target = case.problem.campaign.q + offsets
    R, t = np.empty_like(world_R_ee), np.empty_like(world_t_ee)
    for k in range(len(target)):
        R[k], t[k], ok = _dkm_one(target[k], base, platform, world_R_ee[k], world_t_ee[k])
        if not ok:
            raise RuntimeError(f"DKM did not converge at configuration {k + 1}")
    return R, t


def dkm_batched(case: Case, g, world_R_ee, world_t_ee):
    """DKM of all configurations in one vectorised Newton (:func:`gcal.model.kinematics.direct_kinematics`)."""
    robot = case.problem.robot.with_vector(case.layout, g)
    R, t, ok = direct_kinematics(case.problem.campaign.q, robot, world_R_ee, world_t_ee, tol=DKM_TOL)
    if not ok.all():
        raise RuntimeError(f"DKM did not converge at configuration {int(np.flatnonzero(~ok)[0]) + 1}")
    return R, t


class _Model:
    """Residual and finite-difference Jacobian over the free parameters, DKM warm-started from the last solve."""

    def __init__(self, case: Case, free, batched: bool):
        self.case, self.free = case, np.asarray(free, dtype=int)
        self.dkm = dkm_batched if batched else dkm_per_configuration
        self.g0 = geometry_vector(case.problem.robot, case.layout)
        # The first DKM starts at the home pose, as gcal's initial state does.
        self.R, self.t = self.dkm(case, self.g0, *_home(case))
        self.x_last = None
        self.dkm_solves = 0

    def geometry(self, x):
        g = self.g0.copy()
        g[self.free] = x
        return g

    def _solve(self, x):
        if self.x_last is None or not np.array_equal(x, self.x_last):
            self.R, self.t = self.dkm(self.case, self.geometry(x), self.R, self.t)
            self.dkm_solves += 1
            self.x_last = np.array(x, copy=True)
        return self.R, self.t

    def residual(self, x):
        R, t = self._solve(x)
        return measurement_error(self.case, predict(self.case, self.geometry(x), R, t)).ravel()

    def observation_matrix(self, x, columns=None):
        """``(n·m, len(columns))`` forward differences of the measured quantity, ε = :data:`EPS`."""
        R, t = self._solve(x)
        g = self.geometry(x)
        y = predict(self.case, g, R, t)
        columns = range(len(g)) if columns is None else columns
        W = np.empty((y.size, len(columns)))
        for c, j in enumerate(columns):
            gj = g.copy()
            gj[j] += EPS
            Rj, tj = self.dkm(self.case, gj, R, t)
            self.dkm_solves += 1
            dy = predict(self.case, gj, Rj, tj) - y
            W[:, c] = (dy if self.case.method == "position" else wrap_angle(dy)).ravel() / EPS
        return W

    def jacobian(self, x):
        return self.observation_matrix(x, self.free)


def _home(case: Case):
    R0, t0 = home_pose(case.problem.robot)
    n = case.n
    return np.repeat(R0[None], n, axis=0), np.repeat(t0[None], n, axis=0)


def identify(case: Case, batched: bool = False) -> Identifiability:
    """DKM at the nominal robot, finite-difference ``W`` of all parameters, QR in the priority order."""
    return _identify(_Model(case, [], batched))


def _identify(model: _Model) -> Identifiability:
    lay = model.case.layout
    W = model.observation_matrix(model.g0[model.free])
    return analyse(W, lay.names, lay.priority_order(), method=model.case.spec.describe(),
                   n_configurations=model.case.n, n_equations=W.shape[0], threshold=FD_THRESHOLD)


@dataclass(frozen=True)
class PaperResult:
    estimate: np.ndarray        # (P,) layout order, held parameters at nominal
    identifiable: np.ndarray    # (P,) bool
    covariance: np.ndarray      # (b, b) of the free parameters
    iterations: int             # Jacobian evaluations (MINPACK njev)
    nfev: int
    dkm_solves: int             # full DKM passes over the campaign
    status: int
    message: str


def calibrate(case: Case, batched: bool = False) -> PaperResult:
    """Identify, then MINPACK LM over the identifiable parameters with the finite-difference Jacobian."""
    model = _Model(case, [], batched)
    ident = _identify(model)
    lay = case.layout
    free = np.array(sorted(lay.names.index(n) for n in ident.identifiable), dtype=int)
    model.free, model.x_last = free, None   # same poses (the nominal DKM), now over the free parameters
    res = least_squares(model.residual, model.g0[free], jac=model.jacobian, method="lm",
                        gtol=GTOL_LM, **TOLERANCES)
    J = res.jac
    dof = max(J.shape[0] - J.shape[1], 1)
    R = np.linalg.qr(J, mode="r")
    Rinv = np.linalg.solve(R, np.eye(len(free)))
    mask = np.zeros(lay.size, bool)
    mask[free] = True
    return PaperResult(model.geometry(res.x), mask, (2 * res.cost / dof) * Rinv @ Rinv.T, int(res.njev or 0),
                       int(res.nfev), model.dkm_solves, int(res.status), res.message)
