"""Klipper's two calibrations as gauges on a delta robot file and its campaign (docs/klipper.md, section 5).

``--model klipper-basic`` fits Klipper's 6 parameters (``delta_radius``,
tower angles a and b, three endstops) and ``klipper-extended`` its 9 (and
the three arm lengths) by :func:`gcal.estimation.klipper_fit.fit_reduced`,
with the rest of the geometry held at the robot file's values. The robot
file must be one Klipper's model describes (exact parallelograms, vertical
rails, the bed at z = 0: what ``gcal import klipper`` writes); the fitted
robot is written the same way (:func:`fitted_robot`).

The campaign's readings are metres of carriage travel from each endstop;
the reduced model here counts them as "steps" of 1 mm (stable position =
reading × 1000), which is Klipper's kinematics with every step distance
1 mm. Heights and distances are in mm, as Klipper's.
"""
from dataclasses import dataclass, replace

import numpy as np

from gcal.errors import GcalInputError
from gcal.estimation.chi2 import cdf as chi2_cdf, quantile, sf as chi2_sf
from gcal.estimation.fit import CONSISTENT_NOISE_SCALE
from gcal.estimation.klipper_fit import (KlipperFit, Observations, dof_for_noise_within, fit_reduced, klipper_weights,
                                         noise_interval, reduced_start)
from gcal.model.delta import LinearDelta, from_klipper
from gcal.model.klipper_delta import BASIC, EXTENDED, KlipperDelta

MODELS = {"klipper-basic": BASIC, "klipper-extended": EXTENDED}
MM = 1e3                        # mm per m
EXPRESSIBLE = 1e-9              # m: a robot file Klipper's model describes is rebuilt from it to this
TRUST_LEVEL = 1e-3              # the χ² test's two-sided level: outside its 99.9 % interval the fit is not trusted
NOISE_WITHIN = 0.2              # "σ known within 20 %", for the advice on how many points to probe


@dataclass(frozen=True)
class GaugeData:
    """A campaign in the reduced model's units: stable positions in mm of carriage travel, lengths in mm."""

    heights: np.ndarray           # (n,) probed and hand-measured nozzle heights
    height_stable: np.ndarray     # (n, 3)
    distances: np.ndarray         # (k,)
    distance_stable: tuple        # ((k, 3), (k, 3))

    def observations(self, height_sigma: float, distance_sigma: float, with_distances: bool = True) -> Observations:
        use = with_distances and len(self.distances) > 0
        return Observations(heights=self.heights, height_stable=self.height_stable,
                            distances=self.distances if use else None,
                            distance_stable=self.distance_stable if use else None,
                            height_sigma=height_sigma, distance_sigma=distance_sigma)


def gauge_data(campaign) -> GaugeData:
    """The :class:`GaugeData` of a :class:`gcal.io.delta_campaign.DeltaCampaign` (metres)."""
    return GaugeData(heights=np.concatenate([campaign.probe_z, campaign.tool_z]) * MM,
                     height_stable=np.vstack([campaign.probe_q, campaign.tool_q]) * MM,
                     distances=campaign.distance * MM,
                     distance_stable=(campaign.distance_q[0] * MM, campaign.distance_q[1] * MM))


def reduced_model(robot: LinearDelta, where: str) -> KlipperDelta:
    """Klipper's model of ``robot`` (readings as 1 mm steps). :class:`GcalInputError` if it is not one."""
    model = reduced_start(robot)
    rebuilt = fitted_robot(robot, model)
    gap = max(float(np.max(np.abs(np.asarray(getattr(rebuilt, f), float) - np.asarray(getattr(robot, f), float))))
              for f in ("rail_points", "rail_directions", "offsets", "carriage_joints", "effector_joints",
                        "rod_lengths", "bed_point", "bed_normal"))
    if not gap <= EXPRESSIBLE:
        raise GcalInputError(f"{where}: --model klipper-*: this delta is not one Klipper's model describes (its "
                             f"geometry differs from Klipper's nearest by {gap * MM:.3g} mm: unequal rods, tilted "
                             "rails or bed); use --model full")
    return model


def fitted_robot(robot: LinearDelta, model: KlipperDelta) -> LinearDelta:
    """The robot file of Klipper's ``model`` with ``robot``'s effector size, rod spacing, probe and stroke."""
    effector_radius = float(np.linalg.norm(robot.effector_joints[0].mean(axis=0)))
    spacing = float(np.linalg.norm(robot.carriage_joints[0, 0] - robot.carriage_joints[0, 1]))
    built = from_klipper(model, robot.name, robot.print_radius, effector_radius, spacing,
                         probe_offset=robot.probe_offset, reach=float(robot.strokes[:, 1].max()))
    return replace(built, step_distances=robot.step_distances)


