"""Readings as controllers write them: leg readings in mm or motor steps, encoder angles in [0, 2π) or counts.

gcal works in metres and radians with angles in ``(−π, π]``. A controller
may log its leg readings in millimetres or in motor steps, and its encoder
angles as ``[0, 2π)`` or as raw counts. :class:`ReadingUnits` says which,
and :meth:`ReadingUnits.convert` turns the cells of a campaign or readings
file into gcal's units before they are checked, so that the usual bounds
and messages apply to the converted values. A reading's σ column
(``sigma_q<i>``, ``sigma_theta<j>_<i>``) is in the unit of its reading and
is scaled with it (an angle's σ is not wrapped).

Wrapping: an angle ``θ`` in ``[π, 2π)`` becomes ``θ − 2π``; one in
``(−π, π)`` stays; ``π`` stays ``π``. Counts ``c`` give ``θ = 2π·c/N`` with
``N`` counts per turn, then the same wrap; a count outside ``[−N/2, N)`` is
refused (more than a turn: most likely the wrong ``N``).
"""
import math
import re
from dataclasses import dataclass, replace

from gcal.errors import GcalInputError
from gcal.io.csv_table import NUMBER as NUMBER_PATTERN

NUMBER = re.compile(NUMBER_PATTERN)     # csv_table's pattern (RE2 for pyarrow, the same in Python)

LEG_UNITS = ("m", "mm", "steps")
MAX_STEPS_PER_METRE = 1e9      # 1 nm a step: no motor is finer
MAX_COUNTS_PER_TURN = 2 ** 32  # a 32-bit encoder
_LEG = re.compile(r"(sigma_)?q[1-9][0-9]*")
_ANGLE = re.compile(r"(sigma_)?theta[12]_[1-9][0-9]*")


@dataclass(frozen=True)
class ReadingUnits:
    """The units a file's leg readings and encoder angles are written in."""

    legs: str = "m"                        # "m", "mm" or "steps" (then steps_per_metre)
    steps_per_metre: float | None = None   # motor steps per metre of leg (--steps-per-metre), legs "steps" only
    counts_per_turn: int | None = None     # encoder counts per turn (--counts-per-turn); None: angles in rad

    def __post_init__(self):
        if self.legs not in LEG_UNITS:
            raise GcalInputError(f"--leg-units must be one of {', '.join(LEG_UNITS)}, got {self.legs!r}")
        if self.legs == "steps":
            s = self.steps_per_metre
            if s is None:
                raise GcalInputError("--leg-units steps needs --steps-per-metre S (motor steps per metre of leg)")
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not (0 < s <= MAX_STEPS_PER_METRE):
                raise GcalInputError(f"--steps-per-metre must be a number in (0, {MAX_STEPS_PER_METRE:g}], got {s!r}")
        elif self.steps_per_metre is not None:
            raise GcalInputError(f"--steps-per-metre is for --leg-units steps, not {self.legs}")
        n = self.counts_per_turn
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_COUNTS_PER_TURN):
            raise GcalInputError(f"--counts-per-turn must be an integer from 2 to {MAX_COUNTS_PER_TURN}, got {n!r}")

    @property
    def metres_per_leg_unit(self) -> float:
        return {"m": 1.0, "mm": 1e-3}.get(self.legs) or 1.0 / self.steps_per_metre

    @property
    def is_default(self) -> bool:
        """Metres and radians: cells pass unchanged, except encoder angles in ``[π, 2π)``, which are wrapped."""
        return self.legs == "m" and self.counts_per_turn is None

    def convert(self, table, where: str):
        """``table`` (:class:`gcal.io.csv_table.Table`, its rows checked) with the leg and encoder columns in
        metres and wrapped radians.

        Cells that are empty or not numbers are left as they are, for the
        reader to refuse with its usual message. Raises :class:`GcalInputError`
        naming ``where``, the row and the column for an angle outside the
        accepted range. Leg readings already in metres are left untouched.
        """
        import pyarrow as pa
        jobs = [h for h in dict.fromkeys(table.header)
                if (_LEG.fullmatch(h) and self.metres_per_leg_unit != 1.0) or _ANGLE.fullmatch(h)]
        if not jobs:
            return table
        columns = list(table.columns)
        for name in jobs:
            out = []
            for i, cell in enumerate(table.text(name)):
                if not cell or not NUMBER.fullmatch(cell):
                    out.append(cell)
                else:
                    out.append(repr(self._value(float(cell), name, f"{where} row {i + 1}")))
            j = len(table.header) - 1 - table.header[::-1].index(name)
            columns[j] = pa.array(out, type=pa.string())
        return replace(table, columns=columns, _trimmed={})

    def _value(self, x: float, name: str, where: str) -> float:
        if _LEG.fullmatch(name):
            return x * self.metres_per_leg_unit
        sigma = name.startswith("sigma_")
        if self.counts_per_turn is not None:
            n = self.counts_per_turn
            if not sigma and not -n / 2 <= x < n:
                raise GcalInputError(f"{where}: {name!r} is {x:g} counts; with --counts-per-turn {n} a reading "
                                     f"lies in [{-n / 2:g}, {n}) (more than a turn: is N right?)")
            x = 2.0 * math.pi * x / n
        elif not sigma and not -math.pi <= x < 2.0 * math.pi:
            raise GcalInputError(f"{where}: {name!r} is {x:g} rad; an encoder angle lies in (−π, π] or [0, 2π) "
                                 "(counts: --counts-per-turn N)")
        return x if sigma or x <= math.pi else x - 2.0 * math.pi


DEFAULT = ReadingUnits()


def from_options(leg_units: str | None, steps_per_metre: float | None, counts_per_turn: int | None) -> ReadingUnits:
    """The :class:`ReadingUnits` of the CLI's ``--leg-units``, ``--steps-per-metre``, ``--counts-per-turn``."""
    return ReadingUnits(leg_units or "m", steps_per_metre, counts_per_turn)
