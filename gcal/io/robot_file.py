"""The robot file (docs/files.md): reading, validating and writing a :class:`gcal.model.robot.Robot` as TOML.

The file holds the leg type's keys (:mod:`gcal.model.legs`) and, for the
unknowns measurement types declare (:mod:`gcal.factors.registry`), the
top-level keys (``gamma``, ``encoder_offsets``) and tables (``[ballbar]``, …)
each type reads and writes itself. A type's values are written only when they
differ from the values a file without them gets, so a calibration that did not
measure them writes none of them and reading the file back gives the same robot.
"""
import math
import tomllib
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import registry
from gcal.io.delta_files import delta_toml, is_delta_file, read_delta_robot
from gcal.io.files import atomic_write_text, read_input
from gcal.io.rotary_delta_files import is_rotary_delta_file, read_rotary_delta_robot, rotary_delta_toml
from gcal.model.file_values import list_text, matrix, rows_text, short, vector
from gcal.model.legs import leg_type
from gcal.model.parameters import MIN_LEGS, MAX_LEGS
from gcal.model.robot import TABLE_1, Robot
from gcal.text import check_printable

MAX_COORDINATE = 100.0   # m: no robot a lab calibrates is larger; a bigger value is a typo or garbage
MAX_NAME = 200           # characters of a robot name (shown in titles)
MAX_FILE_BYTES = 1_000_000   # a robot file is a few hundred bytes
_FRAME_TOLERANCE = 1e-6  # sine of the angle between the frame-defining joints
_REQUIRED = ("base", "platform", "offsets")    # and the leg type's range key and per-leg keys
_OPTIONAL = ("name", "architecture")           # and the measurement types' keys
_IGNORED = ("measurement_frame", "target_frame")   # a simulation's true frames, beside its true robot


def _check_frame(points: np.ndarray, attr: str, letter: str) -> None:
    """Joints 1, 2 and n (the last) define the frame: they must be distinct and not collinear."""
    n = len(points)
    p1, p2, pn = points[0], points[1], points[-1]
    a, b = p2 - p1, pn - p1
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9 or np.linalg.norm(np.cross(a, b)) < _FRAME_TOLERANCE * na * nb:
        raise GcalInputError(f"{attr!r}: {letter}1, {letter}2 and {letter}{n} are collinear or coincide, so they "
                             f"define no frame (the x axis is along 1→2, the z axis normal to 1, 2, {n})")


def robot_toml(robot: Robot) -> str:
    """The robot file of ``robot``: the geometry, the leg type's keys, then each measurement type's own.

    A measurement type's single numbers (``gamma``) follow the leg range, its
    per-leg rows (``encoder_offsets``) the leg type's keys, and its tables come last.
    """
    legs, n = robot.leg_type, robot.n_legs
    own = [line for m in registry.REGISTRY for line in m.robot_keys_toml(robot.measured, n)]
    lines = [f"name = {_toml_string(robot.name)}"]
    if robot.architecture != "ups":
        lines.append(f'architecture = "{robot.architecture}"')
    lines += [f"base = {rows_text(robot.base)}", f"platform = {rows_text(robot.platform)}",
              f"offsets = {list_text(robot.offsets)}",
              f"{legs.range_key} = [{robot.leg_length[0]!r}, {robot.leg_length[1]!r}]"]
    lines += [line for line in own if not line.split(" = ", 1)[1].startswith("[")]
    if robot.architecture != "ups":
        lines += [f"{key} = {rows_text(v) if v.shape[1] > 1 else list_text(v[:, 0])}"
                  for key, v in legs.to_file(robot.leg_parameters).items()]
    lines += [line for line in own if line.split(" = ", 1)[1].startswith("[")]
    tables = [m.robot_table_toml(robot.measured) for m in registry.robot_tables().values()]
    return "\n".join(lines + [t for t in tables if t]) + "\n"


