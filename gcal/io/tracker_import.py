"""A gcal campaign from laser-tracker exports and the controller's readings file (``gcal import tracker``).

The exports (:mod:`gcal.io.tracker_exports`) give one point per configuration
in the tracker's frame, in their units, often with each point's expanded
uncertainty ``U(95)``; the readings file gives the leg readings ``q1 … qn``
(m) of each configuration, with a ``config`` id and/or a ``time`` stamp.
:mod:`gcal.io.tracker_pairing` pairs them; the campaign gets ``px py pz`` (m),
``qw qx qy qz`` for a 6-dof probe, ``sigma_px sigma_py sigma_pz = U(95)/k``
and, carried along, ``config``, ``target``, ``tracker_time`` and what the
instrument recorded of the air (``temperature_c``, ``pressure_mbar``,
``humidity_percent``) and of the reflector's tilt (``tilt_rad``).
"""
import re
from dataclasses import dataclass

import numpy as np

from gcal.io.campaign import Campaign, MAX_CONFIGURATIONS, MAX_FILE_BYTES, known_columns
from gcal.io.campaign_sigmas import is_sigma_column, read_sigmas
from gcal.io.reading_units import DEFAULT as DEFAULT_UNITS, ReadingUnits
from gcal.io.csv_table import check_columns, check_rows, numbers, read_table
from gcal.errors import GcalInputError
from gcal.io.noise import MAX_SIGMA, MIN_SIGMA
from gcal.model.parameters import MAX_LEGS, MIN_LEGS
from gcal.io.tracker_exports import PointTable
from gcal.io.tracker_pairing import (DEFAULT_ID_PATTERN, Controller, Points, compile_pattern, pair,
                                     readings_of_points)
from gcal.factors.reflectors import MAX_REFLECTORS, check_count, reflector_columns
from gcal.io.tracker_units import RECORDED, parse_time
from gcal.io.tracker_options import DEFAULT_COVERAGE, DEFAULT_TIME_TOLERANCE

CARRIED = ("target", "tracker_time") + RECORDED   # the columns the import adds besides config


@dataclass(frozen=True)
class Readings:
    """The controller's readings file: leg readings and what rides along."""

    source: str                       # "readings file NAME"
    q: np.ndarray                     # (m, n_legs) m
    config: tuple[str, ...] | None    # the 'config' cells
    time: np.ndarray | None           # (m,) s of the 'time' column
    extra: dict                       # every other column, name -> list of str (with 'config' and 'time')
    sigmas: dict                      # its sigma_q<i> columns, if any


@dataclass(frozen=True)
class ImportSummary:
    """What the import did, for the command's report."""

    join: str                 # "id", "order" or "time"
    n_points: int
    n_deleted: int            # points the exports mark deleted, left out
    coverage_factor: float
    sigma_range: tuple[float, float] | None   # smallest and largest σ of a coordinate, m


def read_readings(path, units: ReadingUnits = DEFAULT_UNITS) -> Readings:
    """The readings file: a CSV with ``q1 … qn`` (m, n ≥ 6) on every row, optional ``config`` and ``time``.

    ``units``: the unit of ``q1 … qn`` and ``sigma_q<i>`` (:mod:`gcal.io.reading_units`; default metres).
    """
    where = f"readings file {path}"
    table = read_table(path, where, MAX_FILE_BYTES, MAX_CONFIGURATIONS)
    header = table.header
    legs = sorted(int(h[1:]) for h in header if re.fullmatch(r"q[1-9][0-9]*", h))
    n_legs = legs[-1] if legs else 0
    if not MIN_LEGS <= n_legs <= MAX_LEGS:
        raise GcalInputError(f"{where}: leg readings q1…qn with {MIN_LEGS} to {MAX_LEGS} legs are required, "
                             f"found {n_legs} q columns")
    names = tuple(f"q{i}" for i in range(1, n_legs + 1))
    check_columns(header, names, where, f"leg readings q1…q{n_legs} are required")
    col = check_rows(table, where)
    table = units.convert(table, where)
    known = known_columns(n_legs)
    for h in header:
        if (h in known and h not in names) or h in CARRIED:
            raise GcalInputError(f"{where}: column {h!r} is written by the import from the tracker's points; "
                                 "the readings file holds the controller's readings")
        if is_sigma_column(h) and not re.fullmatch(r"sigma_q[1-9][0-9]*", h):
            raise GcalInputError(f"{where}: column {h!r}; the readings file may give only sigma_q<i>")
    q = numbers(table, names, where, lambda c: 1e4, lambda c: "m", required="leg readings are required on every row")
    sigmas = read_sigmas(table, where, n_legs)
    config = tuple(table.raw("config")) if "config" in col else None
    time = None
    if "time" in col:
        time = np.array([parse_time(cell, f"{where} row {i + 1} column 'time'")[0]
                         for i, cell in enumerate(table.raw("time"))])
    extra = {h: table.raw(h) for h in header if h not in known and h not in sigmas}
    return Readings(where, q, config, time, extra, sigmas)


