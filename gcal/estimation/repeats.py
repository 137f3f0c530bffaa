"""Configurations measured more than once in a campaign, and what their spread says about drift.

A lab measures the home pose (or any pose) again every so often: the same
leg readings, within :data:`TOLERANCE` on every leg, make one group of
repeats. The robot is then where it was, so its measured position should
be too, within the instrument's noise. :func:`repeated_configurations`
finds the groups and measures their spread: each measured position's
deviation from its group's mean, a χ² of those deviations against the
points' σ, and a common linear rate of the deviations in time (hours, from
``tracker_time`` or ``time``), or in row order when the campaign has no
time column. The drift over the campaign is that rate times the
campaign's span. When the χ² exceeds its 99.9 % quantile the spread is
more than the stated noise: the robot or the instrument moved, and the
fit's advice says by how much (:func:`drift_advice`).
"""
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.estimation.chi2 import sf as chi2_sf
from gcal.estimation.drift import clock_values

TOLERANCE = 1e-5      # m on every leg reading: readings this close are one configuration (5σ of 2 µm legs)
P_LIMIT = 1e-3        # the spread is beyond the stated noise when its χ² has a p-value below this


@dataclass(frozen=True)
class Repeats:
    """The repeated configurations of a campaign with a measured position, and their spread."""

    groups: tuple[np.ndarray, ...]   # row indices (0-based) of each group, in campaign order, 2 or more each
    deviation: np.ndarray            # (m, 3) m: each grouped row's measured position minus its group's mean
    rows: np.ndarray                 # (m,) the grouped rows, in the order of ``deviation``
    hours: np.ndarray | None         # (m,) h since the campaign's first row, None without a time column
    temperature: np.ndarray | None   # (m,) °C, None without ``temperature_c``
    chi2: float                      # Σ |deviation|²/σ² of the grouped rows
    dof: int                         # 3·(rows − groups)
    p_value: float                   # of ``chi2`` (upper tail)
    rate: np.ndarray                 # (3,) common rate of the deviations, m per hour (per row without times)
    drift: float                     # m: |rate| times the campaign's span (hours, or rows − 1)

    @property
    def exceeds_noise(self) -> bool:
        return self.p_value < P_LIMIT

    def to_json(self) -> dict:
        """``repeats`` of RESULT.json (docs/files.md): 1-based rows, µm, hours and °C."""
        return {"tolerance_m": TOLERANCE, "groups": [[int(k) + 1 for k in g] for g in self.groups],
                "rows": [int(k) + 1 for k in self.rows],
                "deviation_um": np.round(self.deviation * 1e6, 3).tolist(),
                "hours": None if self.hours is None else self.hours.tolist(),
                "temperature_c": None if self.temperature is None else self.temperature.tolist(),
                "chi2": self.chi2, "dof": self.dof, "p_value": self.p_value,
                "rate_um": (self.rate * 1e6).tolist(), "rate_per": "hour" if self.hours is not None else "row",
                "drift_um": self.drift * 1e6, "exceeds_noise": self.exceeds_noise}


def repeat_groups(q: np.ndarray, tolerance: float = TOLERANCE) -> list[np.ndarray]:
    """Groups (row indices) of readings ``q`` ``(n, L)`` within ``tolerance`` of the group's first row on every leg.

    Row by row, each row not yet taken makes a group with the rows within
    ``tolerance`` of it that no earlier group took. The rows within
    ``tolerance`` of each other are found first (:func:`_close_pairs`), so a
    campaign costs a sort, not ``n²`` comparisons.
    """
    pairs = _close_pairs(np.asarray(q, dtype=float), tolerance)
    near = {}
    for a, b in pairs.tolist():
        near.setdefault(a, []).append(b)
        near.setdefault(b, []).append(a)
    groups, taken = [], set()
    for k in sorted(near):
        if k in taken:
            continue
        same = [k] + [j for j in near[k] if j not in taken]
        taken.update(same)
        if len(same) > 1:
            groups.append(np.array(sorted(same)))
    return groups


