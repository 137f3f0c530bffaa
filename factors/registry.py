"""The measurement registry: every measurement type gcal knows, one :class:`Measurement` per module.

Graph, campaign, noise, methods and simulation loop over :data:`REGISTRY`
instead of switching on a type by hand. Adding a type is one module in
``gcal.factors`` (its residual, factor and :class:`Measurement`) and one
line below. The order of :data:`REGISTRY` is the order of the residual
blocks of a configuration; :attr:`Measurement.column_rank` orders the CSV
columns and the noise keys.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import (ball_bar, distance, encoders, inclinometers, leg_length, locked_joint, pose, position, probe,
                          reflectors)
from gcal.factors.measurement import Measurement, NoiseKey

REGISTRY: tuple[Measurement, ...] = (
    leg_length.MEASUREMENT,       # "q": leg readings, on every configuration
    pose.MEASUREMENT,             # "pose": orientation with position, §4.1
    position.MEASUREMENT,         # "position": position alone, §4.2
    inclinometers.MEASUREMENT,    # "angle": two inclinometers, §4.3
    encoders.MEASUREMENT,         # "encoder": U-joint encoder angles, §4.5
    locked_joint.MEASUREMENT,     # "lock": lock sets of a passive joint, §4.4
    ball_bar.MEASUREMENT,         # "ballbar": telescopic ball bar between a base and a platform pivot
    probe.MEASUREMENT,            # "probe": a bed probe's trigger height above a bed plane
    reflectors.MEASUREMENT,       # "reflectors": several reflectors on the platform, each at an unknown place
    distance.MEASUREMENT,         # "distance": between the tool points of two configurations
)

BY_NAME: dict[str, Measurement] = {m.name: m for m in REGISTRY}


def by_column_rank() -> tuple[Measurement, ...]:
    """The registry in CSV column order (leg readings first)."""
    return tuple(sorted(REGISTRY, key=lambda m: m.column_rank))


def with_field() -> tuple[Measurement, ...]:
    """The types that keep their own columns in ``Campaign.measurements``, in CSV column order."""
    return tuple(m for m in by_column_rank() if m.field is not None)


def noise_keys() -> tuple[NoiseKey, ...]:
    """Every ``--noise`` key, in CSV column order of the types that introduce them."""
    return tuple(k for m in by_column_rank() for k in m.noise)


def methods() -> tuple[str, ...]:
    """Every method id, in the paper's section order (types not in the paper last, in registry order)."""
    found = {}
    for i, m in enumerate(REGISTRY):
        for method, section in m.methods:
            found.setdefault(method, (section or "9", i))
    return tuple(sorted(found, key=lambda method: found[method]))


def paper_sections() -> dict[str, str]:
    """``{method id: paper section}`` of the methods the paper describes."""
    return {method: section for m in REGISTRY for method, section in m.methods if section}


def serving(method: str) -> tuple[Measurement, ...]:
    """The types whose columns ``method`` measures, in registry order."""
    return tuple(m for m in REGISTRY if method in {x for x, _ in m.methods})


def residual_displays() -> dict[str, tuple[str, str, float]]:
    """``{residual summary name: (label, display units, scale)}``, e.g. ``"position": ("position", "µm", 1e6)``."""
    return {name: (label, units, scale) for m in REGISTRY for name, label, units, scale in m.displays()}


def present(campaign) -> tuple[Measurement, ...]:
    """The types (besides the leg readings) that ``campaign`` carries, in registry order."""
    return tuple(m for m in REGISTRY if m.methods and m.present(campaign))


def infer_method(campaign) -> str:
    """The methods a campaign's columns hold, e.g. ``"position"`` or ``"pose+position"``; ``""`` for legs only."""
    order = {method: i for i, method in enumerate(methods())}
    parts = [(order[m.methods[0][0]], m.describe(campaign)) for m in present(campaign)]
    return "+".join(text for _, text in sorted(parts))


def parameters():
    """Every extra unknown a measurement type declares, as ``(measurement, Parameter)``."""
    return tuple((m, p) for m in REGISTRY for p in m.parameters)


def nominal_values(robot) -> dict:
    """``{name: value}`` of every registered type's unknowns for ``robot`` (its own values, else nominal)."""
    values = {}
    for m in REGISTRY:
        values |= m.nominal_parameters(robot.base, robot.platform)
    return values | robot.measured


def geometry_vector(robot, layout):
    """``robot.vector(layout)`` with every measurement type's unknowns in place: the generic mechanism.

    A layout's measured unknowns take the robot's values, else the nominal
    value their type declares (:meth:`Measurement.nominal_parameters`).
    """
    return robot.vector(layout, nominal_values(robot))


def robot_file_keys() -> tuple[str, ...]:
    """The top-level robot-file keys measurement types declare, in registry order (``gamma``, ``encoder_offsets``)."""
    return tuple(key for m in REGISTRY for key in m.robot_keys)


def robot_tables() -> dict[str, Measurement]:
    """``{robot-file table: type}`` of the types that declare one (``[ballbar]``, …)."""
    return {m.robot_table: m for m in REGISTRY if m.robot_table}


def declared_names(n_legs: int) -> tuple[str, ...]:
    """Every unknown a measurement type can bring to the layout of a robot with ``n_legs`` legs."""
    points = np.zeros((n_legs, 3))
    return tuple(name for m in REGISTRY for name in m.nominal_parameters(points, points))


def check_layout(layout) -> None:
    """GcalInputError unless every unknown of ``layout.measured`` is one a measurement type declares."""
    declared = set(declared_names(layout.n_legs))
    unknown = [name for name in layout.measured if name not in declared]
    if unknown:
        raise GcalInputError(f"{unknown[0]!r} is no unknown that a measurement type declares for a robot of "
                             f"{layout.n_legs} legs")
