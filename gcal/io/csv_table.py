"""Reading the CSV files of gcal (campaigns, plans, candidates): rows, columns and cells, with clear errors.

Every error is one :class:`GcalInputError` naming the file (``where``), the
row (1 = the first row after the header), the column and the value.
"""
import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.files import read_input
from gcal.text import check_printable, first_control

NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
NOT_FINITE = re.compile(r"[+-]?(nan|inf|infinity)", re.IGNORECASE)


def read_table(path: str | Path, where: str, max_bytes: int, max_rows: int) -> tuple[list[str], list[list[str]]]:
    """``(header, rows)`` of a UTF-8 CSV file (a byte-order mark is accepted); blank rows are skipped.

    Refuses a file that is missing, too large, binary, not UTF-8, not CSV,
    empty, or with more than ``max_rows`` rows.
    """
    raw = read_input(Path(path), where, max_bytes)
    if b"\0" in raw:
        raise GcalInputError(f"{where}: not a text file (it holds NUL bytes)")
    try:
        text = raw.decode("utf-8-sig")   # tolerate a spreadsheet's byte-order mark
    except UnicodeDecodeError as exc:
        raise GcalInputError(f"{where}: not a UTF-8 text file (byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(reader)]
        rows = []
        for r in reader:
            if any(cell.strip() for cell in r):
                rows.append(r)
                if len(rows) > max_rows:
                    raise GcalInputError(f"{where}: more than {max_rows} configurations")
    except StopIteration:
        raise GcalInputError(f"{where}: empty file") from None
    except csv.Error as exc:
        raise GcalInputError(f"{where} line {reader.line_num}: not valid CSV ({exc})") from None
    _check_text(header, rows, where)
    return header, rows


def _check_text(header, rows, where: str) -> None:
    """No control character (a line break inside a quoted cell, say) in a column name or a cell."""
    for j, h in enumerate(header):
        check_printable(h, f"{where} header, column {j + 1}")
    for i, r in enumerate(rows):
        if len(r) != len(header):
            continue                  # check_rows names the row by its count of cells, the likelier mistake
        for j, cell in enumerate(r):
            if first_control(cell.strip(" \t")) is not None:
                check_printable(cell.strip(" \t"), f"{where} row {i + 1}, column {header[j][:40]!r}")


def check_columns(header, required, where: str, why: str = "") -> None:
    """Every ``required`` column present (``why`` is added to the message), none given twice."""
    missing = [c for c in required if c not in header]
    if missing:
        raise GcalInputError(f"{where}: missing column {', '.join(repr(c) for c in missing)}"
                             + (f" ({why})" if why else ""))
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise GcalInputError(f"{where}: duplicate column {', '.join(repr(c) for c in dupes)}")


def check_rows(header, rows, where: str) -> dict[str, int]:
    """At least one row, each with as many cells as the header; returns ``{column: index}``."""
    if not rows:
        raise GcalInputError(f"{where}: no configurations")
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise GcalInputError(f"{where} row {i + 1}: {len(r)} cells, header has {len(header)}")
    return {h: j for j, h in enumerate(header)}


def numbers(rows, col: dict, names, where: str, bound=lambda name: math.inf, unit=lambda name: "",
            required: str | None = None) -> np.ndarray:
    """``(len(rows), len(names))`` floats of the columns ``names``; NaN for an empty cell or an absent column.

    A cell must be a plain decimal number within ``±bound(name)`` (in
    ``unit(name)``). ``required``: empty cells are refused, with this reason
    (e.g. ``"leg readings are required on every row"``).
    """
    out = np.full((len(rows), len(names)), np.nan)
    for j, name in enumerate(names):
        if name not in col:
            continue
        limit, u = bound(name), unit(name)
        shown_unit = f" {u}" if u else ""
        for i, r in enumerate(rows):
            cell = r[col[name]].strip()
            if cell == "":
                if required:
                    raise GcalInputError(f"{where} row {i + 1}: empty {name!r}; {required}")
                continue
            if NOT_FINITE.fullmatch(cell):
                raise GcalInputError(f"{where} row {i + 1}: {name!r} is {cell!r}; measurements must be finite "
                                     "(leave the cell empty for 'not measured')")
            if not NUMBER.fullmatch(cell):
                raise GcalInputError(f"{where} row {i + 1}: {name!r} is not a number: {show_cell(cell)}")
            value = float(cell)
            if not abs(value) <= limit:
                raise GcalInputError(f"{where} row {i + 1}: {name!r} is {show_cell(cell)}{shown_unit}; no robot "
                                     f"gives that (expected within ±{limit:.4g}{shown_unit})")
            out[i, j] = value
    return out


def all_or_none(values: np.ndarray, names, where: str) -> None:
    """Refuse a row that gives some of the columns ``names`` but not all (``values`` ``(n, k)``, NaN = empty)."""
    part = np.isfinite(values).any(axis=1) & ~np.isfinite(values).all(axis=1)
    if part.any():
        i = int(np.flatnonzero(part)[0])
        raise GcalInputError(f"{where} row {i + 1}: {', '.join(names)} must be given together")


def unit_quaternions(quat: np.ndarray, names, where: str) -> None:
    """Refuse a row whose quaternion ``(n, 4)`` (where given) is not of unit norm."""
    norms = np.linalg.norm(quat, axis=1)
    bad = np.isfinite(norms) & (np.abs(norms - 1.0) > 1e-6)
    if bad.any():
        raise GcalInputError(f"{where} row {int(np.flatnonzero(bad)[0]) + 1}: quaternion {', '.join(names)} is not "
                             f"unit (norm {norms[bad][0]:.6g})")


def show_cell(cell: str) -> str:
    """A cell for a message: quoted, and cut short if long."""
    return repr(cell) if len(cell) <= 40 else repr(cell[:37] + "...") + f" ({len(cell)} characters)"
