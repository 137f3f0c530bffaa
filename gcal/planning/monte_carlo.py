"""Monte-Carlo check that the reported uncertainty is honest.

Each trial draws a true robot (nominal plus random errors on the
identifiable parameters), simulates a noisy campaign, calibrates, and
records the estimation error with the predicted covariance. Honest
uncertainty means the RMS error matches the predicted σ and the normalised
estimation error squared (NEES) follows a χ² law with ``b`` degrees of
freedom (``b`` identifiable parameters). With ``sigmas`` every trial's
reading has a σ of its own (the campaign's σ columns, row by row), drawn so
and weighted so (:mod:`gcal.simulation.row_noise`).
"""
from dataclasses import dataclass, replace

import numpy as np

from gcal.factors.registry import geometry_vector
from gcal.estimation.calibration import calibrate
from gcal.io.campaign_sigmas import check_sigma_arrays
from gcal.estimation.chi2 import quantile as chi2_quantile
from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.planning.parallel import parallel_map
from gcal.analysis.paper import identify_method
from gcal.model.robot import Robot
from gcal.simulation.row_noise import rescale_noise
from gcal.model.delta import rigid_carriages
from gcal.simulation.simulator import Workspace, measure, perturb_robot, simulate_campaign


def mean_nees_interval(trials: int, dof: int, level: float) -> tuple[float, float]:
    """Two-sided ``level`` interval of the mean NEES of ``trials`` trials: ``χ²(trials·dof)/trials``."""
    tail = (1.0 - level) / 2.0
    return chi2_quantile(tail, trials * dof) / trials, chi2_quantile(1.0 - tail, trials * dof) / trials


def geometry_nees(result, layout, truth: Robot) -> tuple[float, np.ndarray]:
    """``(eᵀ P⁻¹ e, e)`` over the ``b`` identifiable geometry parameters of a calibration ``result``.

    ``e`` is the estimate minus ``truth``'s parameters, ``P`` their marginal
    covariance; an instrument's or target's chart coordinates are left out
    (the truth has no value for them in this chart).
    """
    free = np.flatnonzero(result.identifiable)
    keep = [i for i, j in enumerate(free) if not layout.names[j].startswith(("frame_", "target_"))]
    e = (result.estimate - geometry_vector(truth, layout))[free[keep]]
    return float(e @ np.linalg.solve(result.covariance[np.ix_(keep, keep)], e)), e


@dataclass(frozen=True)
class MonteCarloResult:
    """Per-parameter error statistics over the trials."""

    method: str
    trials: int
    n_configurations: int
    names: tuple[str, ...]          # identifiable parameters
    rms_error: np.ndarray           # (b,) RMS of estimate − truth over trials
    predicted_std: np.ndarray       # (b,) RMS of the reported σ over trials
    nees: np.ndarray                # (trials,) eᵀ P⁻¹ e per trial
    nees_bounds: tuple[float, float]        # 95 % interval of the mean NEES, χ²(trials·b)/trials
    trial_bounds: tuple[float, float]       # 95 % interval of one trial's NEES, χ²(b)
    nees_bounds_999: tuple[float, float] = (0.0, float("inf"))   # 99.9 % interval of the mean NEES

    @property
    def honest(self) -> bool:
        """The mean NEES lies inside its 99.9 % interval."""
        lo, hi = self.nees_bounds_999
        return lo <= self.mean_nees <= hi

    @property
    def ratio(self) -> np.ndarray:
        return self.rms_error / self.predicted_std

    @property
    def mean_nees(self) -> float:
        return float(np.mean(self.nees))

    @property
    def inside_fraction(self) -> float:
        lo, hi = self.trial_bounds
        return float(np.mean((self.nees >= lo) & (self.nees <= hi)))

    def to_json(self) -> dict:
        return {
            "method": self.method, "trials": self.trials, "n_configurations": self.n_configurations,
            "parameters": {n: {"rms_error": float(e), "predicted_std": float(s), "ratio": float(e / s)}
                           for n, e, s in zip(self.names, self.rms_error, self.predicted_std)},
            "mean_nees": self.mean_nees, "dof": len(self.names), "mean_nees_95": list(self.nees_bounds),
            "mean_nees_999": list(self.nees_bounds_999), "honest": self.honest,
            "trial_nees_95": list(self.trial_bounds), "fraction_inside_trial_95": self.inside_fraction,
        }


