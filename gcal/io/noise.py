"""Measurement noise standard deviations (``--noise``, docs/cli.md).

The keys, their defaults and units come from the measurement registry
(:func:`gcal.factors.registry.noise_keys`): a new measurement type brings its own.
"""
import math
from dataclasses import field, fields, make_dataclass, replace

from gcal.errors import GcalInputError
from gcal.factors.registry import noise_keys


MIN_SIGMA = 1e-12   # m or rad: below, whitening (1/σ) overflows squared residuals; no instrument is that good
MAX_SIGMA = 0.1     # m or rad: a σ of 10 cm or 6° is not a measurement any more


_KEYS = {k.name: k for k in noise_keys()}


class _NoiseMethods:
    """The behaviour of :class:`Noise`; its fields are the registry's noise keys."""

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise GcalInputError(f"noise {f.name!r} must be a positive number, got {value!r}")

    @classmethod
    def parse(cls, text: str | None) -> "Noise":
        """``"q=2e-6,position=1e-5"`` → :class:`Noise`; keys left out keep their defaults.

        Each value must lie in [:data:`MIN_SIGMA`, :data:`MAX_SIGMA`] (m or rad); a key given twice is refused.
        """
        noise = cls()
        if not text:
            return noise
        names = [f.name for f in fields(cls)]
        updates = {}
        for item in text.split(","):
            key, sep, value = item.partition("=")
            key = key.strip()
            if not sep or key not in names:
                shown = item.strip() if len(item.strip()) <= 40 else item.strip()[:37] + "..."
                raise GcalInputError(f"--noise: {shown!r} is not key=value with key one of {', '.join(names)}")
            if key in updates:
                raise GcalInputError(f"--noise: {key} is given twice")
            try:
                updates[key] = float(value)
            except ValueError:
                raise GcalInputError(f"--noise: {key} must be a number, got {value.strip()[:40]!r}") from None
        try:
            noise = replace(noise, **updates)      # positive and finite, or GcalInputError
        except GcalInputError as exc:
            raise GcalInputError(f"--noise: {exc}") from None
        for key, value in updates.items():
            if not (MIN_SIGMA <= value <= MAX_SIGMA):
                unit = _KEYS[key].unit
                raise GcalInputError(f"--noise: {key}={value!r} {unit} is not a plausible standard deviation "
                                     f"(expected {MIN_SIGMA:g} to {MAX_SIGMA:g} {unit})")
        return noise

    def scaled(self, factor: float) -> "Noise":
        return Noise(**{f.name: getattr(self, f.name) * factor for f in fields(self)})


Noise = make_dataclass(
    "Noise", [(k.name, float, field(default=k.default)) for k in noise_keys()], bases=(_NoiseMethods,), frozen=True,
    namespace={"__doc__": "One standard deviation per noise key, in metres or radians: "
                          + "; ".join(f"{k.name}: {k.meaning}, {k.unit} (default {k.default:g})"
                                      for k in noise_keys()) + ".",
               "__module__": __name__})
