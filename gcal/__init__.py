"""gcal: geometric calibration of Stewart-Gough robots with GTSAM factor graphs."""
from gcal.robot import TABLE_1, Robot, load_robot, save_robot

__all__ = ["TABLE_1", "Robot", "load_robot", "save_robot"]
