"""Baseline 2, what a strong Python user would write: one sparse least-squares problem in scipy.

- Unknowns: the identifiable geometry parameters and every pose together,
  ``x = [g_free, ξ_1 … ξ_n]``, the poses in the chart
  ``T_k(ξ) = (R_k⁰·Exp(ω), t_k⁰ + R_k⁰·v)`` about the DKM poses of the nominal
  robot (the same start as gcal's :func:`gcal.estimation.graph.initial_state`).
- Residuals: whitened leg readings (σ_q) and the whitened measured quantity
  (position σ_position, or encoder angle σ_angle), vectorised numpy. They and
  their analytic Jacobians come from the factors' vectorised functions
  (:func:`factors.leg_length.residual_leg_readings`,
  :func:`factors.position.residual_position`,
  :func:`factors.encoders.residual_encoders`): a strong user writes the same
  maths, so this does not flatter gcal.
- Jacobian: analytic, returned as a ``scipy.sparse.csr_matrix`` whose
  structure (which geometry columns each row touches, six pose columns) is
  built once; the chart adds ``Jr(ω)`` and ``Exp(ω)ᵀ`` factors to the
  factors' pose Jacobians.
- Solver: ``scipy.optimize.least_squares(method="trf", x_scale="jac")``;
  with a sparse Jacobian it solves each trust-region step with LSMR.
  LSMR's defaults leave the steps so inexact that the fit stalls: with them,
  200 noisy position configurations had not met ``ftol`` after 300
  evaluations (2.4e-4 m from the optimum); with tolerances 1e-12 but LSMR's
  default cap of min(rows, columns) iterations, 50 encoder configurations
  ended 300 evaluations 7e-4 m away. :data:`LSMR_OPTIONS` (tolerances 1e-14,
  up to 10⁴ iterations, no regularization) converges in 4-5 iterations at
  every size and lands within 2e-9 m of gcal's estimate.
- Identify: at the nominal poses, the analytic Jacobians with the legs exact:
  ``W_k = H_G − H_T·(H_T^legs)⁻¹·H_G^legs`` (one batched ``numpy.linalg.solve``),
  QR in the priority order (:func:`gcal.estimation.identifiability.analyse`).
- Covariance: the geometry block of ``(JᵀJ)⁻¹`` at the solution, by the same
  per-configuration elimination of the poses.
"""
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from benchmarks.common import TOLERANCES, Case, measurement_residual, measurement_sigma
from gcal.factors.registry import geometry_vector
from gcal.factors.leg_length import residual_leg_readings
from gcal.estimation.identifiability import DEFAULT_THRESHOLD, Identifiability, analyse
from gcal.model.kinematics import direct_kinematics, retract
from gcal.model.lie import expmap, right_jacobian

LSMR_OPTIONS = {"atol": 1e-14, "btol": 1e-14, "maxiter": 10_000, "regularize": False}


def nominal_poses(case: Case):
    """DKM of every configuration at the nominal robot, all at once, from the home pose."""
    R, t, ok = direct_kinematics(case.problem.campaign.q, case.problem.robot)
    if not ok.all():
        raise RuntimeError("DKM did not converge")
    return R, t


def _observation_matrix(case: Case, R, t, g):
    """The paper's ``W`` with the legs exact, ``(n·m, P)``."""
    _, HL_pose, HL_geom = residual_leg_readings(R, t, g, case.layout, case.problem.campaign.q)
    _, HM_pose, HM_geom = measurement_residual(case, R, t, g)
    W = HM_geom - HM_pose @ np.linalg.solve(HL_pose, HL_geom)
    return W.reshape(-1, W.shape[-1])


def identify(case: Case, poses=None) -> Identifiability:
    """Analytic ``W`` at the nominal poses, QR in the priority order."""
    R, t = nominal_poses(case) if poses is None else poses
    g = geometry_vector(case.problem.robot, case.layout)
    W = _observation_matrix(case, R, t, g)
    lay = case.layout
    return analyse(W, lay.names, lay.priority_order(), method=case.spec.describe(), n_configurations=case.n,
                   n_equations=W.shape[0], threshold=DEFAULT_THRESHOLD)


