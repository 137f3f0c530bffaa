"""Reading a delta campaign (docs/files.md, "Delta campaign"), as ``gcal import klipper`` writes it.

One row per configuration: the three carriage readings ``q1 q2 q3`` (m from
each endstop), then what was measured there: a probed height ``probe_z``, a
height measured at the nozzle by hand ``tool_z``, or a ``distance`` (m) to a
second configuration whose readings are ``distance_q1 … distance_q3``. Each
row holds one measurement.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.csv_table import check_columns, check_rows, numbers, read_table

MAX_FILE_BYTES = 50_000_000
MAX_ROWS = 1_000_000
MAX_READING = 10.0            # m: no carriage travels 10 m
MAX_LENGTH = 10.0             # m: a height or a distance
READINGS = ("q1", "q2", "q3")
SECOND = ("distance_q1", "distance_q2", "distance_q3")
MEASURED = ("probe_z", "tool_z", "distance")


@dataclass(frozen=True)
class DeltaCampaign:
    """A delta campaign in metres. Each array holds the rows of one kind, in the file's order."""

    probe_q: np.ndarray          # (n, 3) readings where the probe triggered
    probe_z: np.ndarray          # (n,) the trigger height above the bed
    tool_q: np.ndarray           # (m, 3) readings where the nozzle's height was measured by hand
    tool_z: np.ndarray           # (m,)
    distance_q: tuple            # ((k, 3), (k, 3)) the readings of each distance's two ends
    distance: np.ndarray         # (k,)


def read_delta_campaign(path) -> DeltaCampaign:
    """The :class:`DeltaCampaign` of a CSV file; one :class:`GcalInputError` line naming file, row and column."""
    where = f"campaign file {Path(path)}"
    table = read_table(path, where, MAX_FILE_BYTES, MAX_ROWS)
    check_columns(table.header, READINGS, where, "carriage readings q1, q2, q3 are required")
    unknown = [h for h in table.header if h not in READINGS + SECOND + MEASURED + ("config",)]
    if unknown:
        raise GcalInputError(f"{where}: column {unknown[0][:40]!r} is not a column of a delta campaign "
                             f"(expected config, {', '.join(READINGS + MEASURED + SECOND)})")
    check_rows(table, where)
    q = numbers(table, READINGS, where, lambda c: MAX_READING, lambda c: "m",
                required="carriage readings are required on every row")
    second = numbers(table, SECOND, where, lambda c: MAX_READING, lambda c: "m")
    measured = numbers(table, MEASURED, where, lambda c: MAX_LENGTH, lambda c: "m")
    given = np.isfinite(measured)
    for i in np.flatnonzero(given.sum(axis=1) != 1):
        found = [MEASURED[j] for j in np.flatnonzero(given[i])]
        raise GcalInputError(f"{where} row {i + 1}: each row holds one of {', '.join(MEASURED)}, got "
                             f"{', '.join(found) if found else 'none'}")
    is_distance = given[:, 2]
    has_second = np.isfinite(second)
    bad = (has_second.any(axis=1) != is_distance) | (is_distance & ~has_second.all(axis=1))
    for i in np.flatnonzero(bad):
        raise GcalInputError(f"{where} row {i + 1}: distance_q1, distance_q2, distance_q3 are given with a "
                             "distance and only then, all three")
    for i in np.flatnonzero(is_distance & ~(measured[:, 2] > 0)):
        raise GcalInputError(f"{where} row {i + 1}, column 'distance': must be positive")
    probe, tool = given[:, 0], given[:, 1]
    return DeltaCampaign(probe_q=q[probe], probe_z=measured[probe, 0], tool_q=q[tool], tool_z=measured[tool, 1],
                         distance_q=(q[is_distance], second[is_distance]), distance=measured[is_distance, 2])
