"""The workspace a user names for planning: ``--workspace x=0.2,rot=15`` or a TOML file with the same keys.

Half-ranges about the home pose (:func:`gcal.model.kinematics.home_pose`), as
:class:`gcal.simulation.sampling.Workspace` samples them: ``x``, ``y``, ``z`` in metres,
``rot`` in degrees (each of roll, pitch and yaw), and ``condition``, the
largest condition number of the leg Jacobian a pose may have. A key left out
keeps its default; a value may carry a leading ``±``.
"""
import math
import tomllib
from dataclasses import replace
from pathlib import Path

from gcal.errors import GcalInputError
from gcal.io.paths import read_input
from gcal.simulation.sampling import Workspace

KEYS = {"x": "m", "y": "m", "z": "m", "rot": "degrees", "condition": ""}
MAX_FILE_BYTES = 100_000


def parse_workspace(text: str | None, flag: str = "--workspace") -> Workspace:
    """The :class:`Workspace` of a ``--workspace`` value (None: the default workspace).

    A value ending in ``.toml`` is read as a file of ``key = number`` lines.
    Raises :class:`GcalInputError` naming ``flag`` (and the file) and the key.
    """
    if text is None:
        return Workspace()
    if str(text).endswith(".toml"):
        where = f"{flag} {text}"
        raw = read_input(Path(text), where, MAX_FILE_BYTES)
        try:
            data = tomllib.loads(raw.decode("utf-8-sig"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise GcalInputError(f"{where}: not a UTF-8 TOML file ({exc})") from None
        return _workspace(data, where)
    values = {}
    for item in str(text).split(","):
        key, sep, value = (s.strip() for s in item.partition("="))
        if not sep:
            raise GcalInputError(f"{flag} must be key=value pairs separated by commas (keys {', '.join(KEYS)}), "
                                 f"got {item[:40]!r}")
        if key in values:
            raise GcalInputError(f"{flag}: {key!r} given twice")
        values[key] = value.removeprefix("±")
    return _workspace(values, flag)


def _workspace(values: dict, where: str) -> Workspace:
    unknown = [k for k in values if k not in KEYS]
    if unknown:
        raise GcalInputError(f"{where}: unknown key {str(unknown[0])[:40]!r} (expected {', '.join(KEYS)})")
    numbers = {}
    for key, value in values.items():
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        if isinstance(value, bool) or not math.isfinite(number) or number < 0:
            raise GcalInputError(f"{where}: {key} must be a non-negative number{' in ' + KEYS[key] if KEYS[key] else ''}"
                                 f", got {str(value)[:40]!r}")
        numbers[key] = number
    if numbers.get("rot", 0.0) >= 90:
        raise GcalInputError(f"{where}: rot must be below 90 degrees, got {numbers['rot']:g}")
    if "condition" in numbers and numbers["condition"] <= 1:
        raise GcalInputError(f"{where}: condition must be a number above 1, got {numbers['condition']:g}")
    default = Workspace()
    translation = tuple(numbers.get(k, h) for k, h in zip("xyz", default.translation))
    return replace(default, translation=translation,
                   rotation=math.radians(numbers["rot"]) if "rot" in numbers else default.rotation,
                   max_condition=numbers.get("condition", default.max_condition))
