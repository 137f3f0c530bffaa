"""GTSAM keys of the calibration graph: the letters are defined in :mod:`gcal.factors.keys`.

They live with the factors (the lowest layer) so that each measurement type
can build its own ``gtsam.CustomFactor``; this module keeps the short import.
"""
from gcal.factors.keys import GEOMETRY, lock_set, pose

__all__ = ["GEOMETRY", "lock_set", "pose"]
