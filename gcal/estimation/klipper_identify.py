"""What a campaign's heights (and distances) determine of Klipper's parameters, and what they confuse.

The whitened Jacobian of the reduced model's residuals
(:func:`gcal.estimation.klipper_fit.residuals`) at the robot file's
geometry, its angle columns in mm of arc at the tower radius so that every
column is a length, is decomposed by SVD. A singular value below
:data:`RANK_TOLERANCE` of the largest is a combination the data do not
determine at all; the smallest kept ones are the weak combinations, each
with its σ (the noise over the singular value). A bed tilt has no parameter
in Klipper's model: its height pattern at the probe points is fitted by the
parameters, and what they absorb is what a tilted bed does to them.
"""
from dataclasses import dataclass

import numpy as np

from gcal.estimation.klipper_fit import residuals
from gcal.model.klipper_delta import KlipperDelta

# Relative singular value below which a combination is not determined: far above rounding (about 1e-15 of the
# largest at a condition of 1e1 to 1e3), far below the weakest physical combination of these models (3e-4).
RANK_TOLERANCE = 1e-9
BED_TILT = 1e-3               # the bed tilt shown: 1 mm per m (0.057°)
SHOWN_WEAK = 2                # weak combinations printed beyond the undetermined ones
SHOWN_TERMS = 4               # terms of a combination printed


@dataclass(frozen=True)
class Combination:
    """A unit combination of the parameters (angles in mm of arc) and its σ (mm), ``inf`` when undetermined."""

    coefficients: np.ndarray
    sigma: float


@dataclass(frozen=True)
class Identifiability:
    names: tuple
    n_heights: int
    n_distances: int
    rank: int
    std: np.ndarray                 # (k,) σ of each parameter (mm, degrees); inf for those in an undetermined one
    undetermined: tuple             # of Combination, σ inf
    weak: tuple                     # of Combination, the weakest determined ones
    tilt: dict                      # "x", "y": (fraction absorbed, parameter change (k,), height left RMS mm)
    arc: np.ndarray                 # (k,) mm per unit of each parameter (radius·π/180 for an angle, else 1)
    sigmas: np.ndarray              # (rank,) σ (mm) of every determined combination, the smallest first


def arc_scale(model: KlipperDelta, names) -> np.ndarray:
    return np.array([model.radius * np.pi / 180.0 if n.startswith("angle") else 1.0 for n in names])


def identifiability(model: KlipperDelta, obs, names) -> Identifiability:
    """Rank, σ, undetermined and weak combinations, and the bed tilt's effect, of ``obs`` (with its σ) on ``names``."""
    names = tuple(names)
    _, jac = residuals(model, obs, names)
    arc = arc_scale(model, names)
    u, s, vt = np.linalg.svd(jac / arc, full_matrices=True)
    s_all = np.concatenate([s, np.zeros(len(names) - len(s))])
    kept = s_all > RANK_TOLERANCE * s_all[0]
    rank = int(kept.sum())
    undetermined = tuple(Combination(v, np.inf) for v in _canonical(vt[~kept]))
    weak = tuple(Combination(vt[k], float(1.0 / s_all[k])) for k in np.flatnonzero(kept)[::-1][:SHOWN_WEAK])
    null = vt[~kept]
    std = np.full(len(names), np.inf)
    free = np.all(np.abs(null) <= 1e-6, axis=0) if len(null) else np.ones(len(names), bool)
    cov = (vt[kept].T / s_all[kept] ** 2) @ vt[kept]
    std[free] = np.sqrt(np.diag(cov))[free] / arc[free]
    n_h = 0 if obs.heights is None else len(obs.heights)
    n_d = 0 if obs.distances is None else len(obs.distances)
    return Identifiability(names, n_h, n_d, rank, std, undetermined, weak, _bed_tilt(model, obs, jac, n_h), arc,
                           1.0 / s_all[kept])


