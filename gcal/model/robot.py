"""The robot description (docs/model.md): its legs of a registered type, and its TOML file (docs/files.md).

A :class:`Robot` holds the nominal or calibrated geometry. The built-in
:data:`TABLE_1` is the robot of the paper's Table 1.
"""
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors.registry import REGISTRY
from gcal.io.files import atomic_write_text, read_input
from gcal.model.parameters import Layout, MAX_LEGS, MIN_LEGS, parse_offset
from gcal.text import check_printable
from gcal.model.legs import leg_type


MAX_COORDINATE = 100.0   # m: no robot a lab calibrates is larger; a bigger value is a typo or garbage
MIN_GAMMA = 0.01         # rad: closer to 0 or π the two inclinometer axes coincide
DEFAULT_GAMMA = math.pi / 2   # rad: the inclinometer axes of a file that gives no gamma are at right angles
MAX_NAME = 200           # characters of a robot name (shown in titles)
MAX_FILE_BYTES = 1_000_000   # a robot file is a few hundred bytes
_FRAME_TOLERANCE = 1e-6  # sine of the angle between the frame-defining joints


def _check_frame(points: np.ndarray, attr: str, letter: str) -> None:
    """Joints 1, 2 and n (the last) define the frame: they must be distinct and not collinear."""
    n = len(points)
    p1, p2, pn = points[0], points[1], points[-1]
    a, b = p2 - p1, pn - p1
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9 or np.linalg.norm(np.cross(a, b)) < _FRAME_TOLERANCE * na * nb:
        raise GcalInputError(f"{attr!r}: {letter}1, {letter}2 and {letter}{n} are collinear or coincide, so they "
                             f"define no frame (the x axis is along 1→2, the z axis normal to 1, 2, {n})")