def merge_points(tables: list[PointTable]) -> Points:
    """The points of every export in the order given, for pairing."""
    return Points(where=tuple(f"{t.source} row {r}" for t in tables for r in t.row),
                  name=tuple(n for t in tables for n in t.name),
                  time=np.concatenate([t.time for t in tables]))


def _sigmas(u95: np.ndarray, k: float, where: tuple[str, ...], columns=("px", "py", "pz")) -> dict:
    """``sigma_px sigma_py sigma_pz`` (or of ``columns``) = U(95)/k, each within gcal's limits of a standard deviation."""
    if not np.isfinite(u95).any():
        return {}
    sigma = u95 / k
    bad = np.isfinite(sigma) & ~((sigma >= MIN_SIGMA) & (sigma <= MAX_SIGMA))
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise GcalInputError(f"{where[i]}: the {'xyz'[j]} uncertainty gives σ = U(95)/k = {sigma[i, j]:g} m, "
                             f"outside {MIN_SIGMA:g} … {MAX_SIGMA:g} m")
    return {f"sigma_{c}": sigma[:, j] for j, c in enumerate(columns)}


def import_tracker(tables: list[PointTable], readings: Readings, *, join: str = "auto",
                   id_pattern: str = DEFAULT_ID_PATTERN, time_tolerance: float = DEFAULT_TIME_TOLERANCE,
                   coverage_factor: float = DEFAULT_COVERAGE,
                  reflector_pattern: str | None = None) -> tuple[Campaign, ImportSummary]:
    """The campaign of ``readings`` (in their order) with the point paired to each, and what was done.

    ``coverage_factor``: ``k`` in ``U(95) = k·σ`` of the exports' uncertainties.
    ``reflector_pattern``: several reflectors per configuration; a regular expression whose first group
    finds reflector ``j`` in each target name (e.g. ``_R(\\d+)$`` in ``P017_R2``): the points become
    ``r<j>_px r<j>_py r<j>_pz`` (and their σ), paired as :func:`gcal.io.tracker_pairing.readings_of_points`.
    Raises :class:`GcalInputError` on any ambiguity of the pairing (:mod:`gcal.io.tracker_pairing`).
    """
    if not (np.isfinite(coverage_factor) and 0 < coverage_factor <= 10):
        raise GcalInputError(f"--coverage-factor must be in (0, 10], got {coverage_factor!r}")
    points = merge_points(tables)
    some_u = [t.source for t in tables if np.isfinite(t.u95).any()]
    if some_u and len(some_u) < len(tables):
        bare = next(t.source for t in tables if not np.isfinite(t.u95).any())
        raise GcalInputError(f"{bare}: no uncertainty columns, while {some_u[0]} has them; give every export "
                             "the same columns")
    controller = Controller(readings.source, readings.q.shape[0], readings.config, readings.time)
    if reflector_pattern is not None:
        return _import_reflectors(tables, readings, points, controller, join, compile_pattern(id_pattern),
                                  time_tolerance, coverage_factor, _reflector_numbers(points, reflector_pattern))
    used, point = pair(points, controller, join, compile_pattern(id_pattern), time_tolerance)
    position = np.concatenate([t.position for t in tables])[point]
    quaternion = np.concatenate([t.quaternion for t in tables])[point]
    u95 = np.concatenate([t.u95 for t in tables])[point]
    sigmas = readings.sigmas | _sigmas(u95, coverage_factor, tuple(points.where[k] for k in point))
    extra = _carried(tables, readings, point, [points.name[k] for k in point])
    fields = {"position": position}
    if np.isfinite(quaternion).any():
        fields["orientation"] = quaternion
    campaign = Campaign(q=readings.q, extra=extra, sigmas=sigmas, **fields)
    return campaign, _summary(used, points, tables, coverage_factor, sigmas, "sigma_p")


