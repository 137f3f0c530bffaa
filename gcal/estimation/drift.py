"""A linear drift of the measured points, in time or in temperature: the clock each configuration was measured at.

With ``calibrate --drift time`` (or ``temperature``) a measured point is
predicted as ``p + d·τ_k``: ``p`` what the instrument would measure at the
campaign's start, ``d = (drift_x, drift_y, drift_z)`` a rate in the
instrument frame's axes (m per hour, or m per kelvin), ``τ_k`` the hours
since the first configuration's time stamp (or the kelvin since its
temperature). A tracker whose frame creeps as the room warms, or whose
stand settles, gives this; so does a robot base that creeps, which the
points cannot tell from the instrument.

The time column is ``tracker_time`` (as ``gcal import tracker`` writes
it), else ``time`` (the controller's); the temperature column is
``temperature_c``. Time stamps are ISO 8601 or ``dd.mm.yyyy HH:MM:SS``
(:func:`gcal.io.tracker_units.parse_time`), temperatures plain numbers.
"""
import math

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.campaign import Campaign
from gcal.io.tracker_units import parse_time

DRIFTS = ("time", "temperature")
TIME_COLUMNS = ("tracker_time", "time")
TEMPERATURE_COLUMN = "temperature_c"
MAX_TEMPERATURE = 1000.0     # °C: a sanity bound on a cell


def clock_column(campaign: Campaign, drift: str) -> str:
    """The campaign's column that ``drift`` reads; :class:`GcalInputError` naming ``--drift`` when it has none."""
    if drift not in DRIFTS:
        raise GcalInputError(f"--drift must be one of {', '.join(DRIFTS)}, got {drift!r}")
    names = TIME_COLUMNS if drift == "time" else (TEMPERATURE_COLUMN,)
    for name in names:
        if name in campaign.extra:
            return name
    raise GcalInputError(f"--drift {drift}: the campaign has no {' or '.join(names)} column")


def clock_values(campaign: Campaign, drift: str, where: str = "campaign") -> np.ndarray:
    """``(n,)`` seconds (time, since 1970) or °C (temperature) of each row; errors name the row and the column."""
    name = clock_column(campaign, drift)
    out = np.empty(campaign.n)
    for i, cell in enumerate(campaign.extra[name]):
        at = f"{where} row {i + 1} column {name!r}"
        if drift == "time":
            out[i] = parse_time(str(cell), f"--drift time: {at}")[0]
            continue
        try:
            value = float(str(cell).strip())
        except ValueError:
            raise GcalInputError(f"--drift temperature: {at} is not a number: {str(cell)[:40]!r}") from None
        if not (math.isfinite(value) and abs(value) <= MAX_TEMPERATURE):
            raise GcalInputError(f"--drift temperature: {at} is {value!r}; expected a finite °C within "
                                 f"±{MAX_TEMPERATURE:g}")
        out[i] = value
    return out


def drift_clock(campaign: Campaign, drift: str | None) -> np.ndarray:
    """``(n,)`` ``τ_k``: hours (time) or kelvin (temperature) since the first row; zeros when ``drift`` is None."""
    if drift is None:
        return np.zeros(campaign.n)
    values = clock_values(campaign, drift)
    return (values - values[0]) / (3600.0 if drift == "time" else 1.0)


def check_drift(campaign: Campaign, drift: str, where: str = "campaign") -> None:
    """Refuse ``--drift`` on a campaign it cannot be estimated from, with one line naming the reason."""
    values = clock_values(campaign, drift, where)
    if np.ptp(values) == 0:
        raise GcalInputError(f"--drift {drift}: every row has the same {clock_column(campaign, drift)}: "
                             "no drift can be told from a constant")
    if campaign.has_pose.any():
        raise GcalInputError(f"--drift {drift}: the campaign has full poses (qw qx qy qz); a drift is estimated "
                             "for measured points only (px py pz, or reflectors)")