def _close_pairs(q: np.ndarray, tolerance: float) -> np.ndarray:
    """``(p, 2)`` rows ``(i, j)`` whose readings are within ``tolerance`` of each other on every leg.

    The rows are sorted on the leg with the widest range; a row is compared
    with the next ones in that order while that leg alone stays within
    ``tolerance`` (the sorted differences only grow), all rows at once.
    """
    n = len(q)
    if n < 2:
        return np.zeros((0, 2), dtype=int)
    key = int(np.argmax(np.nan_to_num(np.ptp(q, axis=0), nan=-1.0)))
    order = np.argsort(q[:, key], kind="stable")
    s = q[order]
    alive, pairs, d = np.arange(n - 1), [], 1
    while alive.size:
        alive = alive[alive + d < n]
        alive = alive[s[alive + d, key] - s[alive, key] <= tolerance]
        close = alive[np.abs(s[alive + d] - s[alive]).max(axis=1) <= tolerance]
        pairs.append(np.stack([order[close], order[close + d]], axis=1))
        d += 1
    return np.concatenate(pairs)


def _optional_clock(campaign, drift):
    try:
        return clock_values(campaign, drift)
    except GcalInputError:       # no such column, or a cell that is not a time or a temperature: not plotted
        return None


def repeated_configurations(campaign, noise, tolerance: float = TOLERANCE) -> Repeats | None:
    """The repeats of ``campaign`` among its rows with a measured position, or None when nothing repeats.

    ``noise``: the :class:`gcal.io.noise.Noise` whose ``position`` σ applies
    where the campaign gives no ``sigma_px sigma_py sigma_pz``.
    """
    rows = np.flatnonzero(campaign.has_position)
    groups = [rows[g] for g in repeat_groups(campaign.q[rows], tolerance)]
    if not groups:
        return None
    grouped = np.concatenate(groups)
    p = campaign.position
    deviation = np.concatenate([p[g] - p[g].mean(axis=0) for g in groups])
    sigma = np.full((len(grouped), 3), noise.position)
    for j, name in enumerate(("sigma_px", "sigma_py", "sigma_pz")):
        if name in campaign.sigmas:
            given = campaign.sigmas[name][grouped]
            sigma[:, j] = np.where(np.isfinite(given), given, sigma[:, j])
    chi2 = float(np.sum((deviation / sigma) ** 2))
    dof = 3 * (len(grouped) - len(groups))
    seconds, celsius = _optional_clock(campaign, "time"), _optional_clock(campaign, "temperature")
    clock = (seconds - seconds[0]) / 3600.0 if seconds is not None else np.arange(campaign.n, dtype=float)
    centred = np.concatenate([clock[g] - clock[g].mean() for g in groups])
    spread = float(centred @ centred)
    rate = centred @ deviation / spread if spread > 0 else np.zeros(3)
    return Repeats(tuple(groups), deviation, grouped, None if seconds is None else clock[grouped],
                   None if celsius is None else celsius[grouped],
                   chi2, dof, float(chi2_sf(chi2, dof)) if dof > 0 else 1.0, rate,
                   float(np.linalg.norm(rate) * np.ptp(clock)))


def drift_advice(campaign, noise) -> str | None:
    """"the robot or instrument drifted by X µm over the campaign …" when the repeats' spread exceeds the noise."""
    repeats = repeated_configurations(campaign, noise)
    if repeats is None or not repeats.exceeds_noise:
        return None
    over = "hours" if repeats.hours is not None else "rows"
    return (f"the robot or instrument drifted by {repeats.drift * 1e6:.3g} µm over the campaign: "
            f"{len(repeats.rows)} measurements of {len(repeats.groups)} repeated configuration(s) spread "
            f"{np.sqrt(repeats.chi2 / max(repeats.dof, 1)):.3g}× the stated noise, moving with the {over}; "
            "estimate it with --drift time (or temperature), or find what moved")