@dataclass(frozen=True)
class Weights:
    """The σ of a height and of a distance (mm), and whether they are the noise or only Klipper's weighting."""

    height: float
    distance: float
    stated: bool


def weights(data: GaugeData, probe_sigma_m: float | None, distance_sigma_m: float | None,
            model_name: str = "klipper-extended") -> Weights:
    """Stated σ (m) → mm; without a distance σ, Klipper's balance of the two kinds; without a probe σ,
    Klipper's weighting only (the fit then takes the noise from its residuals). ``klipper-basic`` uses no
    distances, so its heights have unit weight."""
    used = len(data.distances) if model_name == "klipper-extended" else 0
    hs, ds = klipper_weights(len(data.heights), used)
    if probe_sigma_m is None:
        return Weights(hs, ds, False)
    height = probe_sigma_m * MM
    return Weights(height, distance_sigma_m * MM if distance_sigma_m is not None else height * ds / hs, True)


def calibrate_gauge(model_name: str, start: KlipperDelta, data: GaugeData, w: Weights) -> KlipperFit:
    """Klipper's fit: ``klipper-basic`` on the heights (DELTA_CALIBRATE), ``klipper-extended`` on the heights and
    distances (DELTA_ANALYZE)."""
    names = MODELS[model_name]
    obs = data.observations(w.height, w.distance, model_name == "klipper-extended")
    if obs.n_equations < len(names):
        raise GcalInputError(f"--model {model_name}: {obs.n_equations} heights and distances cannot determine its "
                             f"{len(names)} parameters; probe at least {len(names) - obs.n_equations} more points")
    return fit_reduced(start, obs, names, noise_known=w.stated)


def chi2_test(fit: KlipperFit, stated: bool) -> dict:
    """RESULT.json's ``fit``: χ², its two-sided p-value and 99.9 % interval, and how well σ is known."""
    out = {"chi2": fit.cost, "dof": fit.dof, "reduced_chi2": fit.cost / fit.dof if fit.dof else None,
           "noise_scale": fit.noise_scale if fit.dof else None, "noise_stated": stated}
    if fit.dof < 1:
        return {**out, "p_value": None, "consistent": False, "passed": False, "sigma_interval_95": None,
                "points_for_sigma_within_20_percent": len(fit.names) + dof_for_noise_within(NOISE_WITHIN)}
    low, high = noise_interval(fit.dof)
    p = min(1.0, 2.0 * min(chi2_cdf(fit.cost, fit.dof), chi2_sf(fit.cost, fit.dof)))
    lo, hi = CONSISTENT_NOISE_SCALE
    return {**out, "p_value": p if stated else None,
            "chi2_interval_999": [quantile(TRUST_LEVEL / 2, fit.dof), quantile(1 - TRUST_LEVEL / 2, fit.dof)],
            "consistent": bool(lo <= fit.noise_scale <= hi) if stated else None,
            "passed": bool(p >= TRUST_LEVEL) if stated else None,
            "sigma_interval_95": [low, high],
            "points_for_sigma_within_20_percent": len(fit.names) + dof_for_noise_within(NOISE_WITHIN)}


def result_json(model_name: str, start: KlipperDelta, fit: KlipperFit, test: dict, w: Weights) -> dict:
    """RESULT.json of a Klipper gauge: the parameters in Klipper's names and units, their σ, and the χ² test."""
    units = {n: "deg" if n.startswith("angle") else "mm" for n in fit.names}
    parameters = {n: {"nominal": float(a), "estimate": float(b), "std": float(s), "unit": units[n],
                      "identifiable": True}
                  for n, a, b, s in zip(fit.names, start.vector(fit.names), fit.model.vector(fit.names), fit.std)}
    m = fit.model
    klipper = {"delta_radius": m.radius, **{f"stepper_{t}": {"angle": m.angles[i], "arm_length": m.arms[i],
                                                             "position_endstop": m.endstops[i]}
                                            for i, t in enumerate("abc")}}
    return {"method": "probe", "model": model_name, "rank": len(fit.names), "converged": fit.converged,
            "status": fit.status, "iterations": fit.iterations, "parameters": parameters, "klipper": klipper,
            "noise": {"height_mm": w.height, "distance_mm": w.distance, "stated": w.stated},
            "residuals": {"height_sse_mm2": fit.height_sse}, "fit": test}