def _canonical(null: np.ndarray) -> np.ndarray:
    """A basis of the row space of ``null`` that does not depend on the SVD's choice within it: its reduced row
    echelon form in the parameters' order (pivots above 0.1 of the rows' size), each row scaled to unit length."""
    a = null.copy()
    row = 0
    for col in range(a.shape[1]):
        if row == len(a):
            break
        pivot = row + int(np.argmax(np.abs(a[row:, col])))
        if abs(a[pivot, col]) < 0.1:
            continue
        a[[row, pivot]] = a[[pivot, row]]
        a[row] /= a[row, col]
        others = np.arange(len(a)) != row
        a[others] -= np.outer(a[others, col], a[row])
        row += 1
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def _bed_tilt(model, obs, jac, n_heights) -> dict:
    """A tilt of :data:`BED_TILT` about each bed axis, fitted by the parameters at the heights (distances unchanged)."""
    xy = model.position(obs.height_stable)[:, :2]
    out = {}
    for axis, column in (("x", 0), ("y", 1)):
        pattern = np.zeros(len(jac))
        pattern[:n_heights] = BED_TILT * xy[:, column] / obs.height_sigma
        step, *_ = np.linalg.lstsq(jac, pattern, rcond=None)
        left = (pattern - jac @ step)[:n_heights] * obs.height_sigma
        out[axis] = (1.0 - float(np.linalg.norm(left) / np.linalg.norm(pattern[:n_heights] * obs.height_sigma)),
                     step, float(np.sqrt(np.mean(left ** 2))))
    return out


def describe(c: Combination, names, terms: int = SHOWN_TERMS) -> str:
    """``+0.60 arm_a +0.60 arm_b …``: the largest terms of a combination, its sign fixed by the largest."""
    coef = c.coefficients * np.sign(c.coefficients[np.argmax(np.abs(c.coefficients))])
    order = np.argsort(-np.abs(coef))[:terms]
    return " ".join(f"{coef[k]:+.2f} {names[k]}" for k in order if abs(coef[k]) >= 0.05)


@dataclass(frozen=True)
class GaugeReport:
    """``identify --model klipper-*``: the analyses of the heights alone and, with distances, of both."""

    model: str
    names: tuple
    noise_mm: float               # σ of a height used, mm
    noise_source: str             # "stated" or "the fit's own estimate, N degrees of freedom"
    analyses: tuple               # of (label, Identifiability)

    def to_json(self) -> dict:
        def combo(c, names):
            return {"sigma_mm": None if not np.isfinite(c.sigma) else c.sigma,
                    "coefficients": {n: float(v) for n, v in zip(names, c.coefficients)}}
        out = []
        for label, a in self.analyses:
            out.append({"data": label, "n_heights": a.n_heights, "n_distances": a.n_distances, "rank": a.rank,
                        "n_params": len(a.names),
                        "std": {n: (float(s) if np.isfinite(s) else None) for n, s in zip(a.names, a.std)},
                        "undetermined": [combo(c, a.names) for c in a.undetermined],
                        "weak": [combo(c, a.names) for c in a.weak],
                        "bed_tilt": {axis: {"absorbed": f, "height_left_rms_mm": left,
                                            "change": {n: float(v) for n, v in zip(a.names, step)}}
                                     for axis, (f, step, left) in a.tilt.items()}})
        return {"model": self.model, "method": "probe", "noise_mm": self.noise_mm, "noise_source": self.noise_source,
                "angle_units": "degrees; combinations in mm of arc at the tower radius", "analyses": out,
                "effector_tilt": "not a parameter of Klipper's model"}


def identify_report(model_name, model, data, w) -> GaugeReport:
    """The analyses of ``model_name`` on ``data`` with the weights ``w`` (stated noise, or the fit's estimate)."""
    from gcal.errors import GcalInputError
    from gcal.estimation.klipper_gauge import MODELS, calibrate_gauge
    names = MODELS[model_name]
    scale, source = 1.0, "stated"
    if not w.stated:
        obs = data.observations(w.height, w.distance, model_name == "klipper-extended")
        if obs.n_equations <= len(names):
            raise GcalInputError(f"--noise probe=σ is needed: {obs.n_equations} measurements for {len(names)} "
                                 "parameters leave no degree of freedom to estimate the probe noise from")
        fit = calibrate_gauge(model_name, model, data, w)
        scale, source = fit.noise_scale, f"the fit's own estimate, {fit.dof} degree{'s' if fit.dof > 1 else ''} of freedom"
    hs, ds = w.height * scale, w.distance * scale
    analyses = [("heights", identifiability(model, data.observations(hs, ds, False), names))]
    if model_name == "klipper-extended" and len(data.distances):
        analyses.append(("heights and distances", identifiability(model, data.observations(hs, ds, True), names)))
    return GaugeReport(model_name, names, hs, source, tuple(analyses))
