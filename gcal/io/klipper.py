"""A delta printer's Klipper configuration: its geometry, steppers and saved probe data (docs/klipper.md).

:func:`read_klipper_printer` reads ``printer.cfg`` (with its includes and
SAVE_CONFIG block, :mod:`gcal.io.klipper_config`) and checks every value it
uses the way Klipper would, with one-line errors naming the file, line,
section and key. Lengths stay in Klipper's millimetres and angles in degrees;
the robot file and campaign writers convert to metres and radians.
"""
import math
import re
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.klipper_config import PrinterConfigFile, Setting, read_printer_config
from gcal.model.klipper_delta import DEFAULT_ANGLES, TOWERS, KlipperDelta, Unreachable
from gcal.model.klipper_rotary import DEFAULT_ANGLES as ROTARY_ANGLES
from gcal.model.klipper_rotary import KlipperRotaryDelta

KINEMATICS = ("delta", "rotary_delta")
MAX_LENGTH = 1e5                         # mm: no printer is 100 m tall; a larger number is a typo
MAX_STEPS = 1e12                         # steps since an endstop
MAX_SAVED = 999                          # Klipper reads height0 … height998 and so on
_REQUIRED = object()
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


@dataclass(frozen=True)
class ProbeData:
    """The SAVE_CONFIG block's probe data: heights (mm) and stable positions (steps since each endstop)."""

    heights: np.ndarray             # (n,) height%d: the nozzle's height above the bed when the probe triggered
    height_stable: np.ndarray       # (n, 3) height%d_pos
    manual: np.ndarray              # (m,) manual_height%d: nozzle heights measured by hand
    manual_stable: np.ndarray       # (m, 3) manual_height%d_pos
    distances: np.ndarray           # (k,) distance%d, mm
    distance_stable: tuple          # ((k, 3), (k, 3)) distance%d_pos1, distance%d_pos2


@dataclass(frozen=True)
class KlipperPrinter:
    """What gcal takes from a delta printer's configuration."""

    path: str
    kinematics: str                   # "delta" or "rotary_delta"
    delta: KlipperDelta | None        # the linear delta's reduced model (None for a rotary delta)
    rotary: KlipperRotaryDelta | None  # the rotary delta's keys (None for a linear delta)
    print_radius: float               # mm, the printable disc (default delta_radius)
    minimum_z_position: float         # mm
    calibrate_radius: float | None    # [delta_calibrate] radius, mm (None without the section)
    probe_offset: tuple               # (x, y) mm of the probe from the nozzle, [probe] or [bltouch]
    probe: ProbeData
    warnings: tuple                   # one line each: SAVE_CONFIG conflicts, ignored entries


class _Values:
    """Typed options of one configuration, each error one line naming the file, line, section and key."""

    def __init__(self, config: PrinterConfigFile):
        self.config = config

    def text(self, section, key, default=_REQUIRED, why=""):
        s = self.config.get(section, key)
        if s is None:
            if default is _REQUIRED:
                raise GcalInputError(f"{self.config.path}: [{section}] {key}: missing{why}")
            return None if default is None else Setting(str(default), self.config.path, 0)
        return s

    def number(self, section, key, default=_REQUIRED, above=None, at_least=None, at_most=None, why=""):
        s = self.text(section, key, default, why)
        if s is None:
            return None
        value = self._float(s, section, key)
        need = None
        if above is not None and not value > above[0]:
            need = f"above {above[1]}"
        elif at_least is not None and not value >= at_least[0]:
            need = f"at least {at_least[1]}"
        elif at_most is not None and not value <= at_most[0]:
            need = f"at most {at_most[1]}"
        elif abs(value) > MAX_LENGTH:
            need = f"at most {MAX_LENGTH:g} in size"
        if need:
            raise GcalInputError(f"{self._at(s)}: [{section}] {key}: must be {need}, got {s.value[:40]!r}")
        return value

    def integer(self, section, key, default=_REQUIRED, at_least=1):
        s = self.text(section, key, default)
        if not re.fullmatch(r"[+-]?\d{1,9}", s.value.strip()) or int(s.value) < at_least:
            raise GcalInputError(f"{self._at(s)}: [{section}] {key}: must be an integer of at least {at_least}, "
                                 f"got {s.value[:40]!r}")
        return int(s.value)

    def stable(self, section, key):
        """A stable position: three step counts separated by commas."""
        s = self.text(section, key, why=" (each saved height or distance has its stable positions)")
        parts = [p.strip() for p in s.value.split(",")]
        if len(parts) != 3 or not all(_NUMBER.match(p) for p in parts):
            raise GcalInputError(f"{self._at(s)}: [{section}] {key}: a stable position is three step counts "
                                 f"'a,b,c', got {s.value[:60]!r}")
        steps = [float(p) for p in parts]
        if max(abs(v) for v in steps) > MAX_STEPS:
            raise GcalInputError(f"{self._at(s)}: [{section}] {key}: step counts beyond {MAX_STEPS:g}, "
                                 f"got {s.value[:60]!r}")
        return steps

    def gear_ratio(self, section) -> float:
        s = self.config.get(section, "gear_ratio")
        if s is None:
            return 1.0
        ratio = 1.0
        for pair in s.value.split(","):
            parts = [p.strip() for p in pair.split(":")]
            if len(parts) != 2 or not all(_NUMBER.match(p) for p in parts) or float(parts[1]) <= 0 \
                    or float(parts[0]) <= 0:
                raise GcalInputError(f"{self._at(s)}: [{section}] gear_ratio: expected pairs of positive "
                                     f"teeth counts 'a:b, c:d', got {s.value[:60]!r}")
            ratio *= float(parts[0]) / float(parts[1])
        return ratio

    def _float(self, s: Setting, section, key) -> float:
        if not _NUMBER.match(s.value.strip()):
            raise GcalInputError(f"{self._at(s)}: [{section}] {key}: must be a number, got {s.value[:40]!r}")
        return float(s.value)

    def _at(self, s: Setting) -> str:
        return s.where if s.line else self.config.path