@dataclass(frozen=True)
class Robot:
    """Geometry of a Stewart-Gough robot with ``n ≥ 6`` legs (``n`` = rows of ``base``). Metres and radians."""

    name: str                    # free text, shown in reports and plot titles
    base: np.ndarray             # (n, 3) U-joint centres A_i in F_-1
    platform: np.ndarray         # (n, 3) S-joint centres B_i in F_E
    offsets: np.ndarray          # (n,) offsets qoff_i of the readings: s_i = q_i + qoff_i
    leg_length: tuple[float, float]  # reachable [min, max] of s_i: the leg length l_i of a ups leg, the
    # carriage position of a pus, the crank angle of a rus (the file's 'leg_length' or 'stroke')
    gamma: float = DEFAULT_GAMMA   # angle between the two inclinometer axes
    encoder_offsets: np.ndarray | None = None
    # (n, 2) zero offsets of θ1, θ2 of each U-joint encoder (None: 0, the value unless calibrated)
    measured: dict = field(default_factory=dict)
    # {name: value} of the unknowns measurement types declare (a ball bar's pivots), from their robot-file
    # tables; a name left out takes the type's nominal value (Measurement.nominal_parameters)
    architecture: str = "ups"    # the legs' type (gcal.model.legs)
    leg_parameters: np.ndarray | None = None   # (n, k) the leg type's own parameters (LegType.extra order)

    def __post_init__(self):
        n = np.shape(self.base)[0] if np.ndim(self.base) == 2 else -1
        if not MIN_LEGS <= n <= MAX_LEGS:
            raise GcalInputError(f"robot 'base' must have shape (n, 3) with {MIN_LEGS} <= n <= {MAX_LEGS} "
                                 f"(one row per leg), got {np.shape(self.base)}")
        k = len(leg_type(self.architecture).extra)
        if self.encoder_offsets is None:
            object.__setattr__(self, "encoder_offsets", np.zeros((n, 2)))
        if self.leg_parameters is None:
            if k:
                raise GcalInputError(f"a robot of architecture {self.architecture!r} needs its leg parameters")
            object.__setattr__(self, "leg_parameters", np.zeros((n, 0)))
        for attr, shape in (("base", (n, 3)), ("platform", (n, 3)), ("offsets", (n,)),
                            ("encoder_offsets", (n, 2)), ("leg_parameters", (n, k))):
            value = np.array(getattr(self, attr), dtype=float)
            if value.shape != shape:
                raise GcalInputError(f"robot {attr!r} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise GcalInputError(f"robot {attr!r} contains a non-finite value")
            value.setflags(write=False)
            object.__setattr__(self, attr, value)
        lo_hi = tuple(float(x) for x in np.ravel(self.leg_length))
        key, low = self.leg_type.range_key, (0 if self.architecture == "ups" else -math.inf)
        if len(lo_hi) != 2 or not all(math.isfinite(x) for x in lo_hi) or not (low < lo_hi[0] < lo_hi[1]):
            raise GcalInputError(f"robot {key!r} must be [min, max] with {'0 < ' if low == 0 else ''}min < max, "
                                 f"got {np.ravel(self.leg_length).tolist()!r}")
        object.__setattr__(self, "leg_length", lo_hi)
        if not math.isfinite(self.gamma):
            raise GcalInputError("robot 'gamma' must be finite")
        object.__setattr__(self, "measured", {str(k): float(v) for k, v in dict(self.measured).items()})

    def measured_values(self) -> dict:
        """``{name: value}`` of every registered measurement type's unknowns: the robot's own, else nominal."""
        values = {}
        for m in REGISTRY:
            values |= m.nominal_parameters(self.base, self.platform)
        return values | self.measured

    @property
    def leg_type(self):
        """The :class:`gcal.model.legs.LegType` of every leg."""
        return leg_type(self.architecture)

    @property
    def n_legs(self) -> int:
        """Number of legs ``n`` (6 for the paper's robot)."""
        return self.base.shape[0]

    def layout(self, **options) -> Layout:
        """A :class:`Layout` for this robot's legs; ``options`` are its other fields (``gamma=True``, …)."""
        return Layout(n_legs=self.n_legs, architecture=self.architecture, **options)

    def vector(self, layout: Layout) -> np.ndarray:
        """Parameter vector in ``layout.names`` order (instrument and target frame charts at 0)."""
        self._check_layout(layout)
        g = np.zeros(layout.size)
        n = self.n_legs
        g[:3 * n], g[3 * n:6 * n], g[6 * n:7 * n] = self.base.ravel(), self.platform.ravel(), self.offsets
        g[7 * n:layout.geometry_size] = self.leg_parameters.T.ravel()
        if layout.gamma:
            g[layout.gamma_index] = self.gamma
        for name in layout.encoder_offsets:
            leg, angle = parse_offset(name)
            g[layout.index(name)] = self.encoder_offsets[leg - 1, angle - 1]
        if layout.measured:
            values = self.measured_values()
            for name in layout.measured:
                g[layout.index(name)] = values[name]
        return g

    def _check_layout(self, layout: Layout) -> None:
        if layout.n_legs != self.n_legs:
            raise GcalInputError(f"the parameter layout is for {layout.n_legs} legs, robot {self.name!r} "
                                 f"has {self.n_legs}")
        if layout.architecture != self.architecture:
            raise GcalInputError(f"the parameter layout is for {layout.architecture!r} legs, robot {self.name!r} "
                                 f"has {self.architecture!r} legs")

    def with_vector(self, layout: Layout, g: np.ndarray, name: str | None = None) -> "Robot":
        """A copy with the parameters of ``layout`` taken from ``g``."""
        self._check_layout(layout)
        g = np.asarray(g, dtype=float)
        enc = np.array(self.encoder_offsets)
        for pname in layout.encoder_offsets:
            leg, angle = parse_offset(pname)
            enc[leg - 1, angle - 1] = g[layout.index(pname)]
        return replace(
            self,
            name=self.name if name is None else name,
            base=layout.base_points(g).copy(),
            platform=layout.platform_points(g).copy(),
            offsets=layout.offsets(g).copy(),
            leg_parameters=layout.leg_parameters(g).copy(),
            gamma=float(g[layout.gamma_index]) if layout.gamma else self.gamma,
            encoder_offsets=enc,
            measured=self.measured | {p: float(g[layout.index(p)]) for p in layout.measured},
        )

    def to_toml(self) -> str:
        """The robot file. The parameters of one measurement type (``gamma``, ``encoder_offsets``, a ball bar's
        pivots) are written only when they differ from the values a file without them gets (π/2, zeros, none):
        a calibration that did not measure them writes none of them, and reading the file back gives the same
        robot."""
        def rows(a):
            return "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in a) + "]"
        lines = [
            f"name = {_toml_string(self.name)}",
            f"base = {rows(self.base)}",
            f"platform = {rows(self.platform)}",
            "offsets = [" + ", ".join(repr(float(x)) for x in self.offsets) + "]",
            f"{self.leg_type.range_key} = [{self.leg_length[0]!r}, {self.leg_length[1]!r}]",
        ]
        if self.gamma != DEFAULT_GAMMA:
            lines.append(f"gamma = {self.gamma!r}")
        if self.architecture != "ups":
            lines.insert(1, f'architecture = "{self.architecture}"')
            lines += [f"{key} = {rows(v) if v.shape[1] > 1 else '[' + ', '.join(repr(float(x)) for x in v[:, 0]) + ']'}"
                      for key, v in self.leg_type.to_file(self.leg_parameters).items()]
        if np.any(self.encoder_offsets != 0):
            lines.append(f"encoder_offsets = {rows(self.encoder_offsets)}")
        tables = [m.robot_table_toml(self.measured) for m in REGISTRY if m.robot_table]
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


