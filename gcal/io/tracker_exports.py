"""Point exports of laser trackers, read into one form: :class:`PointTable` (docs/laser-tracker.md).

Three formats:

- ``leica``: the CSV a Leica tracker's software writes, one point per row,
  a header such as ``X  [mm],Y  [mm],Z  [mm],U(95)  [mm],U(95) X  [mm],…,
  Q0 ,Q1 ,Q2 ,Q3 ,…,Target,Temperature  [°C],Pressure  [mBar],Humidity  [%],
  Time Stamp,OTG Applied,Delete`` (units in brackets, a last empty column,
  time stamps ``'11.10.2022 15:06:48.043``). Rows with a ``Delete`` mark are
  left out.
- ``sa``: SpatialAnalyzer's ASCII point export, ``Collection Group Target X Y
  Z`` and optional expanded uncertainties ``uX uY uZ`` (or one ``U``),
  separated by spaces, tabs or commas, ``//`` comment lines, and a units
  line (``// Units: Millimeters``).
- ``csv``: any CSV, its columns named by a column map (:func:`parse_column_map`)
  and its length unit given.

Lengths come out in metres, uncertainties as given (expanded, ``U(95)``), in metres.
"""
import csv
import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.files import read_input
from gcal.io.tracker_options import FORMATS, MAP_KEYS  # noqa: F401 (read here, listed there)
from gcal.io.tracker_units import (AMBIENT, MAX_COORDINATE, TILT, angle_factor, check_ambient_unit, length_factor,
                                number, parse_time,
                                split_header)

MAX_EXPORT_BYTES = 2**28          # 256 MiB: a million points with every column


@dataclass(frozen=True)
class PointTable:
    """The points of one export file, in its order. Metres, in the instrument's frame; NaN = not given."""

    source: str                       # "points file NAME", for messages
    row: np.ndarray                   # (n,) data row of each point in its file, 1 = the first after the header
    name: tuple[str, ...]             # (n,) target or point name, "" when the file has none
    position: np.ndarray              # (n, 3) m
    u95: np.ndarray                   # (n, 3) expanded uncertainty per axis, m
    quaternion: np.ndarray            # (n, 4) orientation (w, x, y, z) of a 6-dof probe
    time: np.ndarray                  # (n,) s since 1970 of the instrument's clock
    time_text: tuple[str, ...]        # (n,) the time stamps in ISO 8601, "" when absent
    ambient: dict = field(default_factory=dict)   # RECORDED column -> (n,) values (°C, mbar, %, rad)
    deleted: tuple[int, ...] = ()     # rows left out because the export marks them deleted

    @property
    def n(self) -> int:
        return len(self.name)


def decode(raw: bytes, where: str) -> str:
    """UTF-8 (a byte-order mark allowed), else Windows-1252, as tracker software on Windows writes."""
    if b"\0" in raw:
        raise GcalInputError(f"{where}: not a text file (it holds NUL bytes)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace")


def parse_column_map(text: str) -> dict[str, str]:
    """``"x=X_mm,y=Y_mm,z=Z_mm,name=Point"`` → ``{key: column}``; keys from :data:`MAP_KEYS`, x y z required."""
    out = {}
    for item in text.split(","):
        key, sep, column = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in MAP_KEYS or not column.strip():
            raise GcalInputError(f"--columns: {item.strip()[:40]!r} is not key=column with key one of "
                                 f"{', '.join(MAP_KEYS)}")
        if key in out:
            raise GcalInputError(f"--columns: {key} is given twice")
        out[key] = column.strip()
    missing = [k for k in ("x", "y", "z") if k not in out]
    if missing:
        raise GcalInputError(f"--columns: {', '.join(missing)} missing; x, y and z name the coordinate columns")
    for group in (("ux", "uy", "uz"), ("qw", "qx", "qy", "qz")):
        if 0 < sum(k in out for k in group) < len(group):
            raise GcalInputError(f"--columns: {', '.join(group)} must be given together")
    if "u" in out and "ux" in out:
        raise GcalInputError("--columns: give u (one uncertainty for every axis) or ux, uy, uz, not both")
    return out