class _Problem:
    """Residual vector and sparse Jacobian over ``x = [g_free, ξ_1 … ξ_n]``."""

    def __init__(self, case: Case, free, R0, t0):
        self.case, self.free, self.R0, self.t0 = case, free, R0, t0
        self.g0 = geometry_vector(case.problem.robot, case.layout)
        self.b, self.n = len(free), case.n
        self.sigma_q, self.sigma_m = case.problem.noise.q, measurement_sigma(case)
        self.cache = (None, None)
        # Structure, fixed: which free geometry columns each row type touches.
        _, _, HL_geom, _, _, HM_geom = self._blocks(np.r_[self.g0[free], np.zeros(6 * self.n)])
        H_geom = np.concatenate([HL_geom, HM_geom], axis=1)[:, :, free]        # (n, rows, b)
        self.geom_cols = [np.flatnonzero(np.any(H_geom[:, r] != 0, axis=0)) for r in range(H_geom.shape[1])]
        rows = H_geom.shape[1]
        self.rows = rows
        per_row = [len(c) + 6 for c in self.geom_cols]
        # Columns of one configuration's rows; configuration k shifts its pose columns by 6k.
        template = np.concatenate([np.r_[c, self.b + np.arange(6)] for c in self.geom_cols])
        is_pose = template >= self.b
        self.indices = (template[None] + 6 * np.arange(self.n)[:, None] * is_pose[None]).ravel().astype(np.int32)
        self.indptr = np.r_[0, np.cumsum(np.tile(per_row, self.n))].astype(np.int32)
        self.shape = (self.n * rows, self.b + 6 * self.n)

    def geometry(self, x):
        g = self.g0.copy()
        g[self.free] = x[:self.b]
        return g

    def _blocks(self, x):
        g = self.geometry(x)
        xi = x[self.b:].reshape(self.n, 6)
        R, t = retract(self.R0, self.t0, xi)
        q = self.case.problem.campaign.q
        eL, HL_pose, HL_geom = residual_leg_readings(R, t, g, self.case.layout, q)
        eM, HM_pose, HM_geom = measurement_residual(self.case, R, t, g)
        return eL, HL_pose, HL_geom, eM, HM_pose, HM_geom

    def _evaluate(self, x):
        if self.cache[0] is None or not np.array_equal(self.cache[0], x):
            eL, HL_pose, HL_geom, eM, HM_pose, HM_geom = self._blocks(x)
            e = np.concatenate([eL / self.sigma_q, eM / self.sigma_m], axis=1)
            H_pose = np.concatenate([HL_pose / self.sigma_q, HM_pose / self.sigma_m], axis=1)
            H_geom = np.concatenate([HL_geom / self.sigma_q, HM_geom / self.sigma_m], axis=1)[:, :, self.free]
            # Chart T⁰·(Exp(ω), R⁰v): dδω/dω = Jr(ω), dδv/dv = Exp(ω)ᵀ.
            xi = x[self.b:].reshape(self.n, 6)
            H_chart = np.concatenate([H_pose[:, :, :3] @ right_jacobian(xi[:, :3]),
                                      H_pose[:, :, 3:] @ np.swapaxes(expmap(xi[:, :3]), -1, -2)], axis=-1)
            self.cache = (np.array(x, copy=True), (e, H_chart, H_geom))
        return self.cache[1]

    def residual(self, x):
        return self._evaluate(x)[0].ravel()

    def jacobian(self, x):
        _, H_pose, H_geom = self._evaluate(x)
        data = np.concatenate([np.concatenate([H_geom[:, r, self.geom_cols[r]], H_pose[:, r]], axis=1)
                               for r in range(self.rows)], axis=1).ravel()
        return csr_matrix((data, self.indices, self.indptr), shape=self.shape)

    def geometry_covariance(self, x):
        """Geometry block of ``(JᵀJ)⁻¹``: the poses eliminated configuration by configuration."""
        _, Hp, Hg = self._evaluate(x)
        Hpp = np.swapaxes(Hp, 1, 2) @ Hp
        Hpg = np.swapaxes(Hp, 1, 2) @ Hg
        S = np.einsum("nri,nrj->ij", Hg, Hg) - np.einsum("npi,npj->ij", Hpg, np.linalg.solve(Hpp, Hpg))
        return np.linalg.inv(S)


@dataclass(frozen=True)
class ScipyResult:
    estimate: np.ndarray        # (P,) layout order, held parameters at nominal
    identifiable: np.ndarray    # (P,) bool
    covariance: np.ndarray      # (b, b) of the free parameters
    iterations: int             # Jacobian evaluations (njev)
    nfev: int
    status: int
    message: str


def calibrate(case: Case) -> ScipyResult:
    """Nominal DKM poses, identify, then trf over the identifiable geometry and all poses."""
    R0, t0 = nominal_poses(case)
    ident = identify(case, (R0, t0))
    lay = case.layout
    free = np.array(sorted(lay.names.index(n) for n in ident.identifiable), dtype=int)
    prob = _Problem(case, free, R0, t0)
    x0 = np.r_[prob.g0[free], np.zeros(6 * case.n)]
    res = least_squares(prob.residual, x0, jac=prob.jacobian, method="trf", x_scale="jac", gtol=None,
                        tr_options=LSMR_OPTIONS, **TOLERANCES)
    mask = np.zeros(lay.size, bool)
    mask[free] = True
    return ScipyResult(prob.geometry(res.x), mask, prob.geometry_covariance(res.x), int(res.njev or 0),
                       int(res.nfev), int(res.status), res.message)
