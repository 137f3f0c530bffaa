"""Probe points for Klipper's reduced model of a delta: D-optimal (or another criterion) heights in the disc.

Klipper's model (:mod:`gcal.model.klipper_delta`, 6 or 9 parameters) gives a probe height at the point
``(x, y)`` of the bed the derivative ``∂z/∂θ`` of the nozzle's height at the carriages' positions there
(:meth:`gcal.model.klipper_delta.KlipperDelta.position_jacobian`), one equation a point. Whitened by the
probe's σ and scaled to prior units (1 mm for lengths, 1 mrad for the tower angles, as
:func:`gcal.planning.information.parameter_scale`), every point of the pool is one candidate of the same
exchange search as a Stewart-Gough's (:func:`gcal.planning.search.optimise`), and the equivalent random size is
found as there (:class:`gcal.planning.random_campaigns.RandomCampaigns`).
"""
import math
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.model.klipper_delta import KlipperDelta
from gcal.planning.delta_points import KLIPPER_POINTS, KlipperComparison, klipper_comparison
from gcal.planning.information import (ANGLE_SCALE, LENGTH_SCALE, Information, geometry_covariance,
                                       indices_of)
from gcal.planning.klipper_monte_carlo import disc_points, klipper_points
from gcal.planning.random_campaigns import RandomCampaigns
from gcal.planning.search import optimise

DEGREE_SCALE = math.degrees(ANGLE_SCALE)    # deg: a tower angle counts in units of 1 mrad
MM_SCALE = LENGTH_SCALE * 1e3               # mm: a length counts in units of 1 mm


@dataclass(frozen=True)
class ReducedPlan:
    """A plan of probe points for Klipper's model: the points, their prediction and the comparisons."""

    names: tuple[str, ...]
    xy: np.ndarray                  # (N, 2) planned points, mm from the bed point
    std: np.ndarray                 # (k,) predicted σ, mm or degrees
    scale: np.ndarray               # (k,) prior unit of each parameter, mm or degrees
    indices: dict                   # every criterion at the plan (indices_of)
    criterion: str
    sigma_mm: float
    pool_size: int
    random_std: float | None        # median largest σ of N random points, in the largest's unit
    equivalent_random: int | None   # random points for the plan's largest σ (None: more than the pool)
    klipper: KlipperComparison
    info: Information

    @property
    def largest(self) -> tuple[str, float]:
        j = int(np.argmax(self.std / self.scale))
        return self.names[j], float(self.std[j])


def reduced_information(nominal: KlipperDelta, names, xy_mm: np.ndarray, sigma_mm: float) -> Information:
    """:class:`Information` of probe heights at ``xy_mm`` (K, 2) for Klipper's parameters ``names``."""
    names = tuple(names)
    stable = nominal.stable_position(np.column_stack([xy_mm, np.zeros(len(xy_mm))]))
    _, dp = nominal.position_jacobian(stable, names)
    scale = np.array([DEGREE_SCALE if n.startswith("angle") else MM_SCALE for n in names])
    F = (dp[:, 2] / sigma_mm * scale)[:, None, :]
    k = len(names)
    return Information(F, names, scale, np.full(len(xy_mm), -1), {}, np.zeros((k, k)))


def plan_reduced(nominal: KlipperDelta, names, radius_mm: float, n: int, *, pool: int, criterion: str,
                 sigma_mm: float, seed: int) -> ReducedPlan:
    """Plan ``n`` probe points in the disc of ``radius_mm`` for Klipper's ``names`` (6 or 9 parameters).

    The pool is Klipper's 7 default points (its rows 0…6) and ``pool`` points drawn uniformly in the disc.
    """
    if criterion == "i":
        raise GcalInputError("--criterion i: Klipper's model has no platform positions to weigh; "
                             "use d, a, e, o2, o4, o5 or max-std")
    if n < len(names):
        raise GcalInputError(f"--configs {n}: Klipper's {len(names)} parameters need at least {len(names)} points")
    rng = np.random.default_rng(seed)
    xy = np.vstack([klipper_points(radius_mm), disc_points(radius_mm, pool, rng)])
    info = reduced_information(nominal, names, xy, sigma_mm)
    search = optimise(info, n, criterion)
    cov = geometry_covariance(info, search.rows)
    std = np.sqrt(np.diag(cov)) * info.scale
    indices = {c: v for c, v in indices_of(cov).items() if c != "i"}     # no platform positions to weigh
    randoms = RandomCampaigns(info, np.random.default_rng([seed, 1]))
    j = int(np.argmax(std / info.scale))
    random = randoms.median(n)
    return ReducedPlan(names=tuple(names), xy=xy[search.rows], std=std, scale=info.scale, indices=indices,
                       criterion=criterion, sigma_mm=sigma_mm, pool_size=len(xy),
                       random_std=float(random * info.scale[j]) if np.isfinite(random) else None,
                       equivalent_random=randoms.equivalent_size(indices["max-std"], n),
                       klipper=klipper_comparison(info, n, np.random.default_rng([seed, 3])), info=info)


def klipper_points_std(plan: ReducedPlan) -> np.ndarray | None:
    """``(k,)`` σ (mm or degrees) from Klipper's 7 default points alone, None if they do not identify the model."""
    cov = geometry_covariance(plan.info, np.arange(KLIPPER_POINTS))
    return None if cov is None else np.sqrt(np.diag(cov)) * plan.info.scale
