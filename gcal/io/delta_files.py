"""The linear delta's robot file and campaign (docs/files.md, "Delta robot file" and "Delta campaign").

:func:`delta_toml` writes a :class:`gcal.model.delta.LinearDelta`,
:func:`read_delta_robot` reads one back with one-line errors naming the file
and key, and :func:`delta_campaign_csv` writes the campaign of Klipper's
saved probe data. Metres and radians, as every gcal file.
"""
import math
import tomllib

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.paths import read_input
from gcal.model.delta import LinearDelta
from gcal.model.legs.pss import tilts_from_file

CARRIAGES = ("a", "b", "c")
MAX_FILE_BYTES = 1_000_000
MAX_COORDINATE = 100.0       # m
_TOP = {"name", "architecture", "print_radius", "bed", "probe", "carriage", "klipper",
        "measurement_frame", "target_frame"}    # the last two: a simulation's true frames, not read
_CARRIAGE = {"name", "rail_point", "rail_direction", "offset", "stroke", "rods"}
_ROD = {"carriage_joint", "effector_joint", "length"}
# The campaign's columns: the three readings, then one column group per measurement (docs/files.md).
CAMPAIGN_COLUMNS = ("config", "q1", "q2", "q3", "probe_z", "tool_z", "distance",
                    "distance_q1", "distance_q2", "distance_q3")


def toml_vector(v) -> str:
    """A TOML array of the floats of ``v``, each written exactly."""
    return "[" + ", ".join(repr(float(x)) for x in np.ravel(v)) + "]"


def delta_toml(robot: LinearDelta, comment: str = "") -> str:
    """The robot file of ``robot`` (docs/files.md), optionally headed by ``comment`` lines."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f"name = {toml_string(robot.name)}", 'architecture = "delta"', f"print_radius = {robot.print_radius!r}", "",
              "[bed]", f"point = {toml_vector(robot.bed_point)}", f"normal = {toml_vector(robot.bed_normal)}", "",
              "[probe]", f"offset = {toml_vector(robot.probe_offset)}", ""]
    if robot.step_distances is not None:
        lines += ["[klipper]", f"step_distance = {toml_vector(robot.step_distances)}", ""]
    for c, name in enumerate(CARRIAGES):
        lines += ["[[carriage]]", f'name = "{name}"', f"rail_point = {toml_vector(robot.rail_points[c])}",
                  f"rail_direction = {toml_vector(robot.rail_directions[c])}", f"offset = {float(robot.offsets[c])!r}",
                  f"stroke = {toml_vector(robot.strokes[c])}", "rods = ["]
        for j in range(2):
            lines.append(f"  {{carriage_joint = {toml_vector(robot.carriage_joints[c, j])}, "
                         f"effector_joint = {toml_vector(robot.effector_joints[c, j])}, "
                         f"length = {float(robot.rod_lengths[c, j])!r}}},")
        lines += ["]", ""]
    return "\n".join(lines)


def toml_string(s: str) -> str:
    """``s`` as a TOML basic string."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def read_delta_robot(path, where: str | None = None) -> LinearDelta:
    """Read a delta robot file. :class:`GcalInputError` naming the file and key for anything it cannot use."""
    where = where or str(path)
    return delta_from_dict(read_toml(path, where), where)


