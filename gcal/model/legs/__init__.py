"""The leg types a robot's legs can be: one module each, listed in :data:`LEG_TYPES`.

A type declares its per-leg parameters, the base-side point ``A_i(s)`` and rod length ``ℓ_i(s)`` of its
closure with their Jacobians, the closed-form reading at a pose (with its branch), and its passive
joints (:class:`gcal.model.legs.leg_type.LegType`). Adding a type is one module here and one entry below.
"""
from gcal.errors import GcalInputError
from gcal.model.legs.leg_type import Joint, LegParam, LegType
from gcal.model.legs.pss import PSS
from gcal.model.legs.pus import PUS
from gcal.model.legs.rss import RSS
from gcal.model.legs.rus import RUS
from gcal.model.legs.ups import UPS

__all__ = ["LEG_TYPES", "Joint", "LegParam", "LegType", "leg_type"]

LEG_TYPES: dict[str, LegType] = {t.name: t for t in (UPS, PUS, RUS, PSS, RSS)}


def leg_type(name: str) -> LegType:
    """The registered type ``name``; :class:`GcalInputError` naming the known ones otherwise."""
    try:
        return LEG_TYPES[name]
    except (KeyError, TypeError):
        raise GcalInputError(f"unknown architecture {name!r}; expected one of {', '.join(LEG_TYPES)}") from None