def _carried(tables: list[PointTable], readings: Readings, point, targets: list[str]) -> dict:
    """The readings' own columns, ``config`` and ``target``, and the tracker's time and air at each row's ``point``."""
    extra = dict(readings.extra)
    extra.setdefault("config", [str(i + 1) for i in range(readings.q.shape[0])])
    extra["target"] = targets
    stamps = [s for t in tables for s in t.time_text]
    if any(stamps):
        extra["tracker_time"] = [stamps[k] for k in point]
    for key in RECORDED:
        values = np.concatenate([t.ambient.get(key, np.full(t.n, np.nan)) for t in tables])[point]
        if np.isfinite(values).any():
            extra[key] = ["" if not np.isfinite(v) else repr(float(v)) for v in values]
    return extra


def _summary(used, points: Points, tables, coverage_factor: float, sigmas: dict, prefix: str) -> ImportSummary:
    """What the import did; the σ range over the point σ columns (names starting ``prefix``)."""
    given = [v for name, v in sigmas.items() if name.startswith(prefix)]
    values = np.concatenate(given) if given else np.empty(0)
    values = values[np.isfinite(values)]
    return ImportSummary(used, len(points.name), sum(len(t.deleted) for t in tables), coverage_factor,
                         (float(values.min()), float(values.max())) if values.size else None)


def _reflector_numbers(points: Points, text: str) -> np.ndarray:
    """Reflector ``j`` of each point, from the first group of ``--reflector-pattern`` in its target name."""
    pattern = compile_pattern(text, "--reflector-pattern", "_R(\\d+)$")
    out = np.empty(len(points.name), dtype=int)
    for k, name in enumerate(points.name):
        found = pattern.search(name)
        j = int(found.group(1)) if found and found.group(1) and found.group(1).isdigit() else 0
        if not 1 <= j <= MAX_REFLECTORS:
            raise GcalInputError(f"{points.where[k]}: target {name!r} names no reflector 1 … {MAX_REFLECTORS} "
                                 f"(--reflector-pattern {text})")
        out[k] = j
    return out


def _import_reflectors(tables, readings, points, controller, join, pattern, tolerance, coverage_factor, reflector):
    """The campaign of several reflectors per configuration: each point in its reading's ``r<j>_*`` columns."""
    if any(np.isfinite(t.quaternion).any() for t in tables):
        raise GcalInputError(f"{tables[0].source}: quaternions with several reflectors per configuration; "
                             "a reflector gives a position only")
    numbers = sorted(set(reflector.tolist()))
    check_count(len(numbers), "the exports' targets hold reflectors " + ", ".join(f"r{j}" for j in numbers))
    used, reading = readings_of_points(points, controller, join, pattern, tolerance)
    seen = {}
    for k, (r, j) in enumerate(zip(reading.tolist(), reflector.tolist())):
        if (r, j) in seen:
            raise GcalInputError(f"{points.where[seen[r, j]]} and {points.where[k]}: two points of reflector r{j} "
                                 f"for {controller.source} row {r + 1}, one expected")
        seen[r, j] = k
    m = readings.q.shape[0]
    position = np.concatenate([t.position for t in tables])
    u95 = np.concatenate([t.u95 for t in tables])
    data, sigma_u = np.full((m, 3 * MAX_REFLECTORS), np.nan), np.full((m, 3 * MAX_REFLECTORS), np.nan)
    for k, (r, j) in enumerate(zip(reading, reflector)):
        data[r, 3 * (j - 1):3 * j], sigma_u[r, 3 * (j - 1):3 * j] = position[k], u95[k]
    sigmas = dict(readings.sigmas)
    for j in numbers:
        at = [seen.get((r, j)) for r in range(m)]
        where = tuple("" if k is None else points.where[k] for k in at)
        sigmas |= _sigmas(sigma_u[:, 3 * (j - 1):3 * j], coverage_factor, where, reflector_columns(j))
    first, names = [len(points.name)] * m, [[] for _ in range(m)]     # each row's first point, its targets by j
    for (r, _), k in sorted(seen.items()):
        first[r] = min(first[r], k)
        names[r].append(points.name[k])
    targets = [" ".join(row) for row in names]
    campaign = Campaign(q=readings.q, extra=_carried(tables, readings, first, targets), sigmas=sigmas, reflectors=data)
    return campaign, _summary(used, points, tables, coverage_factor, sigmas, "sigma_r")