def read_toml(path, where: str) -> dict:
    """The parsed TOML of a robot file; one line naming the file when it is not UTF-8 TOML."""
    try:
        return tomllib.loads(read_input(path, where, MAX_FILE_BYTES).decode("utf-8"))
    except UnicodeDecodeError:
        raise GcalInputError(f"{where}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise GcalInputError(f"{where}: not valid TOML ({exc})") from None


def is_delta_file(path) -> bool:
    """Whether a robot file says ``architecture = "delta"`` (False for anything that does not parse)."""
    try:
        return tomllib.loads(read_input(path, str(path), MAX_FILE_BYTES).decode("utf-8")).get("architecture") == "delta"
    except (GcalInputError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def delta_from_dict(data: dict, where: str) -> LinearDelta:
    """The :class:`LinearDelta` of a parsed robot file."""
    shared, steps, carriages = shared_fields(data, where, "delta", _TOP, "carriage", "step_distance", "a delta")
    parts = [_carriage(c, f"{where}: [[carriage]] {i + 1}") for i, c in enumerate(carriages)]
    return LinearDelta(
        rail_points=np.stack([p[0] for p in parts]), rail_directions=np.stack([p[1] for p in parts]),
        offsets=np.array([p[2] for p in parts]), strokes=np.stack([p[3] for p in parts]),
        carriage_joints=np.stack([p[4] for p in parts]), effector_joints=np.stack([p[5] for p in parts]),
        rod_lengths=np.stack([p[6] for p in parts]), step_distances=steps, **shared)


def shared_fields(data: dict, where: str, architecture: str, allowed: set, actuator: str, step_key: str,
                  what: str) -> tuple[dict, np.ndarray | None, list]:
    """What every delta robot file holds, checked: ``{name, bed_point, bed_normal, probe_offset, print_radius}``,
    the ``[klipper]`` ``step_key`` array (None without it) and the three ``[[actuator]]`` tables."""
    check_keys(data, allowed, {"architecture", "print_radius", "bed", actuator}, where)
    if data["architecture"] != architecture:
        raise GcalInputError(f"{where}: 'architecture' must be \"{architecture}\" here, "
                             f"got {str(data['architecture'])[:40]!r}")
    name = data.get("name", architecture)
    if not isinstance(name, str) or len(name) > 200 or any(ord(ch) < 32 for ch in name):
        raise GcalInputError(f"{where}: 'name' must be one line of text of at most 200 characters")
    bed = table_of(data, "bed", where)
    check_keys(bed, {"point", "normal"}, {"point", "normal"}, f"{where}: [bed]")
    probe = table_of(data, "probe", where) if "probe" in data else {"offset": [0.0, 0.0, 0.0]}
    check_keys(probe, {"offset"}, {"offset"}, f"{where}: [probe]")
    steps = None
    if "klipper" in data:
        k = table_of(data, "klipper", where)
        check_keys(k, {step_key}, {step_key}, f"{where}: [klipper]")
        steps = checked_array(k[step_key], (3,), f"{where}: [klipper] {step_key}", positive=True)
    normal = checked_array(bed["normal"], (3,), f"{where}: [bed] normal", unit=True)
    if normal[2] < 0.5 ** 0.5:
        raise GcalInputError(f"{where}: [bed] normal: must point up, within 45° of +z, got {list(normal)}")
    tables = data[actuator]
    if not isinstance(tables, list) or len(tables) != 3:
        raise GcalInputError(f"{where}: {what} has three [[{actuator}]] tables (a, b, c), got "
                             f"{len(tables) if isinstance(tables, list) else 'one'}")
    radius = data["print_radius"]
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not 0 < radius <= MAX_COORDINATE:
        raise GcalInputError(f"{where}: 'print_radius' must be a positive length in m, got {str(radius)[:40]!r}")
    shared = {"name": name, "bed_point": checked_array(bed["point"], (3,), f"{where}: [bed] point"),
              "bed_normal": normal, "probe_offset": checked_array(probe["offset"], (3,), f"{where}: [probe] offset"),
              "print_radius": float(radius)}
    return shared, steps, tables


def _carriage(c, where):
    if not isinstance(c, dict):
        raise GcalInputError(f"{where}: must be a table")
    check_keys(c, _CARRIAGE, _CARRIAGE - {"name", "offset"}, where)
    point = checked_array(c["rail_point"], (3,), f"{where} rail_point")
    direction = checked_array(c["rail_direction"], (3,), f"{where} rail_direction", unit=True)
    try:
        tilts_from_file(direction[None], "rail_direction")
    except GcalInputError as exc:
        raise GcalInputError(f"{where} {str(exc).replace(' row 1', '')}") from None
    offset = checked_array([c.get("offset", 0.0)], (1,), f"{where} offset")[0]
    stroke = checked_array(c["stroke"], (2,), f"{where} stroke")
    if not stroke[0] < stroke[1]:
        raise GcalInputError(f"{where} stroke: must be [min, max] with min < max, got {list(stroke)}")
    rods = c["rods"]
    if not isinstance(rods, list) or len(rods) != 2 or not all(isinstance(r, dict) for r in rods):
        raise GcalInputError(f"{where} rods: a carriage carries two rods, each a table "
                             "{carriage_joint, effector_joint, length}")
    cj, ej, length = [], [], []
    for j, r in enumerate(rods):
        w = f"{where} rod {j + 1}"
        check_keys(r, _ROD, _ROD, w)
        cj.append(checked_array(r["carriage_joint"], (3,), f"{w} carriage_joint"))
        ej.append(checked_array(r["effector_joint"], (3,), f"{w} effector_joint"))
        length.append(checked_array([r["length"]], (1,), f"{w} length", positive=True)[0])
    return point, direction, offset, stroke, np.array(cj), np.array(ej), np.array(length)


def table_of(data, key, where):
    """``data[key]``, which must be a TOML table."""
    if not isinstance(data[key], dict):
        raise GcalInputError(f"{where}: '{key}' must be a table [{key}]")
    return data[key]


def check_keys(table, allowed, required, where):
    """One line naming a missing key of ``required`` or a key outside ``allowed``."""
    missing = sorted(required - set(table))
    if missing:
        raise GcalInputError(f"{where}: missing key {', '.join(repr(k) for k in missing)}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise GcalInputError(f"{where}: unknown key {', '.join(repr(k) for k in unknown)} "
                             f"(expected {', '.join(sorted(allowed))})")


def checked_array(value, shape, where, positive=False, unit=False) -> np.ndarray:
    """``value`` as finite floats of ``shape`` (m, at most :data:`MAX_COORDINATE`), optionally positive or a unit vector."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GcalInputError(f"{where}: must be numbers, shape {shape}") from None
    if a.shape != shape or any(isinstance(x, bool) for x in np.ravel(np.array(value, dtype=object))):
        raise GcalInputError(f"{where}: must be numbers, shape {shape}, got {str(value)[:60]}")
    if not np.all(np.isfinite(a)) or np.max(np.abs(a)) > MAX_COORDINATE:
        raise GcalInputError(f"{where}: must be finite and at most {MAX_COORDINATE:g} m, got {str(value)[:60]}")
    if positive and not np.all(a > 0):
        raise GcalInputError(f"{where}: must be positive, got {str(value)[:60]}")
    if unit:
        norm = float(np.linalg.norm(a))
        if not abs(norm - 1.0) <= 1e-6:
            raise GcalInputError(f"{where}: must be a unit vector, got norm {norm:.6g}")
        a = a / norm
    return a


def delta_campaign_csv(printer, step_distances) -> str:
    """The campaign of a Klipper printer's saved probe data: one row per height, manual height and distance.

    ``q1 q2 q3``: metres of carriage travel from each endstop (steps × step
    distance, ``step_distances`` in m). A probed height goes to ``probe_z``,
    a height measured by hand at the nozzle to ``tool_z``, a distance (m)
    between two configurations to ``distance`` with the second one's readings
    in ``distance_q1 … distance_q3``.
    """
    data = printer.probe
    steps = np.asarray(step_distances, dtype=float)
    rows = []
    for label, heights, stable, column in (("height", data.heights, data.height_stable, "probe_z"),
                                           ("manual_height", data.manual, data.manual_stable, "tool_z")):
        for i, (h, s) in enumerate(zip(heights, stable)):
            rows.append({"config": f"{label}{i}", **_q(s * steps), column: h * 1e-3})
    for i, (d, s1, s2) in enumerate(zip(data.distances, *data.distance_stable)):
        second = {f"distance_{k}": v for k, v in _q(s2 * steps).items()}
        rows.append({"config": f"distance{i}", **_q(s1 * steps), "distance": d * 1e-3, **second})
    lines = [",".join(CAMPAIGN_COLUMNS)]
    for r in rows:
        lines.append(",".join(_cell(r.get(c)) for c in CAMPAIGN_COLUMNS))
    return "\n".join(lines) + "\n"


def _q(q) -> dict:
    return {f"q{k + 1}": float(v) for k, v in enumerate(q)}


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    if not math.isfinite(v):
        raise ValueError("a campaign cell must be finite")
    return repr(float(v))
