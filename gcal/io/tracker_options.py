"""The choices and defaults of ``gcal import tracker``, apart from the readers that use them.

The command line's parser needs them for every command's help; keeping them
here lets it do without importing the export readers and the pairing.
"""
from gcal.io.tracker_units import AMBIENT

FORMATS = ("leica", "sa", "csv")     # the export formats read (gcal.io.tracker_exports)
MAP_KEYS = ("x", "y", "z", "ux", "uy", "uz", "u", "qw", "qx", "qy", "qz", "name", "time") + tuple(AMBIENT)
JOINS = ("auto", "id", "order", "time")     # how points pair with readings (gcal.io.tracker_pairing)
DEFAULT_ID_PATTERN = r"P(\d+)"
DEFAULT_COVERAGE = 2.0      # k of U(95) = k·σ: Leica's convention for a normal distribution
DEFAULT_TIME_TOLERANCE = 1.0   # s
