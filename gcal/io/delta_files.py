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


def _vec(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.ravel(v)) + "]"


def delta_toml(robot: LinearDelta, comment: str = "") -> str:
    """The robot file of ``robot`` (docs/files.md), optionally headed by ``comment`` lines."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f"name = {_string(robot.name)}", 'architecture = "delta"', f"print_radius = {robot.print_radius!r}", "",
              "[bed]", f"point = {_vec(robot.bed_point)}", f"normal = {_vec(robot.bed_normal)}", "",
              "[probe]", f"offset = {_vec(robot.probe_offset)}", ""]
    if robot.step_distances is not None:
        lines += ["[klipper]", f"step_distance = {_vec(robot.step_distances)}", ""]
    for c, name in enumerate(CARRIAGES):
        lines += ["[[carriage]]", f'name = "{name}"', f"rail_point = {_vec(robot.rail_points[c])}",
                  f"rail_direction = {_vec(robot.rail_directions[c])}", f"offset = {float(robot.offsets[c])!r}",
                  f"stroke = {_vec(robot.strokes[c])}", "rods = ["]
        for j in range(2):
            lines.append(f"  {{carriage_joint = {_vec(robot.carriage_joints[c, j])}, "
                         f"effector_joint = {_vec(robot.effector_joints[c, j])}, "
                         f"length = {float(robot.rod_lengths[c, j])!r}}},")
        lines += ["]", ""]
    return "\n".join(lines)


def _string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def read_delta_robot(path, where: str | None = None) -> LinearDelta:
    """Read a delta robot file. :class:`GcalInputError` naming the file and key for anything it cannot use."""
    where = where or str(path)
    try:
        data = tomllib.loads(read_input(path, where, MAX_FILE_BYTES).decode("utf-8"))
    except UnicodeDecodeError:
        raise GcalInputError(f"{where}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise GcalInputError(f"{where}: not valid TOML ({exc})") from None
    return delta_from_dict(data, where)


def is_delta_file(path) -> bool:
    """Whether a robot file says ``architecture = "delta"`` (False for anything that does not parse)."""
    try:
        return tomllib.loads(read_input(path, str(path), MAX_FILE_BYTES).decode("utf-8")).get("architecture") == "delta"
    except (GcalInputError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def delta_from_dict(data: dict, where: str) -> LinearDelta:
    """The :class:`LinearDelta` of a parsed robot file."""
    _keys(data, _TOP, {"architecture", "print_radius", "bed", "carriage"}, where)
    if data["architecture"] != "delta":
        raise GcalInputError(f"{where}: 'architecture' must be \"delta\" here, got {str(data['architecture'])[:40]!r}")
    name = data.get("name", "delta")
    if not isinstance(name, str) or len(name) > 200 or any(ord(ch) < 32 for ch in name):
        raise GcalInputError(f"{where}: 'name' must be one line of text of at most 200 characters")
    bed = _table(data, "bed", where)
    _keys(bed, {"point", "normal"}, {"point", "normal"}, f"{where}: [bed]")
    probe = _table(data, "probe", where) if "probe" in data else {"offset": [0.0, 0.0, 0.0]}
    _keys(probe, {"offset"}, {"offset"}, f"{where}: [probe]")
    steps = None
    if "klipper" in data:
        k = _table(data, "klipper", where)
        _keys(k, {"step_distance"}, {"step_distance"}, f"{where}: [klipper]")
        steps = _array(k["step_distance"], (3,), f"{where}: [klipper] step_distance", positive=True)
    normal = _array(bed["normal"], (3,), f"{where}: [bed] normal", unit=True)
    if normal[2] < 0.5 ** 0.5:
        raise GcalInputError(f"{where}: [bed] normal: must point up, within 45° of +z, got {list(normal)}")
    carriages = data["carriage"]
    if not isinstance(carriages, list) or len(carriages) != 3:
        raise GcalInputError(f"{where}: a delta has three [[carriage]] tables (a, b, c), got "
                             f"{len(carriages) if isinstance(carriages, list) else 'one'}")
    parts = [_carriage(c, f"{where}: [[carriage]] {i + 1}") for i, c in enumerate(carriages)]
    radius = data["print_radius"]
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not 0 < radius <= MAX_COORDINATE:
        raise GcalInputError(f"{where}: 'print_radius' must be a positive length in m, got {str(radius)[:40]!r}")
    return LinearDelta(
        name=name, rail_points=np.stack([p[0] for p in parts]), rail_directions=np.stack([p[1] for p in parts]),
        offsets=np.array([p[2] for p in parts]), strokes=np.stack([p[3] for p in parts]),
        carriage_joints=np.stack([p[4] for p in parts]), effector_joints=np.stack([p[5] for p in parts]),
        rod_lengths=np.stack([p[6] for p in parts]), bed_point=_array(bed["point"], (3,), f"{where}: [bed] point"),
        bed_normal=normal,
        probe_offset=_array(probe["offset"], (3,), f"{where}: [probe] offset"), print_radius=float(radius),
        step_distances=steps)


def _carriage(c, where):
    if not isinstance(c, dict):
        raise GcalInputError(f"{where}: must be a table")
    _keys(c, _CARRIAGE, _CARRIAGE - {"name", "offset"}, where)
    point = _array(c["rail_point"], (3,), f"{where} rail_point")
    direction = _array(c["rail_direction"], (3,), f"{where} rail_direction", unit=True)
    try:
        tilts_from_file(direction[None], "rail_direction")
    except GcalInputError as exc:
        raise GcalInputError(f"{where} {str(exc).replace(' row 1', '')}") from None
    offset = _array([c.get("offset", 0.0)], (1,), f"{where} offset")[0]
    stroke = _array(c["stroke"], (2,), f"{where} stroke")
    if not stroke[0] < stroke[1]:
        raise GcalInputError(f"{where} stroke: must be [min, max] with min < max, got {list(stroke)}")
    rods = c["rods"]
    if not isinstance(rods, list) or len(rods) != 2 or not all(isinstance(r, dict) for r in rods):
        raise GcalInputError(f"{where} rods: a carriage carries two rods, each a table "
                             "{carriage_joint, effector_joint, length}")
    cj, ej, length = [], [], []
    for j, r in enumerate(rods):
        w = f"{where} rod {j + 1}"
        _keys(r, _ROD, _ROD, w)
        cj.append(_array(r["carriage_joint"], (3,), f"{w} carriage_joint"))
        ej.append(_array(r["effector_joint"], (3,), f"{w} effector_joint"))
        length.append(_array([r["length"]], (1,), f"{w} length", positive=True)[0])
    return point, direction, offset, stroke, np.array(cj), np.array(ej), np.array(length)


def _table(data, key, where):
    if not isinstance(data[key], dict):
        raise GcalInputError(f"{where}: '{key}' must be a table [{key}]")
    return data[key]


def _keys(table, allowed, required, where):
    missing = sorted(required - set(table))
    if missing:
        raise GcalInputError(f"{where}: missing key {', '.join(repr(k) for k in missing)}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise GcalInputError(f"{where}: unknown key {', '.join(repr(k) for k in unknown)} "
                             f"(expected {', '.join(sorted(allowed))})")


def _array(value, shape, where, positive=False, unit=False) -> np.ndarray:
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
