"""Measurement noise standard deviations (spec §5 ``--noise``)."""
import math
from dataclasses import dataclass, fields, replace

from gcal.errors import GcalInputError


@dataclass(frozen=True)
class Noise:
    """One standard deviation per measurement type. Metres and radians."""

    q: float = 2e-6             # prismatic leg readings, m
    position: float = 1e-5      # measured F_E origin (laser tracker), m
    orientation: float = 2e-5   # measured F_E orientation, rad (per axis)
    angle: float = 2e-5         # inclinometer and U-joint encoder angles, rad
    lock: float = 1e-6          # play of a locked passive joint, rad

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise GcalInputError(f"noise {f.name!r} must be a positive number, got {value!r}")

    @classmethod
    def parse(cls, text: str | None) -> "Noise":
        """``"q=2e-6,position=1e-5"`` → :class:`Noise`; keys left out keep their defaults."""
        noise = cls()
        if not text:
            return noise
        names = [f.name for f in fields(cls)]
        updates = {}
        for item in text.split(","):
            key, sep, value = item.partition("=")
            key = key.strip()
            if not sep or key not in names:
                raise GcalInputError(f"--noise: {item.strip()!r} is not key=value with key one of {', '.join(names)}")
            try:
                updates[key] = float(value)
            except ValueError:
                raise GcalInputError(f"--noise: {key} must be a number, got {value.strip()!r}") from None
        return replace(noise, **updates)

    def scaled(self, factor: float) -> "Noise":
        return Noise(**{f.name: getattr(self, f.name) * factor for f in fields(self)})
