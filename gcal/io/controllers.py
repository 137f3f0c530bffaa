"""A calibrated robot in the form a motion controller reads.

Two formats:

- ``linuxcnc``: HAL ``setp`` lines for LinuxCNC's ``genhexkins`` kinematics,
  with the INI values of the home (``[TRAJ] HOME``) and of each joint
  (``HOME_OFFSET``, ``HOME``, ``MIN_LIMIT``, ``MAX_LIMIT``) as ``#ini`` lines
  to paste into the machine's INI file.
- ``json``: a flat, versioned file for any other controller.

How gcal's model maps onto ``genhexkins`` (read from its source,
``src/emc/kinematics/genhexkins.c``, and LinuxCNC's own ``hexapod-sim``
sample configuration):

- ``genhexkins.base.N.*`` are the base joint centres in the world frame and
  ``genhexkins.platform.N.*`` the platform joint centres in the platform
  frame; joint N is gcal's leg N + 1. gcal's ``A_i`` are in ``F_-1`` and its
  ``B_i`` in ``F_E``, so the LinuxCNC world frame is ``F_-1`` and its platform
  frame is ``F_E``: the controlled point X Y Z is the origin of ``F_E``.
- The inverse kinematics returns the strut length ``‖t + R·platform_N − base_N‖`` as
  the joint position (``platform.N`` carried into the world minus ``base.N``), with
  ``R = Rz(C)·Ry(B)·Rx(A)`` (A B C in degrees). gcal's
  leg length is ``l_i = q_i + qoff_i``; so the joint position is ``l_i`` and
  the sensor reading ``q_i`` is the joint position less ``qoff_i``. LinuxCNC
  takes that constant where it fixes the joint's zero: ``HOME_OFFSET`` of
  ``[JOINT_N]`` is the joint position assigned at the home switch. With
  readings counted from the home switch (``q_i = 0`` there),
  ``HOME_OFFSET = qoff_i``; the sample configuration likewise sets
  ``HOME_OFFSET`` to the strut length at its home pose.
- ``leg_length`` ``[min, max]`` bounds every strut length, so it is the
  joints' ``MIN_LIMIT`` and ``MAX_LIMIT``. ``HOME`` of ``[JOINT_N]``, where
  the joint goes after its switch, must lie inside them: it is the strut
  length at gcal's home pose, and ``[TRAJ] HOME`` is that pose, so the
  forward kinematics starts from the pose the joints are at.
"""
import hashlib
import json
import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import gcal
from gcal.errors import GcalInputError
from gcal.model.robot import Robot
from gcal.text import one_line

FORMATS = ("linuxcnc", "json")
UNITS = {"mm": 1e3, "m": 1.0}     # machine unit -> factor from metres
JSON_FORMAT = "gcal-robot-export"
JSON_FORMAT_VERSION = 1
GENHEXKINS_LEGS = 6


def rotation_from_abc(a: float, b: float, c: float) -> np.ndarray:
    """``R = Rz(c)·Ry(b)·Rx(a)``, angles in degrees: the rotation of a genhexkins pose, ``(3, 3)``."""
    a, b, c = np.radians([a, b, c])
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def abc_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """The angles ``(a, b, c)`` in degrees with ``R = Rz(c)·Ry(b)·Rx(a)``, ``b`` in [−90°, 90°]."""
    R = np.asarray(R, dtype=float)
    b = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    a = math.atan2(R[2, 1], R[2, 2])
    c = math.atan2(R[1, 0], R[0, 0])
    return math.degrees(a), math.degrees(b), math.degrees(c)


def genhexkins_pose(world_R_ee: np.ndarray, world_t_ee: np.ndarray, units: str = "mm") -> tuple[float, ...]:
    """A gcal pose ``^-1T_E`` as the LinuxCNC coordinates ``(X, Y, Z, A, B, C)`` (machine units, degrees)."""
    scale = _scale(units)
    a, b, c = abc_from_rotation(world_R_ee)
    x, y, z = (float(v) * scale for v in np.asarray(world_t_ee, dtype=float))
    return x, y, z, a, b, c


def _scale(units: str) -> float:
    if units not in UNITS:
        raise GcalInputError(f"--units must be one of {', '.join(UNITS)}, got {units!r}")
    return UNITS[units]


def short_number(x: float) -> str:
    """Shortest text that reads back as the same double."""
    return repr(float(x))