def read_klipper_printer(path) -> KlipperPrinter:
    """The delta printer of a Klipper ``printer.cfg``. :class:`GcalInputError` (one line) if it cannot be read."""
    config = read_printer_config(path)
    v = _Values(config)
    if not config.has("printer"):
        raise GcalInputError(f"{config.path}: no [printer] section; a Klipper printer.cfg has one")
    kin = v.text("printer", "kinematics")
    if kin.value.strip() not in KINEMATICS:
        raise GcalInputError(f"{kin.where}: [printer] kinematics: {kin.value.strip()[:40]!r} is not a delta "
                             f"printer; gcal imports kinematics {' and '.join(KINEMATICS)}")
    kinematics = kin.value.strip()
    for t in TOWERS:
        if not config.has(f"stepper_{t}"):
            raise GcalInputError(f"{config.path}: no [stepper_{t}] section; a delta has steppers a, b and c")
    warnings = list(config.warnings)
    delta = _linear(v) if kinematics == "delta" else None
    rotary = _rotary(v) if kinematics == "rotary_delta" else None
    endstops = delta.endstops if delta else rotary.endstops
    radius = delta.radius if delta else rotary.shoulder_radius
    print_radius = v.number("printer", "print_radius", radius, above=(0.0, "0"))
    min_z = v.number("printer", "minimum_z_position", 0.0, at_most=(min(endstops), "the lowest position_endstop"))
    calibrate_radius = None
    if config.has("delta_calibrate"):
        calibrate_radius = v.number("delta_calibrate", "radius", above=(0.0, "0"),
                                    why=" (the radius of the probed disc; Klipper requires it)")
    probe_section = next((s for s in ("probe", "bltouch") if config.has(s)), None)
    offset = (0.0, 0.0) if probe_section is None else tuple(
        v.number(probe_section, k, 0.0) for k in ("x_offset", "y_offset"))
    probe = _probe_data(v, warnings)
    return KlipperPrinter(path=config.path, kinematics=kinematics, delta=delta, rotary=rotary,
                          print_radius=print_radius, minimum_z_position=min_z, calibrate_radius=calibrate_radius,
                          probe_offset=offset, probe=probe, warnings=tuple(warnings))


def _steppers(v: _Values, defaults_angles, length_keys):
    """Per tower: angle, position_endstop and the lengths ``length_keys`` (stepper_a's are the defaults)."""
    angles, endstops, lengths = [], [], {k: [] for k in length_keys}
    for i, t in enumerate(TOWERS):
        sec = f"stepper_{t}"
        angles.append(v.number(sec, "angle", defaults_angles[i]))
        first = i == 0
        endstops.append(v.number(sec, "position_endstop", _REQUIRED if first else endstops[0],
                                 why=" (stepper_a's is required; b and c default to it)"))
        for key in length_keys:
            lengths[key].append(v.number(sec, key, _REQUIRED if first else lengths[key][0], above=(0.0, "0"),
                                         why=" (stepper_a's is required; b and c default to it)"))
    return tuple(angles), tuple(endstops), {k: tuple(x) for k, x in lengths.items()}


