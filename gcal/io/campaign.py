"""A measurement campaign: one row per configuration (docs/files.md), and its CSV file.

Every configuration has its leg readings (one per leg); the other columns say what else
was measured there, so one campaign may mix measurement types. Which columns
exist, their bounds and units come from the measurement registry
(:mod:`gcal.factors.registry`). Missing measurements are NaN in the arrays
(an empty cell in the CSV).
"""
import difflib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcal.io.campaign_sigmas import check_sigma_arrays, is_sigma_column, read_sigmas, sigma_columns
from gcal.io.reading_units import DEFAULT as DEFAULT_UNITS, ReadingUnits
from gcal.io.csv_table import (all_or_none, check_columns, check_rows, csv_text, integers, numbers, read_table,
                               show_cell, unit_quaternions)
from gcal.errors import GcalInputError
from gcal.factors.encoders import encoder_column
from gcal.factors.registry import BY_NAME, REGISTRY, with_field
from gcal.io.files import atomic_write_text
from gcal.io.locks import lock_sets_of, parse_lock_label, validate_locks
from gcal.model.parameters import MAX_LEGS, MIN_LEGS, N_LEGS

Q_COLUMNS = BY_NAME["q"].csv_columns(N_LEGS)
POSITION_COLUMNS = BY_NAME["position"].columns
ORIENTATION_COLUMNS = BY_NAME["pose"].columns
ALPHA_COLUMNS = BY_NAME["angle"].columns
LOCK_COLUMNS = BY_NAME["lock"].columns
ENCODER_COLUMNS = BY_NAME["encoder"].csv_columns(N_LEGS)
__all__ = ["Campaign", "encoder_column", "parse_lock_label", "read_campaign", "write_campaign", "validate_locks"]


def q_columns(n_legs: int = N_LEGS) -> tuple[str, ...]:
    """``q1 … qn``: the leg reading columns of a robot with ``n_legs`` legs."""
    return BY_NAME["q"].csv_columns(n_legs)


def _field_shape(m, n: int, n_legs: int) -> tuple[int, int]:
    return n, len(m.csv_columns(n_legs))


