"""Monte-Carlo check of the Klipper gauges' σ: simulated probe heights, refits, and the mean NEES.

Each trial draws a true printer about the robot file's (Klipper's parameters
off by :data:`PERTURBATION`), probes it at Klipper's 7 default points on the
printable disc and ``n_points − 7`` more drawn uniformly in it, with heights
of noise σ, and fits the parameters from the nominal printer with the noise
stated. With honest σ the NEES ``eᵀC⁻¹e`` of the errors ``e`` follows
χ²(k), so the mean of ``T`` trials lies within ``[χ²_{0.0005}(Tk),
χ²_{0.9995}(Tk)]/T`` with probability 99.9 %.
"""
from dataclasses import dataclass

import numpy as np

from gcal.estimation.chi2 import quantile
from gcal.estimation.klipper_fit import Observations, fit_reduced
from gcal.model.klipper_delta import KlipperDelta

PERTURBATION = {"delta_radius": 0.2, "angle": 0.1, "endstop": 0.2, "arm": 0.2}   # mm or degrees, 1 σ
KLIPPER_FRACTIONS = (0.95, 0.90, 0.85, 0.70, 0.75, 0.80)    # DELTA_CALIBRATE's default points, of its radius


@dataclass(frozen=True)
class KlipperMonteCarlo:
    names: tuple
    trials: int
    n_points: int
    sigma_mm: float
    nees: np.ndarray              # (trials,)
    interval: tuple               # the mean NEES's 99.9 % interval

    @property
    def mean_nees(self) -> float:
        return float(np.mean(self.nees))

    @property
    def inside(self) -> bool:
        return self.interval[0] <= self.mean_nees <= self.interval[1]

    def to_json(self) -> dict:
        return {"model_parameters": list(self.names), "trials": self.trials, "n_points": self.n_points,
                "sigma_mm": self.sigma_mm, "mean_nees": self.mean_nees, "nees_interval_999": list(self.interval),
                "inside": self.inside}


def klipper_points(radius: float) -> np.ndarray:
    """(7, 2) DELTA_CALIBRATE's default points: the centre, and six towards and between the towers."""
    a = np.radians(90.0 + 60.0 * np.arange(6))
    r = radius * np.asarray(KLIPPER_FRACTIONS)
    return np.vstack([[0.0, 0.0], np.column_stack([r * np.cos(a), r * np.sin(a)])])


def disc_points(radius: float, n: int, rng) -> np.ndarray:
    """(n, 2) points drawn uniformly in the disc of ``radius``."""
    r = radius * np.sqrt(rng.uniform(size=n))
    a = rng.uniform(0, 2 * np.pi, size=n)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def probe_points(radius: float, n_points: int, rng) -> np.ndarray:
    """Klipper's 7 points and ``n_points − 7`` drawn uniformly in the disc of ``radius``."""
    return np.vstack([klipper_points(radius), disc_points(radius, n_points - 7, rng)])


def klipper_montecarlo(nominal: KlipperDelta, names, radius: float, n_points: int, trials: int, seed: int,
                       sigma_mm: float, progress=None) -> KlipperMonteCarlo:
    names = tuple(names)
    rng = np.random.default_rng(seed)
    spread = np.array([PERTURBATION[n if n == "delta_radius" else n.split("_")[0]] for n in names])
    nees = np.empty(trials)
    for t in range(trials):
        truth = nominal.with_vector(names, nominal.vector(names) + rng.normal(0.0, spread))
        xy = probe_points(radius, n_points, rng)
        stable = truth.stable_position(np.column_stack([xy, np.zeros(len(xy))]))
        obs = Observations(heights=rng.normal(0.0, sigma_mm, len(xy)), height_stable=stable, height_sigma=sigma_mm)
        fit = fit_reduced(nominal, obs, names, noise_known=True)
        e = fit.model.vector(names) - truth.vector(names)
        nees[t] = e @ np.linalg.solve(fit.covariance, e)
        if progress:
            progress()
    k = len(names)
    interval = (quantile(0.0005, trials * k) / trials, quantile(0.9995, trials * k) / trials)
    return KlipperMonteCarlo(names, trials, n_points, sigma_mm, nees, interval)