def _toml_string(s: str) -> str:
    """A TOML basic string: backslash, quote and control characters escaped."""
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif (ord(ch) < 0x20 and ch != "\t") or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def load_robot(path: str | Path | None) -> Robot:
    """Read a robot TOML file (docs/files.md); ``None`` gives :data:`TABLE_1`.

    Raises :class:`GcalInputError` naming the file, key, row, column and
    value of anything wrong. A UTF-8 byte-order mark is accepted.
    """
    if path is None:
        return TABLE_1
    path = Path(path)
    where = f"robot file {path}"
    raw = read_input(path, where, MAX_FILE_BYTES)
    try:
        text = raw.decode("utf-8-sig")    # a byte-order mark from an editor is harmless
    except UnicodeDecodeError as exc:
        raise GcalInputError(f"{where}: not a UTF-8 text file (byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GcalInputError(f"{where}: not valid TOML ({exc})") from None
    try:
        legs = leg_type(data.get("architecture", "ups"))
    except GcalInputError as exc:
        raise GcalInputError(f"{where}: 'architecture': {exc}") from None
    required = _REQUIRED + (legs.range_key,) + tuple(key for key, _ in legs.file_keys)
    missing = [k for k in required if k not in data]
    if missing:
        raise GcalInputError(f"{where}: missing key {', '.join(repr(k) for k in missing)}"
                             + (f" (architecture {legs.name!r})" if legs.name != "ups" else ""))
    tables, optional = registry.robot_tables(), _OPTIONAL + registry.robot_file_keys()   # declared by the types
    unknown = sorted(set(data) - set(required) - set(optional) - set(_IGNORED) - set(tables))
    if unknown:
        raise GcalInputError(f"{where}: unknown key {', '.join(repr(k) for k in unknown)} "
                             f"(expected {', '.join(required + optional + tuple(tables))})")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME:
        raise GcalInputError(f"{where}: 'name' must be a non-empty string of at most {MAX_NAME} characters, "
                             f"got {short(name)}")
    check_printable(name, f"{where}: 'name'")
    try:
        robot = _robot_of(data, name, legs)
        validate_robot(robot)
        return robot
    except GcalInputError as exc:
        raise GcalInputError(f"{where}: {exc}") from None


def _robot_of(data: dict, name: str, legs) -> Robot:
    """The :class:`Robot` of a parsed robot file whose keys are known to be there."""
    n = _leg_count(data["base"])
    per_leg = f" (one per leg: 'base' has {n} rows)"
    values = {key: (matrix(data[key], key, n, "xyz", per_leg) if width == 3
                    else vector(data[key], key, n, per_leg)[:, None]) for key, width in legs.file_keys}
    geometry = dict(base=matrix(data["base"], "base", n, "xyz"),
                    platform=matrix(data["platform"], "platform", n, "xyz", per_leg),
                    offsets=vector(data["offsets"], "offsets", n, per_leg),
                    leg_length=vector(data[legs.range_key], legs.range_key, 2))
    measured = {}
    for m in registry.REGISTRY:      # each measurement type reads its own keys and table
        measured |= m.read_robot_keys(data, n)
        if m.robot_table in data:
            measured |= m.read_robot_table(data[m.robot_table], f"table [{m.robot_table}]")
    return Robot(
        name=name,
        **geometry,
        measured=measured,
        architecture=legs.name,
        leg_parameters=legs.from_file(values) if legs.file_keys else None,
    )


def validate_robot(robot: Robot) -> None:
    """What a robot file must satisfy beyond its shapes (raises :class:`GcalInputError`).

    Every coordinate and offset within ±:data:`MAX_COORDINATE`, the leg range
    inside it, the leg type's parameters valid, and joints 1, 2, n of the base
    and of the platform spanning a frame (the measurement types check their own
    values as they read them).
    """
    for attr, columns in (("base", "xyz"), ("platform", "xyz"), ("offsets", None)):
        value = getattr(robot, attr)
        big = np.argwhere(np.abs(value) > MAX_COORDINATE)
        if big.size:
            i = big[0]
            where = f"row {i[0] + 1}, column {i[1] + 1} ({columns[i[1]]})" if columns else f"entry {i[0] + 1}"
            raise GcalInputError(f"{attr!r} {where} is {float(value[tuple(i)])!r} m; no robot is that large "
                                 f"(at most ±{MAX_COORDINATE:g} m)")
    key = robot.leg_type.range_key
    if max(abs(x) for x in robot.leg_length) > MAX_COORDINATE:
        raise GcalInputError(f"{key!r} {list(robot.leg_length)!r} is larger than any robot "
                             f"(at most ±{MAX_COORDINATE:g})")
    if robot.leg_type.angular and robot.leg_length[1] - robot.leg_length[0] >= 2 * math.pi:
        raise GcalInputError(f"{key!r} {list(robot.leg_length)!r} spans a full turn or more; give the crank "
                             "angles it reaches, less than 2π rad apart")
    problem = robot.leg_type.check(robot.leg_parameters)
    if problem:
        raise GcalInputError(problem)
    _check_frame(robot.base, "base", "A")
    _check_frame(robot.platform, "platform", "B")


def _leg_count(base) -> int:
    """The number of legs: the rows of ``base`` (one U-joint per leg), from 6 to :data:`MAX_LEGS`."""
    if not isinstance(base, list) or not MIN_LEGS <= len(base) <= MAX_LEGS:
        raise GcalInputError(f"'base' must be a list of at least {MIN_LEGS} rows of 3 numbers (one U-joint per leg, "
                             f"at most {MAX_LEGS}), got {short(base)}")
    return len(base)


def save_robot(robot: Robot, path: str | Path) -> None:
    """Write ``robot`` as TOML, atomically (no half-written file on failure)."""
    atomic_write_text(path, robot_toml(robot), flag="robot file")


# Robot files of every kind for the commands: a delta robot file (architecture = "delta", gcal.io.delta_files)
# or a rotary delta robot file (architecture = "rotary_delta", gcal.io.rotary_delta_files) is read as its seam,
# six pss or rss legs, so that identify, simulate, calibrate and montecarlo treat it as any robot; a robot
# written back for it is a file of the same kind again (LinearDelta.with_seam, RotaryDelta.with_seam). Its
# campaigns give one reading per carriage or crank, q1 q2 q3 (docs/files.md, "Delta campaign").

def paired_rods_file(path: str | Path | None):
    """The :class:`~gcal.model.delta.LinearDelta` or :class:`~gcal.model.rotary_delta.RotaryDelta` of a delta
    robot file, or None for any other robot file (and for None)."""
    if path is None:
        return None
    if is_delta_file(path):
        return read_delta_robot(path, f"robot file {path}")
    if is_rotary_delta_file(path):
        return read_rotary_delta_robot(path, f"robot file {path}")
    return None


def load_robot_file(path: str | Path | None) -> Robot:
    """The robot of a robot file (None: the paper's Table 1 robot); a delta robot file gives its seam."""
    delta = paired_rods_file(path)
    return load_robot(path) if delta is None else delta.robot()


def rods_per_reading(path: str | Path | None) -> int:
    """How many legs one campaign reading drives for the robot of this file: 2 for a delta, else 1."""
    return 2 if path is not None and (is_delta_file(path) or is_rotary_delta_file(path)) else 1


def robot_file_text(robot: Robot, source: str | Path | None, comment: str = "") -> str:
    """``robot`` as a file of the same kind as ``source``, the robot file it came from.

    A delta's seam is written as a delta robot file on ``source``'s carriages, a rotary delta's as a rotary
    delta robot file on its shoulders; any other robot as its own robot file (:func:`robot_toml`).
    """
    delta = paired_rods_file(source)
    if delta is None:
        return robot_toml(robot)
    written = delta.with_seam(robot, name=robot.name)
    return (delta_toml(written, comment) if is_delta_file(source) else rotary_delta_toml(written, comment))