@dataclass(frozen=True, init=False)
class Campaign:
    """Measurements of ``n`` configurations of a robot with ``L`` legs. Metres and radians; NaN = not measured.

    ``Campaign(q, position=…, alpha=…, …)``: any registered field may be given
    by name (``position (n, 3)``, ``orientation (n, 4)``, ``alpha (n, 2)``,
    ``encoders (n, n_legs, 2)``, …); the others are all NaN. ``sigmas``: the
    σ of single readings, ``{σ column: (n,)}`` (:mod:`gcal.io.campaign_sigmas`).
    """

    q: np.ndarray                 # (n, L) prismatic readings q_i
    measurements: dict            # field name (Measurement.field) -> (n, k) values of its CSV columns
    lock: tuple[str, ...]         # (n,) "U3"/"S5" for rows of a lock set, "" otherwise
    lock_set: np.ndarray          # (n,) lock set id, -1 outside lock sets
    extra: dict                   # other CSV columns, carried along: name -> list of str
    sigmas: dict                  # σ column (e.g. "sigma_px") -> (n,) σ of that reading, m or rad; NaN: --noise

    def __init__(self, q, measurements=None, lock=None, lock_set=None, extra=None, sigmas=None, **fields):
        q = np.array(q, dtype=float)
        if q.ndim != 2 or not MIN_LEGS <= q.shape[1] <= MAX_LEGS:
            raise GcalInputError(f"campaign 'q' must have shape (n, L) with {MIN_LEGS} <= L <= {MAX_LEGS} legs, "
                                 f"got {q.shape}")
        n, n_legs = q.shape
        known = {m.field: m for m in with_field()}
        unknown = sorted(set(fields) - set(known))
        if unknown:
            raise GcalInputError(f"campaign has no measurement {', '.join(map(repr, unknown))}; "
                                 f"expected {', '.join(known)}")
        given = dict(measurements or {}) | fields
        values = {}
        for name, m in known.items():
            shape = _field_shape(m, n, n_legs)
            value = np.array(given[name], dtype=float) if name in given else np.full(shape, np.nan)
            if name == "encoders" and value.shape == (n, n_legs, 2):
                value = value.reshape(shape)
            if name == "reflectors" and value.ndim == 2 and value.shape[0] == n and value.shape[1] < shape[1]:
                value = np.pad(value, ((0, 0), (0, shape[1] - value.shape[1])), constant_values=np.nan)   # r1 … rk
            if value.shape != shape:
                raise GcalInputError(f"campaign {name!r} must have shape {shape}, got {value.shape}")
            values[name] = value
        lock = ("",) * n if lock is None else tuple(lock)
        if len(lock) != n:
            raise GcalInputError(f"campaign 'lock' must have {n} entries, got {len(lock)}")
        lock_set = np.full(n, -1) if lock_set is None else np.array(lock_set, dtype=int).reshape(n)
        for attr, value in (("q", q), ("measurements", values), ("lock", lock), ("lock_set", lock_set),
                            ("extra", dict(extra or {})), ("sigmas", check_sigma_arrays(sigmas, n))):
            object.__setattr__(self, attr, value)

    @classmethod
    def empty(cls, q: np.ndarray) -> "Campaign":
        """Leg readings only; add measurements with :func:`dataclasses.replace` (e.g. ``position=…``)."""
        return cls(q=q)

    @classmethod
    def concatenate(cls, parts) -> "Campaign":
        """The rows of several campaigns, in order (lock set ids are kept as they are)."""
        parts = list(parts)
        names = [k for k in parts[0].extra if all(k in p.extra for p in parts)]
        sigmas = {s for p in parts for s in p.sigmas}     # a part without a σ column has the --noise value there
        return cls(q=np.concatenate([p.q for p in parts]),
                   measurements={f: np.concatenate([p.measurements[f] for p in parts]) for f in parts[0].measurements},
                   lock=sum((p.lock for p in parts), ()), lock_set=np.concatenate([p.lock_set for p in parts]),
                   extra={k: sum((list(p.extra[k]) for p in parts), []) for k in names},
                   sigmas={s: np.concatenate([p.sigmas.get(s, np.full(p.n, np.nan)) for p in parts]) for s in sigmas})

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @property
    def n_legs(self) -> int:
        return self.q.shape[1]

    @property
    def position(self) -> np.ndarray:
        """(n, 3) measured F_E origin in F_-1."""
        return self.measurements["position"]

    @property
    def orientation(self) -> np.ndarray:
        """(n, 4) measured F_E orientation, quaternion (w, x, y, z)."""
        return self.measurements["orientation"]

    @property
    def alpha(self) -> np.ndarray:
        """(n, 2) inclinometer angles."""
        return self.measurements["alpha"]

    @property
    def encoders(self) -> np.ndarray:
        """(n, n_legs, 2) U-joint angles θ1, θ2 of each leg (a view of ``measurements["encoders"]``)."""
        return self.measurements["encoders"].reshape(self.n, self.n_legs, 2)

    @property
    def has_position(self) -> np.ndarray:
        """(n,) rows with a measured position (with or without orientation)."""
        return np.all(np.isfinite(self.position), axis=1)

    @property
    def has_pose(self) -> np.ndarray:
        """(n,) rows with a full measured pose (position and orientation)."""
        return self.has_position & np.all(np.isfinite(self.orientation), axis=1)

    @property
    def has_alpha(self) -> np.ndarray:
        return np.all(np.isfinite(self.alpha), axis=1)

    @property
    def encoder_mask(self) -> np.ndarray:
        """(n, n_legs, 2) which encoder angles were measured."""
        return np.isfinite(self.encoders)

    def lock_sets(self) -> dict[int, tuple[str, int, np.ndarray]]:
        """``{set id: (joint kind "U"/"S", leg 1-based, row indices)}``."""
        return lock_sets_of(self.lock, self.lock_set, self.n_legs)

    def subset(self, rows) -> "Campaign":
        rows = np.asarray(rows)
        by_field = {m.field: m for m in with_field()}   # a distance's partner is counted anew
        return Campaign(q=self.q[rows], measurements={f: by_field[f].subset(v, rows) if f in by_field else v[rows]
                                                      for f, v in self.measurements.items()},
                        lock=tuple(self.lock[i] for i in rows), lock_set=self.lock_set[rows],
                        extra={k: [v[i] for i in rows] for k, v in self.extra.items()},
                        sigmas={k: v[rows] for k, v in self.sigmas.items()})

    def measurement_counts(self) -> dict[str, int]:
        """Number of scalar equations per measurement type (the leg readings as ``q``).

        A full pose counts its three position equations under ``position``, its
        three orientation ones under ``orientation``; a lock set of ``m`` rows
        ``d·(m − 1)``.
        """
        counts = {}
        for m in REGISTRY:
            for name, value in m.counts(self).items():
                counts[name] = counts.get(name, 0) + value
        return counts


MAX_CONFIGURATIONS = 1_000_000   # rows of a campaign file (and --configs): about 1 GB of arrays at most
MAX_FILE_BYTES = 2**30            # 1 GiB: a million configurations with every column take about 300 MB
MAX_LOCK_SET = 2**31 - 1
_LOOKS_KNOWN = re.compile(r"(q\d+|theta\d+_\d+|alpha\d+|p[xyz]|q[wxyz]|lock|lock_set|r\d+_p[xyz])", re.IGNORECASE)


