"""Units, numbers and time stamps as laser-tracker software writes them (docs/laser-tracker.md).

Shared by the export readers of :mod:`gcal.io.tracker_exports`: a header cell
``"X  [mm]"`` splits into its name and unit, a unit into its factor to
metres or radians, a cell into a float, a time stamp (``'11.10.2022
15:06:48.043``, with the leading quote some exports write, or ISO 8601)
into seconds. Every failure is one :class:`GcalInputError` naming the
place it is given.
"""
import math
import re
from datetime import datetime

from gcal.io.csv_table import NOT_FINITE as _NOT_FINITE, NUMBER as _NUMBER, show_cell
from gcal.errors import GcalInputError

LENGTH_UNITS = {"mm": 1e-3, "millimeter": 1e-3, "millimeters": 1e-3, "millimetre": 1e-3, "millimetres": 1e-3,
                "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
                "in": 0.0254, "inch": 0.0254, "inches": 0.0254}
ANGLE_UNITS = {"deg": math.pi / 180.0, "degree": math.pi / 180.0, "degrees": math.pi / 180.0, "°": math.pi / 180.0,
               "rad": 1.0, "radian": 1.0, "radians": 1.0}
# What the instrument recorded about the room, carried into the campaign: column name -> (units accepted, meaning)
AMBIENT = {"temperature_c": (("°c", "c", "degc", "deg c"), "air temperature, °C"),
           "pressure_mbar": (("mbar", "hpa"), "air pressure, mbar"),
           "humidity_percent": (("%", "%rh", "percent"), "relative humidity, %")}
TILT = "tilt_rad"          # a Leica export's Tilt, converted to radians and carried as this column
RECORDED = tuple(AMBIENT) + (TILT,)   # what the instrument recorded besides the point, carried into the campaign
MAX_COORDINATE = 1e4      # m: no tracker measures farther
NUMBER = re.compile(_NUMBER)       # csv_table's patterns (RE2 for pyarrow, the same in Python)
NOT_FINITE = re.compile(_NOT_FINITE, re.IGNORECASE)
_HEADER = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<unit>[^\]]*)\])?\s*$")
_TIME_FORMATS = ("%d.%m.%Y %H:%M:%S.%f", "%d.%m.%Y %H:%M:%S", "%Y-%m-%d %H:%M:%S.%f", "%Y-%m-%d %H:%M:%S")


def split_header(cell: str) -> tuple[str, str | None]:
    """``"X  [mm]"`` → ``("x", "mm")``; ``"Q0 "`` → ``("q0", None)``: the name lower case, inner spaces single."""
    m = _HEADER.match(cell.strip())
    name = " ".join(m.group("name").split()).lower()
    unit = m.group("unit")
    return name, None if unit is None else unit.strip()


def _factor(units: dict, unit: str | None, where: str, expected: str) -> float:
    factor = units.get((unit or "").strip().lower())
    if factor is None:
        shown = "no unit" if not unit else f"unit {unit!r}"
        raise GcalInputError(f"{where}: {shown}; expected {expected}")
    return factor


def length_factor(unit: str | None, where: str) -> float:
    """Metres per ``unit`` (mm, m, in, or their words); ``where`` names the column for the message."""
    return _factor(LENGTH_UNITS, unit, where, "a length in mm, m or in")


def angle_factor(unit: str | None, where: str) -> float:
    """Radians per ``unit`` (deg or rad)."""
    return _factor(ANGLE_UNITS, unit, where, "an angle in deg or rad")


def check_ambient_unit(column: str, unit: str | None, where: str) -> None:
    """Refuse a temperature, pressure or humidity in a unit gcal does not carry (°F, kPa, …)."""
    accepted, meaning = AMBIENT[column]
    if (unit or "").strip().lower() not in accepted:
        raise GcalInputError(f"{where}: unit {unit!r}; the campaign keeps the {meaning} "
                             f"(accepted: {', '.join(accepted)})")


def number(cell: str, where: str, *, bound: float = math.inf, empty_ok: bool = False) -> float:
    """The float of a decimal cell (NaN for an empty one when ``empty_ok``); refuses text, NaN, inf, |x| > bound."""
    text = cell.strip()
    if text == "":
        if empty_ok:
            return math.nan
        raise GcalInputError(f"{where}: empty; a number is required")
    if NOT_FINITE.fullmatch(text):
        raise GcalInputError(f"{where}: is {text!r}; values must be finite")
    if not NUMBER.fullmatch(text):
        raise GcalInputError(f"{where}: not a number: {show_cell(text)}")
    value = float(text)
    if not abs(value) <= bound:
        raise GcalInputError(f"{where}: {show_cell(text)} is out of range (at most {bound:g} in magnitude)")
    return value


def parse_time(cell: str, where: str) -> tuple[float, str]:
    """``(seconds, ISO 8601 text)`` of a time stamp: ``dd.mm.yyyy HH:MM:SS[.fff]``, ISO 8601, a leading ``'`` allowed.

    Time zones are not used: every time stamp of a campaign must be of the same clock, written without a zone.
    """
    text = cell.strip().lstrip("'").strip()
    if text == "":
        raise GcalInputError(f"{where}: empty time stamp")
    stamp = None
    for fmt in _TIME_FORMATS:
        try:
            stamp = datetime.strptime(text, fmt)
            break
        except ValueError:
            continue
    if stamp is None:
        try:
            stamp = datetime.fromisoformat(text)
        except ValueError:
            raise GcalInputError(f"{where}: not a time stamp: {show_cell(text)} (expected dd.mm.yyyy HH:MM:SS.fff "
                                 "or ISO 8601, e.g. 2022-10-11T15:06:48.043)") from None
    if stamp.tzinfo is not None:
        raise GcalInputError(f"{where}: {show_cell(text)} has a time zone; write every time stamp of the instrument "
                             "and the controller in the same local clock, without a zone")
    return (stamp - datetime(1970, 1, 1)).total_seconds(), stamp.isoformat(timespec="milliseconds")
