"""Which tracker point belongs to which configuration: by id in the point name, by row order, or by time.

Each function returns, for every reading (controller row) in order, the
index of its point, and refuses with one :class:`GcalInputError` naming the
files and rows anything that would pair rows silently wrong: a point or a
reading left without its partner, two points for one configuration, a time
gap over the tolerance, or two readings close enough to a point to be
mistaken for each other.
"""
import re
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.tracker_options import DEFAULT_ID_PATTERN, JOINS  # noqa: F401 (used here, listed there)



@dataclass(frozen=True)
class Points:
    """The points of every export, in order: what pairing needs to know of them."""

    where: tuple[str, ...]    # (n,) "points file NAME row R", for messages
    name: tuple[str, ...]     # (n,) target names
    time: np.ndarray          # (n,) s, NaN when absent


@dataclass(frozen=True)
class Controller:
    """The controller's readings file, as pairing sees it."""

    source: str                      # "readings file NAME"
    n: int                           # rows m
    config: tuple[str, ...] | None   # (m,) the 'config' cells, None without the column
    time: np.ndarray | None          # (m,) s, None without a 'time' column


def compile_pattern(text: str, flag: str = "--id-pattern", example: str = "P(\\d+)") -> re.Pattern:
    """The regular expression of ``flag`` (``--id-pattern``); its first group must be the number it finds."""
    try:
        pattern = re.compile(text, re.IGNORECASE)
    except re.error as exc:
        raise GcalInputError(f"{flag} {text[:40]!r}: not a regular expression ({exc})") from None
    if pattern.groups < 1:
        raise GcalInputError(f"{flag} {text[:40]!r}: needs a group around the number, e.g. {example}")
    return pattern


def _point_id(name: str, pattern: re.Pattern) -> int | None:
    found = pattern.search(name)
    if not found or not found.group(1) or not found.group(1).isdigit():
        return None
    return int(found.group(1))


def ids_available(points: Points, controller: Controller, pattern: re.Pattern) -> bool:
    """True when every point name carries an id and the readings have a ``config`` column."""
    return controller.config is not None and all(_point_id(n, pattern) is not None for n in points.name)


def by_id(points: Points, controller: Controller, pattern: re.Pattern) -> np.ndarray:
    """Pair the point whose name holds ``P017`` with the reading whose ``config`` is ``17`` (or ``P017``)."""
    if controller.config is None:
        raise GcalInputError(f"{controller.source}: no 'config' column; pairing by id needs one")
    point_of = {}
    for k, name in enumerate(points.name):
        i = _point_id(name, pattern)
        if i is None:
            raise GcalInputError(f"{points.where[k]}: target {name!r} holds no configuration id "
                                 f"(--id-pattern {pattern.pattern})")
        if i in point_of:
            raise GcalInputError(f"{points.where[point_of[i]]} and {points.where[k]}: two points for "
                                 f"configuration {i}, one expected")
        point_of[i] = k
    reading_of = _reading_rows(controller, pattern)
    for i, k in point_of.items():
        if i not in reading_of:
            raise GcalInputError(f"{points.where[k]}: target {points.name[k]!r} is configuration {i}, which "
                                 f"{controller.source} does not have")
    for i, r in reading_of.items():
        if i not in point_of:
            raise GcalInputError(f"{controller.source} row {r + 1}: configuration {i} has no point in the exports")
    return np.array([point_of[i] for i in sorted(reading_of, key=reading_of.get)])


def _reading_rows(controller: Controller, pattern: re.Pattern) -> dict[int, int]:
    """``{configuration id: row}`` of the readings' ``config`` column, each id once."""
    reading_of = {}
    for r, cell in enumerate(controller.config):
        text = cell.strip()
        i = int(text) if text.isdigit() else _point_id(text, pattern)
        if i is None:
            raise GcalInputError(f"{controller.source} row {r + 1} column 'config': {text[:40]!r} is not a "
                                 "configuration id (a number, or as --id-pattern)")
        if i in reading_of:
            raise GcalInputError(f"{controller.source} rows {reading_of[i] + 1} and {r + 1}: configuration {i} twice")
        reading_of[i] = r
    return reading_of


def by_order(points: Points, controller: Controller) -> np.ndarray:
    """The k-th point with the k-th reading; as many of each."""
    n, m = len(points.name), controller.n
    if n != m:
        lonely = (points.where[m] if n > m else f"{controller.source} row {n + 1}")
        raise GcalInputError(f"{n} points in the exports, {m} rows in {controller.source}: "
                             f"pairing by row order needs as many of each; {lonely} is left unpaired")
    return np.arange(n)