def sniff_format(path: Path, where: str) -> str:
    """``leica``, ``sa`` or ``csv`` from the first line that is not a comment."""
    text = decode(read_input(path, where, MAX_EXPORT_BYTES), where)
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("//"):
            continue
        words = [w.lower() for w in re.split(r"[,;\s]+", line.strip()) if w]
        if words[0] == "collection":          # SpatialAnalyzer's header (its reader checks the rest)
            return "sa"
        if re.search(r"\[[^\]]*\]", line):    # units in brackets, as "X  [mm]": a Leica-style header
            return "leica"
        return "csv"
    raise GcalInputError(f"{where}: empty file")


@dataclass
class _Columns:
    """Which cell of a row holds each quantity, and its factor to SI (filled by a format's header reader)."""

    xyz: list                         # three (index, factor)
    u: list = field(default_factory=list)        # three (index, factor), or one for every axis
    quaternion: list = field(default_factory=list)   # four indices, (w, x, y, z)
    name: int | None = None
    time: int | None = None
    delete: int | None = None
    ambient: dict = field(default_factory=dict)  # RECORDED column -> index
    scale: dict = field(default_factory=dict)    # RECORDED column -> factor to its unit (the tilt's to rad)
    labels: list = field(default_factory=list)   # the header cells, for messages


def _table(where: str, cols: _Columns, rows: list[tuple[int, list[str]]]) -> PointTable:
    """A :class:`PointTable` of ``rows`` ``[(row number, cells)]`` read through ``cols``."""
    kept, deleted = [], []
    for r, cells in rows:
        if len(cells) != len(cols.labels):
            raise GcalInputError(f"{where} row {r}: {len(cells)} cells, the header has {len(cols.labels)}")
        mark = cells[cols.delete].strip().lower() if cols.delete is not None else ""
        (deleted if mark not in ("", "0", "false", "no") else kept).append((r, cells))
    if not kept:
        raise GcalInputError(f"{where}: no points")

    def cell(r, cells, j, factor=1.0, bound=MAX_COORDINATE, empty_ok=False):
        return number(cells[j], f"{where} row {r} column {cols.labels[j]!r}", bound=bound, empty_ok=empty_ok) * factor

    n = len(kept)
    pos, u95, quat, time = np.empty((n, 3)), np.full((n, 3), np.nan), np.full((n, 4), np.nan), np.full(n, np.nan)
    names, stamps, ambient = [], [], {k: np.full(n, np.nan) for k in cols.ambient}
    for i, (r, cells) in enumerate(kept):
        pos[i] = [cell(r, cells, j, f) for j, f in cols.xyz]
        if cols.u:
            u = [cell(r, cells, j, f, empty_ok=True) for j, f in cols.u]
            u95[i] = u * 3 if len(u) == 1 else u
        if cols.quaternion:
            quat[i] = [cell(r, cells, j, bound=1.01, empty_ok=True) for j in cols.quaternion]
        names.append(cells[cols.name].strip() if cols.name is not None else "")
        if cols.time is not None:
            time[i], text = parse_time(cells[cols.time], f"{where} row {r} column {cols.labels[cols.time]!r}")
            stamps.append(text)
        else:
            stamps.append("")
        for key, j in cols.ambient.items():
            ambient[key][i] = cell(r, cells, j, cols.scale.get(key, 1.0), bound=1e4, empty_ok=True)
    _check_points(where, [r for r, _ in kept], u95, quat, cols)
    return PointTable(where, np.array([r for r, _ in kept]), tuple(names), pos, u95, _unit(quat), time,
                      tuple(stamps), ambient, tuple(r for r, _ in deleted))


def _check_points(where, rows, u95, quat, cols: _Columns) -> None:
    """Uncertainties positive, given on every row or none; quaternions whole and of unit norm within 1e-4."""
    for values, what, labels in ((u95, "uncertainty", [cols.labels[j] for j, _ in cols.u]),
                                 (quat, "quaternion", [cols.labels[j] for j in cols.quaternion])):
        some = np.isfinite(values).any(axis=1)
        part = some & ~np.isfinite(values).all(axis=1)
        if part.any():
            raise GcalInputError(f"{where} row {rows[int(np.flatnonzero(part)[0])]}: {what} columns "
                                 f"{', '.join(map(repr, labels))} must be all given or all empty")
        if what == "uncertainty" and some.any() and not some.all():
            raise GcalInputError(f"{where} row {rows[int(np.flatnonzero(~some)[0])]}: no {what} "
                                 f"({', '.join(map(repr, labels))}) while other rows give one")
    bad = np.isfinite(u95) & ~(u95 > 0)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        label = cols.labels[cols.u[min(j, len(cols.u) - 1)][0]]
        raise GcalInputError(f"{where} row {rows[i]} column {label!r}: an uncertainty must be positive, "
                             f"got {u95[i, j]:g} m")
    norms = np.linalg.norm(quat, axis=1)
    bad = np.isfinite(norms) & (np.abs(norms - 1.0) > 1e-4)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise GcalInputError(f"{where} row {rows[i]}: quaternion "
                             f"{', '.join(repr(cols.labels[j]) for j in cols.quaternion)} has norm {norms[i]:.6g}, "
                             "not 1 (within 1e-4)")