TABLE_1 = Robot(
    name="paper-table-1",
    base=np.array([[0, 0, 0], [0.8426, 0, 0], [0.9382, 0.1654, 0],
                   [0.5168, 0.8952, 0], [0.3258, 0.8952, 0], [-0.0955, 0.1654, 0]]),
    platform=np.array([[0, 0, 0], [0.1042, 0, 0], [0.3340, 0.3980, 0],
                       [0.2819, 0.4883, 0], [-0.1777, 0.4883, 0], [-0.2298, 0.3980, 0]]),
    offsets=np.full(6, 0.85),
    leg_length=(0.86, 1.20),
)

_REQUIRED = ("base", "platform", "offsets")    # and the leg type's range key and per-leg keys
_OPTIONAL = ("name", "architecture", "gamma", "encoder_offsets")
_IGNORED = ("measurement_frame", "target_frame")   # a simulation's true frames, beside its true robot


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
    tables = {m.robot_table: m for m in REGISTRY if m.robot_table}    # declared by measurement types
    unknown = sorted(set(data) - set(required) - set(_OPTIONAL) - set(_IGNORED) - set(tables))
    if unknown:
        raise GcalInputError(f"{where}: unknown key {', '.join(repr(k) for k in unknown)} "
                             f"(expected {', '.join(required + _OPTIONAL + tuple(tables))})")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME:
        raise GcalInputError(f"{where}: 'name' must be a non-empty string of at most {MAX_NAME} characters, "
                             f"got {_short(name)}")
    check_printable(name, f"{where}: 'name'")
    try:
        robot = _robot_of(data, name, legs, tables)
        validate_robot(robot)
        return robot
    except GcalInputError as exc:
        raise GcalInputError(f"{where}: {exc}") from None