def by_time(points: Points, controller: Controller, tolerance: float) -> np.ndarray:
    """Each point with the reading nearest in time, within ``tolerance`` s, and no other reading that close."""
    reading = _nearest_readings(points, controller, tolerance)
    first = {}
    for k, r in enumerate(reading.tolist()):
        if r in first:
            raise GcalInputError(f"{points.where[first[r]]} and {points.where[k]}: two points for "
                                 f"{controller.source} row {r + 1}, one expected")
        first[r] = k
    for r in range(controller.n):
        if r not in first:
            raise GcalInputError(f"{controller.source} row {r + 1}: no point within --time-tolerance {tolerance:g} s")
    return np.array([first[r] for r in range(controller.n)])


def _nearest_readings(points: Points, controller: Controller, tolerance: float) -> np.ndarray:
    """The reading nearest in time to each point, within ``tolerance`` s and with no other reading that close."""
    if controller.time is None:
        raise GcalInputError(f"{controller.source}: no 'time' column; pairing by time needs one")
    missing = np.flatnonzero(~np.isfinite(points.time))
    if missing.size:
        raise GcalInputError(f"{points.where[int(missing[0])]}: no time stamp; pairing by time needs one on every point")
    t = controller.time
    reading = np.empty(len(points.name), dtype=int)
    for k, tk in enumerate(points.time):
        gap = np.abs(t - tk)
        order = np.argsort(gap, kind="stable")
        r = int(order[0])
        if gap[r] > tolerance:
            raise GcalInputError(f"{points.where[k]}: the nearest reading ({controller.source} row {r + 1}) is "
                                 f"{gap[r]:.3f} s away, more than --time-tolerance {tolerance:g} s")
        if len(order) > 1 and gap[order[1]] <= tolerance:
            raise GcalInputError(f"{points.where[k]}: {controller.source} rows {r + 1} and {int(order[1]) + 1} are "
                                 f"both within --time-tolerance {tolerance:g} s of it; which one is meant is not clear")
        reading[k] = r
    return reading


def readings_of_points(points: Points, controller: Controller, join: str, pattern: re.Pattern,
                       tolerance: float) -> tuple[str, np.ndarray]:
    """``(join used, reading row of every point)``, for several points (reflectors) per configuration.

    By id or by time, as :func:`pair` (``auto``: id when every target holds
    one, else time); row order cannot tell which points go together and is
    refused. Every reading must get at least one point.
    """
    used = join
    if join == "auto":
        used = "id" if ids_available(points, controller, pattern) else "time"
    if used == "order":
        raise GcalInputError("several reflectors per configuration cannot be paired by row order; "
                             "use --join id (a configuration id in every target name) or --join time")
    if used == "time":
        if controller.time is None and join == "auto":
            raise GcalInputError(f"{controller.source}: several reflectors per configuration need a 'config' "
                                 "column and a configuration id in every target name, or time stamps in both files")
        reading = _nearest_readings(points, controller, tolerance)
    else:
        if controller.config is None:
            raise GcalInputError(f"{controller.source}: no 'config' column; pairing by id needs one")
        reading_of = _reading_rows(controller, pattern)
        reading = np.empty(len(points.name), dtype=int)
        for k, name in enumerate(points.name):
            i = _point_id(name, pattern)
            if i is None:
                raise GcalInputError(f"{points.where[k]}: target {name!r} holds no configuration id "
                                     f"(--id-pattern {pattern.pattern})")
            if i not in reading_of:
                raise GcalInputError(f"{points.where[k]}: target {name!r} is configuration {i}, which "
                                     f"{controller.source} does not have")
            reading[k] = reading_of[i]
    lonely = np.setdiff1d(np.arange(controller.n), reading)
    if lonely.size:
        raise GcalInputError(f"{controller.source} row {int(lonely[0]) + 1}: no point in the exports")
    return used, reading


def choose_join(points: Points, controller: Controller, pattern: re.Pattern) -> str:
    """The safest join the files allow: ``id``, else ``time``, else ``order`` (counts must then agree)."""
    if ids_available(points, controller, pattern):
        return "id"
    if controller.time is not None and np.isfinite(points.time).all():
        return "time"
    return "order"


def pair(points: Points, controller: Controller, join: str, pattern: re.Pattern, tolerance: float):
    """``(join used, point index of every reading)``; ``join`` ``auto`` takes :func:`choose_join`."""
    used = choose_join(points, controller, pattern) if join == "auto" else join
    if used == "id":
        return used, by_id(points, controller, pattern)
    if used == "time":
        return used, by_time(points, controller, tolerance)
    return used, by_order(points, controller)
