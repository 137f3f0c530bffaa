"""How the public API (:mod:`gcal.api`) takes its arguments.

A robot as a :class:`Robot` or its file, a campaign as a :class:`Campaign`
or its CSV, noise as a :class:`Noise`, a dict or its ``--noise`` text, a method as a
:class:`MethodSpec` or its description (``"locked U1,S4"``).
"""
from gcal.io.campaign import Campaign, read_campaign
from collections.abc import Mapping
from dataclasses import fields
from numbers import Real
from gcal.io.reading_units import DEFAULT as DEFAULT_UNITS, ReadingUnits
from gcal.errors import GcalInputError
from gcal.factors import reflectors
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import Robot
from gcal.io.robot_file import load_robot


def load_campaign(path, n_legs: int = 6, units: ReadingUnits = DEFAULT_UNITS, rods_per_reading: int = 1) -> Campaign:
    """Read and check a campaign CSV (columns in docs/files.md) of a robot with ``n_legs`` legs.

    ``units``: the unit of its leg readings and encoder angles (:class:`gcal.io.reading_units.ReadingUnits`);
    ``rods_per_reading`` 2: a delta's campaign, one reading per carriage. Errors name the file, row and column.
    """
    return read_campaign(path, n_legs, units, rods_per_reading)


def as_robot(robot) -> Robot:
    """A :class:`Robot` as it is, else a robot file to load (None: the paper's Table 1 robot)."""
    return robot if isinstance(robot, Robot) else load_robot(robot)


def as_noise(noise) -> Noise:
    """A :class:`Noise` as it is, a dict ``{"q": 2e-6, "position": 1e-5}`` or its text ``"q=2e-6,position=1e-5"``
    (m, rad; keys left out keep their defaults; None: the defaults).

    The dict and the text are checked alike (known keys, plausible values); any other type is a ``TypeError``.
    """
    if isinstance(noise, Noise):
        return noise
    if noise is None or isinstance(noise, str):
        return Noise.parse(noise)
    if isinstance(noise, Mapping):
        keys = [f.name for f in fields(Noise)]
        for key, value in noise.items():
            if key not in keys:
                raise GcalInputError(f"noise: unknown key {key!r}; expected some of {', '.join(keys)}")
            if isinstance(value, bool) or not isinstance(value, Real):
                raise TypeError(f"noise: {key} must be a number (m or rad), got {type(value).__name__}")
        return Noise.parse(",".join(f"{key}={float(value)!r}" for key, value in noise.items()))
    raise TypeError(f"noise must be a Noise, a dict such as {{'q': 2e-6, 'position': 1e-5}} or a str such as "
                    f"'q=2e-6,position=1e-5', got {type(noise).__name__}")


def method_spec(method, n_legs: int = 6, architecture: str = "ups", placed: tuple[int, ...] = ()) -> MethodSpec:
    """A :class:`MethodSpec` from its description: ``"position"``, ``"locked U1,S4"``, ``"encoders 1.1,3.2"``,
    ``"reflectors 4"``.

    The inverse of :meth:`MethodSpec.describe`, for a robot of ``n_legs`` legs of type ``architecture``
    whose file places the reflectors ``placed`` (their count is the default of ``"reflectors"``); a
    :class:`MethodSpec` is returned as it is.
    """
    if isinstance(method, MethodSpec):
        return method
    if not isinstance(method, str):
        raise GcalInputError(f"method must be a str such as 'position' or 'locked U1,S4', or a MethodSpec, "
                             f"got {type(method).__name__}")
    name, _, options = method.strip().partition(" ")
    return MethodSpec.from_options(name, locked=options if name == "locked" else None,
                                   encoders=options if name == "encoders" else None, n_legs=n_legs,
                                   architecture=architecture,
                                   reflectors=options if name == "reflectors" and options else None, placed=placed)


def robot_method_spec(method, robot) -> MethodSpec:
    """:func:`method_spec` for ``robot``: its legs, their type, and the reflectors its file places."""
    return method_spec(method, robot.n_legs, robot.architecture, reflectors.placed(robot))