def _unit(quat: np.ndarray) -> np.ndarray:
    """Quaternions normalised (the export rounds them), scalar ≥ 0; NaN rows stay NaN."""
    out = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return np.where(out[:, :1] < 0, -out, out)


def _csv_rows(text: str, where: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Header and ``[(row number, cells)]`` of a CSV text (comma or semicolon), blank rows skipped."""
    first = text.splitlines()[0] if text.strip() else ""
    delimiter = ";" if first.count(";") > first.count(",") else ","
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    try:
        header = next(reader)
        rows = [r for r in reader]
    except StopIteration:
        raise GcalInputError(f"{where}: empty file") from None
    except csv.Error as exc:
        raise GcalInputError(f"{where} line {reader.line_num}: not valid CSV ({exc})") from None
    numbered = [(i + 1, r) for i, r in enumerate(rows)]
    return header, [(i, r) for i, r in numbered if any(c.strip() for c in r)]


# --- the formats --------------------------------------------------------------------------------

_LEICA_AXES = ("x", "y", "z")


def read_leica(path: Path, scalar: str = "first") -> PointTable:
    """A Leica-style CSV export; ``scalar``: ``"first"`` (``Q0`` is the scalar, Leica's order) or ``"last"``."""
    where = f"points file {path}"
    header, rows = _csv_rows(decode(read_input(path, where, MAX_EXPORT_BYTES), where), where)
    if header and header[-1].strip() == "":          # a trailing separator: one more, empty, column
        header = header[:-1]
    # rows that end with a separator the header does not have: their last, empty, cell dropped
    rows = [(r, c[:-1] if len(c) == len(header) + 1 and not c[-1].strip() else c) for r, c in rows]
    names = [split_header(h) for h in header]
    seen = {}
    for j, (name, _) in enumerate(names):
        if name in seen:
            raise GcalInputError(f"{where}: columns {seen[name] + 1} and {j + 1} are both {header[j].strip()!r}")
        seen[name] = j
    missing = [a.upper() for a in _LEICA_AXES if a not in seen]
    if missing:
        raise GcalInputError(f"{where}: missing column {', '.join(missing)} (expected a header such as "
                             "'X  [mm],Y  [mm],Z  [mm],…')")
    label = [h.strip() for h in header]

    def length(name):
        j = seen[name]
        return j, length_factor(names[j][1], f"{where} column {label[j]!r}")

    cols = _Columns(xyz=[length(a) for a in _LEICA_AXES], labels=label)
    per_axis = [f"u(95) {a}" for a in _LEICA_AXES]
    if any(c in seen for c in per_axis):
        absent = [c for c in per_axis if c not in seen]
        if absent:
            raise GcalInputError(f"{where}: columns U(95) X, U(95) Y, U(95) Z must be given together "
                                 f"(missing {absent[0].upper()})")
        cols.u = [length(c) for c in per_axis]
    elif "u(95)" in seen:
        cols.u = [length("u(95)")]
    quat = [f"q{i}" for i in range(4)]
    if any(c in seen for c in quat):
        if not all(c in seen for c in quat):
            raise GcalInputError(f"{where}: columns Q0, Q1, Q2, Q3 must be given together")
        order = quat if scalar == "first" else quat[3:] + quat[:3]
        cols.quaternion = [seen[c] for c in order]
    cols.name, cols.time, cols.delete = seen.get("target"), seen.get("time stamp"), seen.get("delete")
    if "tilt" in seen:
        cols.ambient[TILT] = seen["tilt"]
        cols.scale[TILT] = angle_factor(names[seen["tilt"]][1], f"{where} column {label[seen['tilt']]!r}")
    for key, word in (("temperature_c", "temperature"), ("pressure_mbar", "pressure"), ("humidity_percent", "humidity")):
        if word in seen:
            check_ambient_unit(key, names[seen[word]][1], f"{where} column {label[seen[word]]!r}")
            cols.ambient[key] = seen[word]
    return _table(where, cols, rows)


_UNITS_LINE = re.compile(r"^\s*(?://)?\s*units?\s*[:=]\s*(\S+)\s*$", re.IGNORECASE)


def read_spatial_analyzer(path: Path, length_units: str | None = None) -> PointTable:
    """A SpatialAnalyzer ASCII point export; ``length_units`` when the file has no units line."""
    where = f"points file {path}"
    text = decode(read_input(path, where, MAX_EXPORT_BYTES), where)
    unit, header, rows = None, None, []
    for line in text.splitlines():
        found = _UNITS_LINE.match(line)
        if found:
            unit = found.group(1)
            continue
        if not line.strip() or line.lstrip().startswith("//"):
            continue
        cells = [c.strip() for c in (line.split(",") if "," in line else line.split())]
        if header is None:
            header = cells
        else:
            rows.append((len(rows) + 1, cells))
    if header is None:
        raise GcalInputError(f"{where}: no header line 'Collection Group Target X Y Z'")
    words = [h.lower() for h in header]
    if words[:6] != ["collection", "group", "target", "x", "y", "z"]:
        raise GcalInputError(f"{where}: the header starts {' '.join(header[:6])!r}; expected "
                             "'Collection Group Target X Y Z'")
    if unit is not None and length_units is not None and length_factor(unit, where) != length_factor(length_units, where):
        raise GcalInputError(f"{where}: its units line says {unit!r}, --length-units says {length_units!r}")
    if unit is None and length_units is None:
        raise GcalInputError(f"{where}: no units line (e.g. '// Units: Millimeters'); say the unit with --length-units")
    factor = length_factor(unit or length_units, f"{where} units")
    cols = _Columns(xyz=[(3, factor), (4, factor), (5, factor)], name=2, labels=header)
    if all(c in words for c in ("ux", "uy", "uz")):
        cols.u = [(words.index(c), factor) for c in ("ux", "uy", "uz")]
    elif "u" in words:
        cols.u = [(words.index("u"), factor)]
    return _table(where, cols, rows)


def read_mapped_csv(path: Path, column_map: dict[str, str], length_units: str | None) -> PointTable:
    """A plain CSV whose columns ``column_map`` names (:func:`parse_column_map`), lengths in ``length_units``."""
    where = f"points file {path}"
    if length_units is None:
        raise GcalInputError(f"{where}: a plain CSV export needs --length-units (mm, m or in)")
    factor = length_factor(length_units, "--length-units")
    header, rows = _csv_rows(decode(read_input(path, where, MAX_EXPORT_BYTES), where), where)
    label = [h.strip() for h in header]
    index = {}
    for key, column in column_map.items():
        if label.count(column) != 1:
            how = "no" if column not in label else "more than one"
            raise GcalInputError(f"{where}: --columns {key}={column}: the header has {how} column {column!r}")
        index[key] = label.index(column)
    cols = _Columns(xyz=[(index[a], factor) for a in "xyz"], labels=label, name=index.get("name"),
                    time=index.get("time"), ambient={k: index[k] for k in AMBIENT if k in index})
    if "ux" in index:
        cols.u = [(index[a], factor) for a in ("ux", "uy", "uz")]
    elif "u" in index:
        cols.u = [(index["u"], factor)]
    if "qw" in index:
        cols.quaternion = [index[a] for a in ("qw", "qx", "qy", "qz")]
    return _table(where, cols, rows)


def read_points(path, fmt: str = "auto", *, scalar: str = "first", length_units: str | None = None,
                column_map: dict | None = None) -> PointTable:
    """One export file in format ``fmt`` (``auto``: :func:`sniff_format`; a column map means ``csv``)."""
    path = Path(path)
    where = f"points file {path}"
    if fmt == "auto":
        fmt = "csv" if column_map else sniff_format(path, where)
    if fmt == "leica":
        return read_leica(path, scalar)
    if fmt == "sa":
        return read_spatial_analyzer(path, length_units)
    if not column_map:
        raise GcalInputError(f"{where}: not a Leica or SpatialAnalyzer export; for a plain CSV give --columns "
                             "(e.g. x=X,y=Y,z=Z,name=Point) and --length-units")
    return read_mapped_csv(path, column_map, length_units)