def source_of(path: str | Path | None) -> dict | None:
    """``{"file": name, "sha256": hex}`` of the robot file an export came from (None for none)."""
    if path is None:
        return None
    path = Path(path)
    return {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def linuxcnc_home(robot: Robot, units: str = "mm", where: str | None = None):
    """``(joint positions (L,), pose (X, Y, Z, A, B, C))`` of the home: gcal's home pose and its strut lengths.

    The home pose is :func:`gcal.model.kinematics.home_pose` (platform centroid above
    the base centroid, level, the mean leg mid-stroke); the joint positions are
    the strut lengths there, in machine units. Raises :class:`GcalInputError`
    when a strut at that pose lies outside ``leg_length`` (``where``: the
    robot file, for the message).
    """
    from gcal.model.kinematics import home_pose, leg_lengths
    scale = _scale(units)
    R, t = home_pose(robot)
    joints = leg_lengths(R[None], t[None], robot)[0] * scale
    lo, hi = (v * scale for v in robot.leg_length)
    outside = np.flatnonzero((joints < lo) | (joints > hi))
    if outside.size:
        i = int(outside[0])
        where = where or f"robot {robot.name!r}"
        raise GcalInputError(f"{where}: at the home pose leg {i + 1} is {joints[i]:.6g} {units} long, "
                             f"outside leg_length [{lo:g}, {hi:g}] {units}; LinuxCNC needs a home inside the limits")
    return joints, genhexkins_pose(R, t, units)


def _ini_lines(robot: Robot, units: str, where: str | None = None) -> list[str]:
    """The ``#ini`` lines of :func:`linuxcnc_hal`: ``[TRAJ] HOME`` and per joint its home offset, home and limits."""
    scale = _scale(units)
    lo, hi = (v * scale for v in robot.leg_length)
    home_joints, home = linuxcnc_home(robot, units, where)
    switch = np.asarray(robot.offsets, dtype=float) * scale
    lines = []
    outside = [i for i in range(robot.n_legs) if not lo <= switch[i] <= hi]
    if outside:
        lines += [f"# Note: the home switch of joint {', '.join(map(str, outside))} lies outside the joint limits "
                  "(a switch beyond the soft limits;", "# LinuxCNC accepts it because the joint then moves to its "
                  "home, inside the limits)."]
    lines += ["# --- INI values (lines starting with #ini) ---",
              "#ini [TRAJ]", "#ini HOME = " + " ".join(short_number(v + 0.0) for v in home)]
    for i in range(robot.n_legs):
        lines += [f"#ini [JOINT_{i}]",
                  f"#ini HOME_OFFSET = {short_number(switch[i])}",
                  f"#ini HOME = {short_number(home_joints[i])}",
                  f"#ini MIN_LIMIT = {short_number(lo)}",
                  f"#ini MAX_LIMIT = {short_number(hi)}"]
    return lines


def linuxcnc_hal(robot: Robot, units: str = "mm", source: dict | None = None) -> str:
    """HAL text for ``genhexkins``, with the INI values of the joints and the home as ``#ini`` comment lines.

    ``units``: the machine's linear unit, ``mm`` or ``m`` (``[TRAJ]LINEAR_UNITS``).
    ``source``: :func:`source_of` the robot file, named in the header.
    Raises :class:`GcalInputError` for a robot that is not a hexapod, or one
    whose home pose has a strut outside ``leg_length``.
    """
    scale = _scale(units)
    n = robot.n_legs
    if robot.architecture != "ups":
        raise GcalInputError(f"genhexkins drives struts of variable length between fixed joints; robot {robot.name!r} "
                             f"has {robot.architecture!r} legs ({robot.leg_type.title})")
    if n != GENHEXKINS_LEGS:
        raise GcalInputError(f"genhexkins drives exactly {GENHEXKINS_LEGS} struts; robot {one_line(robot.name)!r} has {n} legs "
                             "(--format json writes any number of legs)")
    # Text in a HAL comment must stay on its line: a line break would start a live HAL line.
    name = one_line(robot.name)
    from_file = f"{one_line(source['file'])} (sha256 {source['sha256']})" if source else f"robot {name!r}"
    where = f"robot file {source['file']}" if source else None
    ini = _ini_lines(robot, units, where)   # a robot LinuxCNC cannot home is refused before anything is written
    lines = [
        f"# LinuxCNC genhexkins geometry of {name}, exported by gcal {gcal.__version__} on "
        f"{datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"# from {from_file}; lengths in {units}.",
        "#",
        "# Load after the kinematics module (loadrt genhexkins, or loadrt [KINS]KINEMATICS).",
        "# Frames: genhexkins.base.N are gcal's A_(N+1) in the world frame F_-1, genhexkins.platform.N",
        "# are B_(N+1) in the end-effector frame F_E. The LinuxCNC world frame is therefore F_-1 and",
        "# X Y Z is the position of the F_E origin in F_-1; A B C (degrees) give its orientation as",
        "# R = Rz(C)*Ry(B)*Rx(A). This holds with genhexkins.spindle-offset and tool-offset at 0",
        "# (both shift the z of every joint).",
        "#",
        "# Joint positions: genhexkins makes joint N the strut length |X + R*platform.N - base.N|. gcal's leg",
        "# equation is l_i = q_i + qoff_i (q_i the leg sensor reading), so the offset qoff_i is the strut",
        "# length where the reading is zero. The lines starting with #ini are INI values: paste them, without",
        "# the leading #ini, into the machine's INI file. They assume the readings are counted from the home",
        "# switches (q_i = 0 there): the switch of joint N is then at the strut length qoff, which the home",
        "# offset of [JOINT_N] assigns. If the readings at your switches are not zero, add them to the home",
        "# offsets. After the switch, each joint moves to its home: the strut length at gcal's home pose",
        "# (platform above the base centre, level, the mean strut mid-stroke), which [TRAJ] gives as X Y Z A B C.",
        "# The joint limits are the robot file's leg_length, which bounds every strut.",
        "# gcal models no screw-lead correction, so it is switched off.",
        "",
        "setp genhexkins.screw-lead 0",
        "",
    ]
    for i in range(n):
        lines.append(f"# joint {i} = gcal leg {i + 1}")
        for point, label in ((robot.base[i], "base"), (robot.platform[i], "platform")):
            for axis, v in zip("xyz", point):
                lines.append(f"setp genhexkins.{label}.{i}.{axis} {short_number(v * scale)}")
        lines.append("")
    lines += ini
    lines += ["# --- end of INI values ---", ""]
    return "\n".join(lines)


FRAMES = {
    "base": "F_-1, the frame the measurements are taken in; base[i] is the centre of the base joint of leg i+1",
    "platform": "F_E, the end-effector frame carried by the platform; platform[i] is the centre of the platform "
                "joint of leg i+1",
    "pose": "a controller pose is (R, t) of F_E in F_-1: a point p of F_E is at R*p + t in F_-1",
}


def robot_json(robot: Robot, units: str = "mm", source: dict | None = None) -> dict:
    """The ``json`` export as a dict (see ``docs/files.md`` for every key)."""
    scale = _scale(units)
    if robot.architecture != "ups":
        raise GcalInputError(f"the json export describes legs of variable length (leg_equation); robot {robot.name!r} "
                             f"has {robot.architecture!r} legs, which it cannot write")
    return {
        "format": JSON_FORMAT,
        "format_version": JSON_FORMAT_VERSION,
        "generator": f"gcal {gcal.__version__}",
        "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "source": source,
        "robot": robot.name,
        "units": units,
        "frames": FRAMES,
        "leg_equation": "leg_length[i] = |base[i] - (R*platform[i] + t)| = q[i] + offsets[i], "
                        "q[i] the reading of the sensor of leg i+1",
        "n_joints": robot.n_legs,
        "joints": [{"leg": i + 1, "base": [float(v) * scale for v in robot.base[i]],
                    "platform": [float(v) * scale for v in robot.platform[i]]}
                   for i in range(robot.n_legs)],
        "offsets": [float(v) * scale for v in robot.offsets],
        "leg_length": [float(v) * scale for v in robot.leg_length],
    }


def export_text(robot: Robot, fmt: str, units: str = "mm", source: dict | None = None) -> str:
    """The text of an export file in format ``fmt`` (``linuxcnc`` or ``json``)."""
    if fmt == "linuxcnc":
        return linuxcnc_hal(robot, units, source)
    if fmt == "json":
        return json.dumps(robot_json(robot, units, source), indent=2, allow_nan=False) + "\n"
    raise GcalInputError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