def known_columns(n_legs: int = N_LEGS) -> dict[str, object]:
    """``{CSV column: the registered Measurement it belongs to}`` for a robot with ``n_legs`` legs."""
    return {c: m for m in REGISTRY for c in m.csv_columns(n_legs)}


def read_campaign(path: str | Path, n_legs: int = N_LEGS, units: ReadingUnits = DEFAULT_UNITS,
                  rods_per_reading: int = 1) -> Campaign:
    """Read a campaign CSV (columns in docs/files.md) of a robot with ``n_legs`` legs.

    ``rods_per_reading``: 2 for a delta, whose campaign gives one reading per carriage
    (``q1 … q{n_legs/2}``, docs/files.md "Delta campaign"); each drives two legs of the campaign read.

    ``units``: what the leg readings and encoder angles are written in
    (:mod:`gcal.io.reading_units`; default metres and radians, an angle in
    ``[π, 2π)`` wrapped).

    Bad files raise one :class:`GcalInputError`. The message names the file,
    the row (1 = first configuration, after the header), the column and the
    value. A UTF-8 byte-order mark is accepted.
    """
    path = Path(path)
    where = f"campaign file {path}"
    table = read_table(path, where, MAX_FILE_BYTES, MAX_CONFIGURATIONS)
    header = table.header
    known = known_columns(n_legs)
    readings = BY_NAME["q"].csv_columns(n_legs // rods_per_reading)
    if rods_per_reading > 1:
        _check_one_reading_per_actuator(header, BY_NAME["q"].csv_columns(n_legs), readings, where)
        known = {c: m for c, m in known.items() if c not in set(BY_NAME["q"].csv_columns(n_legs)) - set(readings)}
    check_columns(header, readings, where, f"readings {readings[0]}…{readings[-1]} are required")
    _check_header(header, known, where, n_legs)
    _check_groups(header, known, where, n_legs)
    check_rows(table, where)
    table = units.convert(table, where)
    q = numbers(table, readings, where, lambda c: known[c].column_bound(c),
                lambda c: known[c].units, required="leg readings are required on every row")
    q = np.repeat(q, rods_per_reading, axis=1)
    measurements = _read_measurements(table, where, n_legs)
    lock, lock_set = _read_locks(table, where, n_legs)
    sigmas = read_sigmas(table, where, n_legs)
    extra = {h: table.raw(h) for h in header if h not in known and h not in sigmas}
    campaign = Campaign(q=q, measurements=measurements, lock=lock, lock_set=lock_set, extra=extra, sigmas=sigmas)
    validate_locks(campaign, where)
    return campaign


def _check_one_reading_per_actuator(header, legs, readings, where: str) -> None:
    """A delta's campaign: one reading per carriage, no σ column of a leg reading (the σ is the carriage's)."""
    extra = [h for h in header if h in legs and h not in readings]
    if extra:
        raise GcalInputError(f"{where}: column {extra[0]!r}: a delta has one reading per carriage, "
                             f"{' '.join(readings)}")
    sigma = [h for h in header if is_sigma_column(h) and h.startswith("sigma_q")]
    if sigma:
        raise GcalInputError(f"{where}: column {sigma[0]!r}: σ columns of carriage readings are not read for a "
                             "delta; give the readings' noise with --noise q=…")


def _check_header(header, known, where: str, n_legs: int) -> None:
    """No empty header, and no column that looks like a measurement but names none of this robot."""
    lower = {c.lower() for c in known}
    for j, h in enumerate(header):
        if h == "":
            raise GcalInputError(f"{where}: column {j + 1} has an empty header")
        if h not in known and (_LOOKS_KNOWN.fullmatch(h) or h.lower() in lower):
            hints = ", ".join(m.column_hint(n_legs) for m in sorted(REGISTRY, key=lambda m: m.column_rank))
            raise GcalInputError(f"{where}: column {h!r} names no measurement of this robot (legs 1…{n_legs}: "
                                 f"{hints}; names are exact and lower case)")
        if is_sigma_column(h) and h not in sigma_columns(n_legs):
            raise GcalInputError(f"{where}: column {h!r} is the σ of no reading of this robot (sigma_ and a "
                                 "reading's column, e.g. sigma_px, or sigma_orientation; names are exact and lower case)")


def _check_groups(header, known, where: str, n_legs: int) -> None:
    """Columns that go together (``px py pz``, ``lock lock_set``, …) all in the header or none of them.

    A missing one is named, with the unknown column that looks most like it
    (a typo such as ``p_z``), or else every unknown column.
    """
    groups = [group for m in with_field() if m.field != "encoders" for group in m.column_groups(n_legs)] \
        + [LOCK_COLUMNS]
    unknown = [h for h in header if h not in known]
    for names in groups:
        present = [c for c in names if c in header]
        missing = [c for c in names if c not in header]
        if not present or not missing:
            continue
        message = (f"{where}: no column {', '.join(map(repr, missing))}, which goes with "
                   f"{', '.join(map(repr, present))}")
        close = [m for c in missing for m in difflib.get_close_matches(c, unknown, n=1, cutoff=0.5)]
        if close:
            message += f"; column {close[0]!r} is not a column gcal knows: is it {missing[0]!r}?"
        elif unknown:
            message += f"; columns gcal does not know: {', '.join(map(repr, unknown))}"
        raise GcalInputError(message)


def _read_measurements(table, where: str, n_legs: int) -> dict:
    """The registered fields' columns, each all given or all empty on a row; orientations unit, with a position."""
    values = {}
    for m in with_field():
        names = m.csv_columns(n_legs)
        values[m.field] = numbers(table, names, where, m.column_bound, lambda c, u=m.units: u)
        m.check_values(values[m.field], where)
        m.check_given(values[m.field], tuple(c for c in names if c in table.header), where)
    for m in with_field():
        names = m.csv_columns(n_legs)
        for group in m.column_groups(n_legs):    # e.g. encoder angles one by one, a reflector's x, y, z together
            all_or_none(values[m.field][:, [names.index(c) for c in group]], group, where)
    position, orientation = values["position"], values["orientation"]
    lonely = np.isfinite(orientation).all(axis=1) & ~np.isfinite(position).all(axis=1)
    if lonely.any():
        raise GcalInputError(f"{where} row {int(np.flatnonzero(lonely)[0]) + 1}: an orientation needs px, py, pz too")
    unit_quaternions(orientation, ORIENTATION_COLUMNS, where)
    return values


def _read_locks(table, where: str, n_legs: int) -> tuple[tuple[str, ...], np.ndarray]:
    """The ``lock`` labels and ``lock_set`` ids (``""`` and -1 outside lock sets)."""
    n = table.n
    lock = tuple(table.text("lock")) if "lock" in table.header else ("",) * n
    lock_set = np.full(n, -1)
    if "lock_set" in table.header:             # 'lock' without 'lock_set' or the reverse: _check_groups
        lock_set = integers(table, "lock_set", where, MAX_LOCK_SET)
        wrong = {}                                  # each distinct label parsed once
        for label in sorted(set(lock) - {""}):
            try:
                parse_lock_label(label, n_legs)
            except GcalInputError as exc:
                wrong[label] = exc
        if wrong:
            i = next(i for i, label in enumerate(lock) if label in wrong)
            raise GcalInputError(f"{where} row {i + 1}: {wrong[lock[i]]}") from None
    return lock, lock_set


def campaign_csv(campaign: Campaign, rods_per_reading: int = 1) -> str:
    """The campaign as CSV text; only the columns it uses are written (in the registry's column order).

    ``rods_per_reading`` 2: a delta's campaign, one reading per carriage (its legs' first reading each).
    """
    n_legs = campaign.n_legs
    columns = {c: ("extra", c) for c in campaign.extra}
    columns |= {c: ("q", rods_per_reading * j)
                for j, c in enumerate(BY_NAME["q"].csv_columns(n_legs // rods_per_reading))}
    for m in sorted(REGISTRY, key=lambda m: m.column_rank):
        if m.name == "lock":
            if (campaign.lock_set >= 0).any():
                columns |= {c: ("lock", c) for c in LOCK_COLUMNS}
        elif m.field is not None:
            used = np.isfinite(campaign.measurements[m.field]).any(axis=0)
            columns |= {c: (m.field, j) for j, c in enumerate(m.csv_columns(n_legs)) if used[j]}
    columns |= {c: ("sigma", c) for c in sigma_columns(n_legs) if c in campaign.sigmas}

    def values(where, j):
        if where == "extra":
            return campaign.extra[j]
        if where == "sigma":
            return np.asarray(campaign.sigmas[j], dtype=float)     # NaN: an empty cell
        if where == "lock":
            return list(campaign.lock) if j == "lock" else \
                np.where(campaign.lock_set < 0, "", campaign.lock_set.astype(str)).tolist()
        return campaign.q[:, j] if where == "q" else campaign.measurements[where][:, j]

    return csv_text({c: values(*columns[c]) for c in columns})


def write_campaign(campaign: Campaign, path: str | Path) -> None:
    atomic_write_text(path, campaign_csv(campaign), flag="campaign file")