def _steps_per_rotation(v: _Values, sec: str) -> float:
    micro = v.integer(sec, "microsteps")
    full = v.integer(sec, "full_steps_per_rotation", 200)
    if full % 4:
        s = v.config.get(sec, "full_steps_per_rotation")
        raise GcalInputError(f"{s.where}: [{sec}] full_steps_per_rotation: must be a multiple of 4, got {full}")
    return full * micro * v.gear_ratio(sec)


def _linear(v: _Values) -> KlipperDelta:
    radius = v.number("printer", "delta_radius", above=(0.0, "0"), why=" (Klipper requires it for a delta)")
    angles, endstops, lengths = _steppers(v, DEFAULT_ANGLES, ("arm_length",))
    for i, t in enumerate(TOWERS):
        if not lengths["arm_length"][i] > radius:
            s = v.text(f"stepper_{t}", "arm_length", lengths["arm_length"][0])
            raise GcalInputError(f"{v._at(s)}: [stepper_{t}] arm_length: must be above delta_radius {radius:g}, "
                                 f"got {lengths['arm_length'][i]:g}")
    steps = []
    for t in TOWERS:
        sec = f"stepper_{t}"
        distance = v.number(sec, "rotation_distance", above=(0.0, "0"),
                            why=" (the carriage travel per motor turn, mm)")
        steps.append(distance / _steps_per_rotation(v, sec))
    try:
        return KlipperDelta(radius, angles, lengths["arm_length"], endstops, tuple(steps))
    except Unreachable as exc:
        raise GcalInputError(f"{v.config.path}: [stepper_a|b|c] angle: {exc}") from None


def _rotary(v: _Values) -> KlipperRotaryDelta:
    shoulder_radius = v.number("printer", "shoulder_radius", above=(0.0, "0"),
                               why=" (Klipper requires it for a rotary delta)")
    shoulder_height = v.number("printer", "shoulder_height", above=(0.0, "0"),
                               why=" (Klipper requires it for a rotary delta)")
    angles, endstops, lengths = _steppers(v, ROTARY_ANGLES, ("upper_arm_length", "lower_arm_length"))
    steps = []
    for t in TOWERS:
        sec = f"stepper_{t}"
        rd = v.config.get(sec, "rotation_distance")
        if rd is not None:
            raise GcalInputError(f"{rd.where}: [{sec}] rotation_distance: a rotary delta's arms are set by "
                                 "gear_ratio; rotation_distance may not be given")
        v.text(sec, "gear_ratio", why=" (a rotary delta's arms require it)")
        steps.append(2 * math.pi / _steps_per_rotation(v, sec))
    model = KlipperRotaryDelta(shoulder_radius, shoulder_height, angles, lengths["upper_arm_length"],
                               lengths["lower_arm_length"], endstops, tuple(steps))
    try:
        model.abs_endstops()
    except Unreachable:
        raise GcalInputError(f"{v.config.path}: [stepper_a|b|c] position_endstop: the arms cannot put the nozzle "
                             f"at the bed's centre at the endstop heights {', '.join(f'{e:g}' for e in endstops)} mm "
                             "(below the shoulders, within reach of upper_arm_length and lower_arm_length)") from None
    return model


def _probe_data(v: _Values, warnings: list) -> ProbeData:
    sec = "delta_calibrate"

    def series(prefix, suffixes):
        values, stables = [], [[] for _ in suffixes]
        for i in range(MAX_SAVED):
            value = v.number(sec, f"{prefix}{i}", None) if v.config.has(sec) else None
            if value is None:
                later = [k for k in v.config.sections.get(sec, {}) if re.fullmatch(rf"{prefix}(\d+)", k)
                         and int(k[len(prefix):]) > i]
                if later:
                    warnings.append(f"{v.config.path}: [{sec}] {', '.join(sorted(later))[:80]} ignored: Klipper "
                                    f"stops at the first missing index, {prefix}{i}")
                break
            values.append(value)
            for stable, suffix in zip(stables, suffixes):
                stable.append(v.stable(sec, f"{prefix}{i}{suffix}"))
        return np.array(values, dtype=float), [np.array(s, dtype=float).reshape(-1, 3) for s in stables]

    heights, (h_pos,) = series("height", ("_pos",))
    manual, (m_pos,) = series("manual_height", ("_pos",))
    distances, (d1, d2) = series("distance", ("_pos1", "_pos2"))
    bad = np.flatnonzero(distances <= 0)
    if len(bad):
        s = v.config.get(sec, f"distance{bad[0]}")
        raise GcalInputError(f"{s.where}: [{sec}] distance{bad[0]}: a distance must be positive, got {s.value!r}")
    return ProbeData(heights, h_pos, manual, m_pos, distances, (d1, d2))
