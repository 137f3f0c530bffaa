"""Robot files of every kind for the commands: a leg robot's file (docs/files.md, "Robot file") or a delta's.

A delta robot file (``architecture = "delta"``, :mod:`gcal.io.delta_files`)
is read as its seam, six ``pss`` legs (:meth:`gcal.model.delta.LinearDelta.robot`),
so that identify, simulate, calibrate and montecarlo treat it as any robot;
a robot written back for it (a calibrated or a true robot) is a delta robot
file again, the seam's geometry on the file's carriages
(:meth:`gcal.model.delta.LinearDelta.with_seam`). Its campaigns give one
reading per carriage, ``q1 q2 q3`` (docs/files.md, "Delta campaign").
"""
from pathlib import Path

from gcal.io.delta_files import delta_toml, is_delta_file, read_delta_robot
from gcal.model.robot import Robot, load_robot


def load_robot_file(path: str | Path | None) -> Robot:
    """The robot of a robot file (None: the paper's Table 1 robot); a delta robot file gives its seam."""
    if path is not None and is_delta_file(path):
        return read_delta_robot(path, f"robot file {path}").robot()
    return load_robot(path)


def rods_per_reading(path: str | Path | None) -> int:
    """How many legs one campaign reading drives for the robot of this file: 2 for a delta, else 1."""
    return 2 if path is not None and is_delta_file(path) else 1


def robot_file_text(robot: Robot, source: str | Path | None, comment: str = "") -> str:
    """``robot`` as a file of the same kind as ``source``, the robot file it came from.

    A delta's seam is written as a delta robot file on ``source``'s carriages; any other robot as its own
    robot file (:meth:`Robot.to_toml`).
    """
    if source is not None and is_delta_file(source):
        return delta_toml(read_delta_robot(source).with_seam(robot, name=robot.name), comment)
    return robot.to_toml()
