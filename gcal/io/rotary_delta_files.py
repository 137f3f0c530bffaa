"""The rotary delta's robot file (docs/files.md, "Rotary delta robot file").

:func:`rotary_delta_toml` writes a :class:`gcal.model.rotary_delta.RotaryDelta`,
:func:`read_rotary_delta_robot` reads one back with one-line errors naming the
file and key. Metres and radians, as every gcal file; the campaign of
Klipper's saved probe data is the linear delta's
(:func:`gcal.io.delta_files.delta_campaign_csv`) with crank angles in the
reading columns.
"""
import math

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.delta_files import CARRIAGES, check_keys, checked_array, read_toml, shared_fields, toml_string, toml_vector
from gcal.model.legs.leg_type import direction_from_file
from gcal.model.rotary_delta import RotaryDelta

ARCHITECTURE = "rotary_delta"
_TOP = {"name", "architecture", "print_radius", "bed", "probe", "crank", "klipper"}
_CRANK = {"name", "shoulder_point", "axis", "offset", "stroke", "radius", "rods"}
_ROD = {"crank_joint", "effector_joint", "length"}


def rotary_delta_toml(robot: RotaryDelta, comment: str = "") -> str:
    """The robot file of ``robot`` (docs/files.md), optionally headed by ``comment`` lines."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f"name = {toml_string(robot.name)}", f'architecture = "{ARCHITECTURE}"',
              f"print_radius = {robot.print_radius!r}", "",
              "[bed]", f"point = {toml_vector(robot.bed_point)}", f"normal = {toml_vector(robot.bed_normal)}", "",
              "[probe]", f"offset = {toml_vector(robot.probe_offset)}", ""]
    if robot.step_angles is not None:
        lines += ["[klipper]", f"step_angle = {toml_vector(robot.step_angles)}", ""]
    for c, name in enumerate(CARRIAGES):
        lines += ["[[crank]]", f'name = "{name}"', f"shoulder_point = {toml_vector(robot.shoulder_points[c])}",
                  f"axis = {toml_vector(robot.axes[c])}", f"offset = {float(robot.offsets[c])!r}",
                  f"stroke = {toml_vector(robot.strokes[c])}", f"radius = {float(robot.crank_radii[c])!r}", "rods = ["]
        for j in range(2):
            lines.append(f"  {{crank_joint = {toml_vector(robot.crank_joints[c, j])}, "
                         f"effector_joint = {toml_vector(robot.effector_joints[c, j])}, "
                         f"length = {float(robot.rod_lengths[c, j])!r}}},")
        lines += ["]", ""]
    return "\n".join(lines)


def read_rotary_delta_robot(path, where: str | None = None) -> RotaryDelta:
    """Read a rotary delta robot file. :class:`GcalInputError` naming the file and key for anything it cannot use."""
    where = where or str(path)
    return rotary_delta_from_dict(read_toml(path, where), where)


def is_rotary_delta_file(path) -> bool:
    """Whether a robot file says ``architecture = "rotary_delta"`` (False for anything that does not parse)."""
    try:
        return read_toml(path, str(path)).get("architecture") == ARCHITECTURE
    except GcalInputError:
        return False


def rotary_delta_from_dict(data: dict, where: str) -> RotaryDelta:
    """The :class:`RotaryDelta` of a parsed robot file."""
    shared, steps, cranks = shared_fields(data, where, ARCHITECTURE, _TOP, "crank", "step_angle", "a rotary delta")
    parts = [_crank(c, f"{where}: [[crank]] {i + 1}") for i, c in enumerate(cranks)]
    return RotaryDelta(**{key: np.stack([p[key] for p in parts]) for key in parts[0]}, step_angles=steps, **shared)


def _crank(c, where) -> dict:
    """One ``[[crank]]`` table as the :class:`RotaryDelta` fields of that crank."""
    if not isinstance(c, dict):
        raise GcalInputError(f"{where}: must be a table")
    check_keys(c, _CRANK, _CRANK - {"name"}, where)
    axis = checked_array(c["axis"], (3,), f"{where} axis", unit=True)
    try:
        direction_from_file(axis[None], "axis")
    except GcalInputError as exc:
        raise GcalInputError(f"{where} {str(exc).replace(' row 1', '')}") from None
    offset = checked_array([c["offset"]], (1,), f"{where} offset")[0]
    stroke = checked_array(c["stroke"], (2,), f"{where} stroke")
    if not stroke[0] < stroke[1] < stroke[0] + 2 * math.pi:
        raise GcalInputError(f"{where} stroke: must be [min, max] in rad with min < max < min + 2π, got {list(stroke)}")
    rods = c["rods"]
    if not isinstance(rods, list) or len(rods) != 2 or not all(isinstance(r, dict) for r in rods):
        raise GcalInputError(f"{where} rods: a crank carries two rods, each a table "
                             "{crank_joint, effector_joint, length}")
    cj, ej, length = [], [], []
    for j, r in enumerate(rods):
        w = f"{where} rod {j + 1}"
        check_keys(r, _ROD, _ROD, w)
        cj.append(checked_array(r["crank_joint"], (3,), f"{w} crank_joint"))
        ej.append(checked_array(r["effector_joint"], (3,), f"{w} effector_joint"))
        length.append(checked_array([r["length"]], (1,), f"{w} length", positive=True)[0])
    return {"shoulder_points": checked_array(c["shoulder_point"], (3,), f"{where} shoulder_point"), "axes": axis,
            "offsets": offset, "strokes": stroke,
            "crank_radii": checked_array([c["radius"]], (1,), f"{where} radius", positive=True)[0],
            "crank_joints": np.array(cj), "effector_joints": np.array(ej), "rod_lengths": np.array(length)}