def _robot_of(data: dict, name: str, legs, tables: dict) -> Robot:
    """The :class:`Robot` of a parsed robot file whose keys are known to be there."""
    n = _leg_count(data["base"])
    per_leg = f" (one per leg: 'base' has {n} rows)"
    values = {key: (_matrix(data[key], key, n, "xyz", per_leg) if width == 3
                    else _vector(data[key], key, n, per_leg)[:, None]) for key, width in legs.file_keys}
    return Robot(
        name=name,
        base=_matrix(data["base"], "base", n, "xyz"),
        platform=_matrix(data["platform"], "platform", n, "xyz", per_leg),
        offsets=_vector(data["offsets"], "offsets", n, per_leg),
        leg_length=_vector(data[legs.range_key], legs.range_key, 2),
        gamma=_number(data.get("gamma", DEFAULT_GAMMA), "gamma"),
        encoder_offsets=(_matrix(data["encoder_offsets"], "encoder_offsets", n, ("θ1", "θ2"), per_leg)
                         if "encoder_offsets" in data else None),
        measured={k: v for t, m in tables.items() if t in data
                  for k, v in m.read_robot_table(data[t], f"table [{t}]").items()},
        architecture=legs.name,
        leg_parameters=legs.from_file(values) if legs.file_keys else None,
    )


def validate_robot(robot: Robot) -> None:
    """What a robot file must satisfy beyond its shapes (raises :class:`GcalInputError`).

    Every coordinate and offset within ±:data:`MAX_COORDINATE`, the leg range
    inside it, ``gamma`` at least :data:`MIN_GAMMA` from 0 and π (the two
    inclinometer axes would coincide), and joints 1, 2, n of the base and of
    the platform spanning a frame.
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
    if np.any(np.abs(robot.encoder_offsets) > math.pi):
        raise GcalInputError("'encoder_offsets' must be angles within ±π rad")
    if not (MIN_GAMMA <= robot.gamma <= math.pi - MIN_GAMMA):
        raise GcalInputError(f"'gamma' (angle between the two inclinometer axes) must be in (0, π), at least "
                             f"{MIN_GAMMA:g} rad from either end; got {robot.gamma!r}")
    _check_frame(robot.base, "base", "A")
    _check_frame(robot.platform, "platform", "B")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(value, key: str, where: str = "") -> float:
    """One finite TOML number (an integer or a float; not a string, not a boolean)."""
    at = f" {where}" if where else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GcalInputError(f"{key!r}{at} must be a number, got {_short(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise GcalInputError(f"{key!r}{at} is too large: {_short(value)}") from None
    if not math.isfinite(x):
        raise GcalInputError(f"{key!r} contains a non-finite value:{at} is {_short(value)}")
    return x


def _leg_count(base) -> int:
    """The number of legs: the rows of ``base`` (one U-joint per leg), from 6 to :data:`MAX_LEGS`."""
    if not isinstance(base, list) or not MIN_LEGS <= len(base) <= MAX_LEGS:
        raise GcalInputError(f"'base' must be a list of at least {MIN_LEGS} rows of 3 numbers (one U-joint per leg, "
                             f"at most {MAX_LEGS}), got {_short(base)}")
    return len(base)


def _vector(value, key: str, n: int, hint: str = "") -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise GcalInputError(f"{key!r} must be a list of {n} numbers{hint}, got {_short(value)}")
    return np.array([_number(x, key, f"entry {j + 1}") for j, x in enumerate(value)])


def _matrix(value, key: str, rows: int, columns, hint: str = "") -> np.ndarray:
    if not isinstance(value, list) or len(value) != rows:
        raise GcalInputError(f"{key!r} must be a list of {rows} rows of {len(columns)} numbers{hint}, "
                             f"got {_short(value)}")
    out = np.empty((rows, len(columns)))
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != len(columns):
            raise GcalInputError(f"{key!r} row {i + 1} must be {len(columns)} numbers, got {_short(row)}")
        for j, x in enumerate(row):
            out[i, j] = _number(x, key, f"row {i + 1}, column {j + 1} ({columns[j]})")
    return out


def save_robot(robot: Robot, path: str | Path) -> None:
    """Write ``robot`` as TOML, atomically (no half-written file on failure)."""
    atomic_write_text(path, robot.to_toml(), flag="robot file")