def _trial(trial: int, *, robot: Robot, spec: MethodSpec, design, free, n: int, seed: int, noise: Noise,
           length_error: float, angle_error: float, workspace: Workspace, sigmas=None, weighted: bool = True):
    """One trial: ``(error (b,), reported σ (b,), NEES)``, from its own generator ``default_rng([seed, trial])``."""
    layout = spec.layout()
    rng = np.random.default_rng([seed, trial])
    true = perturb_robot(robot, layout, design.identifiable, rng, length_sigma=length_error,
                         angle_sigma=angle_error)
    if robot.leg_type.rods_per_actuator == 2:     # a delta: one rail and one reading per carriage
        true = rigid_carriages(true, held=set(layout.names) - set(design.identifiable))
    campaign, R, t = simulate_campaign(true, spec, n, rng, noise=noise, workspace=workspace)
    if sigmas:
        locked = (campaign.lock, campaign.lock_set) if (campaign.lock_set >= 0).any() else (None, None)
        campaign = rescale_noise(measure(true, spec, R, t, lock=locked[0], lock_set=locked[1]), campaign, noise,
                                 sigmas)
        campaign = campaign if weighted else replace(campaign, sigmas={})
    result = calibrate(Problem(robot, campaign, layout, noise), method=spec.describe(), design=design)
    e = (result.estimate - geometry_vector(true, layout))[free]
    return e, result.std[free], float(e @ np.linalg.solve(result.covariance, e))


def montecarlo(robot: Robot, spec: MethodSpec, trials: int, *, n_configs: int | None = None, seed: int = 0,
               noise: Noise = Noise(), length_error: float = 1e-3, angle_error: float = 1e-3,
               workspace: Workspace = Workspace(), progress=None, workers: int | None = 1,
               scheduler: str | None = None, sigmas: dict | None = None, weighted: bool = True) -> MonteCarloResult:
    """Repeat simulate → calibrate ``trials`` times; ``progress()`` is called after each trial.

    ``sigmas``: ``{σ column: (n,)}`` as a campaign's :attr:`gcal.io.campaign.Campaign.sigmas`, the σ of each
    reading of the ``n`` configurations of every trial (default: ``noise`` for all). ``weighted=False``
    draws the readings so but fits them with ``noise`` for all, as if the σ columns were dropped.

    The trials run through :func:`gcal.planning.parallel.parallel_map` on ``workers``
    local processes (``None``: all cores) or on the Dask ``scheduler``; each
    trial has its own seeded generator, so the numbers do not depend on either.
    """
    if trials < 2:
        raise GcalInputError(f"--trials must be at least 2, got {trials}")
    layout = spec.layout()
    n = spec.default_configurations() if n_configs is None else n_configs
    sigmas = check_sigma_arrays(sigmas, n)
    design = identify_method(robot, spec, n, seed=seed, workspace=workspace)
    free = np.array(sorted(layout.names.index(p) for p in design.identifiable))
    outcomes = parallel_map(_trial, range(trials), workers=workers, scheduler=scheduler, progress=progress,
                            robot=robot, spec=spec, design=design, free=free, n=n, seed=seed, noise=noise,
                            length_error=length_error, angle_error=angle_error, workspace=workspace, sigmas=sigmas,
                            weighted=weighted)
    errors = np.array([o[0] for o in outcomes])
    stds = np.array([o[1] for o in outcomes])
    nees = [o[2] for o in outcomes]
    b = len(free)
    return MonteCarloResult(
        method=spec.describe(), trials=trials, n_configurations=n,
        names=tuple(p for p in layout.names if p in set(design.identifiable)),
        rms_error=np.sqrt(np.mean(errors**2, axis=0)), predicted_std=np.sqrt(np.mean(stds**2, axis=0)),
        nees=np.array(nees), nees_bounds=mean_nees_interval(trials, b, 0.95),
        trial_bounds=(chi2_quantile(0.025, b), chi2_quantile(0.975, b)),
        nees_bounds_999=mean_nees_interval(trials, b, 0.999))
