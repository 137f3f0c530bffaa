"""Reading and writing the CSV files of gcal (campaigns, plans, candidates), with clear errors.

Files are parsed by pyarrow's CSV reader (in C), every column as text, and
checked column by column with pyarrow's compute kernels: no Python loop over
the cells. Every error is one :class:`GcalInputError` naming the file
(``where``), the row (1 = the first row after the header), the column and the
value. A file the fast reader does not take as it comes (a quoted or empty
header line, a row with the wrong number of cells, a quote it reads
differently) is read again by Python's :mod:`csv` module, the reference for
what the files mean, so that the message names the same row as before.

pyarrow is imported on first use: a command that reads no CSV file does not
pay for it.
"""
import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.files import read_input
from gcal.text import check_printable, first_control

# The cells gcal takes as numbers, and the non-finite spellings it refuses with their own message
# (RE2 syntax, applied to whole cells after trimming white space).
NUMBER = r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$"
NOT_FINITE = r"^[+-]?(nan|inf|infinity)$"
# The characters gcal.text.first_control refuses (Unicode Cc, Zl, Zp; a lone surrogate is no UTF-8 at all).
CONTROL = r"[\x00-\x1f\x7f-\x9f\x{2028}\x{2029}]"


@dataclass(frozen=True)
class Table:
    """The cells of a CSV file, as text: ``header`` and one column of ``n`` cells per header entry.

    ``columns`` holds pyarrow string arrays (blank rows already dropped);
    ``rows`` is set instead when the file was read row by row by the csv
    module, whose rows :func:`check_rows` checks and turns into columns.
    """

    header: list            # column names, white space trimmed
    columns: list | None    # pyarrow.StringArray per header entry (None until check_rows for `rows`)
    rows: list | None = None  # list of lists of str, from the csv module
    _trimmed: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n(self) -> int:
        return len(self.rows) if self.columns is None else (len(self.columns[0]) if self.columns else 0)

    def column(self, name: str):
        """The cells of column ``name`` (its last occurrence), white space trimmed: a pyarrow string array."""
        j = len(self.header) - 1 - self.header[::-1].index(name)
        if j not in self._trimmed:
            import pyarrow.compute as pc
            self._trimmed[j] = pc.utf8_trim_whitespace(self.columns[j])
        return self._trimmed[j]

    def text(self, name: str) -> list[str]:
        """The cells of column ``name``, white space trimmed, as Python strings."""
        return self.column(name).to_pylist()

    def raw(self, name: str) -> list[str]:
        """The cells of column ``name`` exactly as the file has them."""
        return self.columns[len(self.header) - 1 - self.header[::-1].index(name)].to_pylist()


def read_table(path: str | Path, where: str, max_bytes: int, max_rows: int) -> Table:
    """The :class:`Table` of a UTF-8 CSV file (a byte-order mark is accepted); blank rows are skipped.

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
    if text == "":
        raise GcalInputError(f"{where}: empty file")
    body = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw
    first = body[:_line_end(body)]
    table = None
    if first.strip() and b'"' not in first:
        header = [h.strip() for h in first.decode("utf-8").split(",")]
        table = _arrow_table(body, header)
    if table is None:
        table = _csv_table(text, where, max_rows)
    if table.n > max_rows:
        raise GcalInputError(f"{where}: more than {max_rows} configurations")
    _check_text(table, where, _may_hold_control(body))
    return table


def _line_end(data: bytes) -> int:
    """Where the first line of ``data`` ends (its first \\n or \\r, or its length)."""
    newline = data.find(b"\n")
    newline = len(data) if newline < 0 else newline
    cr = data.find(b"\r", 0, newline)
    return newline if cr < 0 else cr


def _arrow_table(body: bytes, header: list) -> Table | None:
    """The rows after the header line, parsed by pyarrow; None where the csv module must decide."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.csv as pcsv
    names = [f"c{j}" for j in range(len(header))]
    irregular = []

    def on_invalid_row(row):            # a row of another length: fine if blank (skipped), else for csv
        if any(cell.strip() for line in csv.reader(io.StringIO(row.text, newline="")) for cell in line):
            irregular.append(row)
            return "error"
        return "skip"

    try:
        parsed = pcsv.read_csv(
            pa.py_buffer(body),
            read_options=pcsv.ReadOptions(column_names=names, skip_rows=1),
            parse_options=pcsv.ParseOptions(invalid_row_handler=on_invalid_row),
            convert_options=pcsv.ConvertOptions(column_types={c: pa.string() for c in names},
                                                strings_can_be_null=False, quoted_strings_can_be_null=False))
    except (pa.ArrowInvalid, UnicodeDecodeError):
        return None
    if irregular:
        return None
    columns = [parsed.column(c).combine_chunks() for c in names]
    limit = csv.field_size_limit()      # the csv module refuses longer cells: let it word the message
    if any((pc.max(pc.binary_length(c)).as_py() or 0) > limit for c in columns):
        return None
    trimmed = [pc.utf8_trim_whitespace(c) for c in columns]
    blank = None                        # rows whose every cell is white space: skipped, as the csv route does
    for t in trimmed:
        blank = pc.equal(t, "") if blank is None else pc.and_(blank, pc.equal(t, ""))
    if blank is not None and pc.any(blank).as_py():
        keep = pc.invert(blank)
        columns, trimmed = [pc.filter(c, keep) for c in columns], [pc.filter(t, keep) for t in trimmed]
    return Table(header=header, columns=columns, _trimmed=dict(enumerate(trimmed)))


def _csv_table(text: str, where: str, max_rows: int) -> Table:
    """The file read row by row by the csv module (rows of any length; :func:`check_rows` checks them)."""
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
    return Table(header=header, columns=None, rows=rows)


def _may_hold_control(body: bytes) -> bool:
    """Whether a cell of the file ``body`` may hold a control character: False only when none can.

    A file with no quote (so no line break inside a cell) and none of the
    bytes of a control character but its line ends is clean; numpy decides
    that in one pass over the bytes, far faster than a regular expression
    over every cell.
    """
    if b'"' in body:
        return True
    a = np.frombuffer(body, dtype=np.uint8)
    if ((a < 0x20) & (a != 0x0A) & (a != 0x0D)).any() or (a == 0x7F).any():
        return True
    c2 = np.flatnonzero(a[:-1] == 0xC2)                 # U+0080…U+009F: C2 80…C2 9F in UTF-8
    if c2.size and ((a[c2 + 1] >= 0x80) & (a[c2 + 1] <= 0x9F)).any():
        return True
    e2 = np.flatnonzero(a[:-2] == 0xE2)                 # U+2028, U+2029: E2 80 A8, E2 80 A9
    return bool(e2.size and ((a[e2 + 1] == 0x80) & ((a[e2 + 2] == 0xA8) | (a[e2 + 2] == 0xA9))).any())


def _check_text(table: Table, where: str, cells: bool = True) -> None:
    """No control character (a line break inside a quoted cell, say) in a column name or a cell.

    A cell is checked with its spaces and tabs trimmed (a tab around a number
    is padding), and only when ``cells`` (:func:`_may_hold_control` of the
    file). pyarrow's regular expression flags the columns that hold a
    control character anywhere; only those are trimmed and matched again, and
    the first bad cell in reading order (row by row) is named.
    """
    header = table.header
    for j, h in enumerate(header):
        check_printable(h, f"{where} header, column {j + 1}")
    if not cells:
        return
    if table.columns is None:           # read by the csv module: rows of another length are left to check_rows
        for i, r in enumerate(table.rows):
            if len(r) == len(header):
                for j, cell in enumerate(r):
                    if first_control(cell.strip(" \t")) is not None:
                        check_printable(cell.strip(" \t"), f"{where} row {i + 1}, column {header[j][:40]!r}")
        return
    import pyarrow.compute as pc
    first = None                        # (row, column) of the first bad cell
    for j, cells in enumerate(table.columns):
        if not pc.any(pc.match_substring_regex(cells, CONTROL)).as_py():
            continue
        bad = _flags(pc.match_substring_regex(pc.utf8_trim(cells, " \t"), CONTROL))
        if bad.any() and (first is None or int(np.flatnonzero(bad)[0]) < first[0]):
            first = (int(np.flatnonzero(bad)[0]), j)
    if first is not None:
        i, j = first
        check_printable(table.columns[j][i].as_py().strip(" \t"), f"{where} row {i + 1}, column {header[j][:40]!r}")


def check_columns(header, required, where: str, why: str = "") -> None:
    """Every ``required`` column present (``why`` is added to the message), none given twice."""
    missing = [c for c in required if c not in header]
    if missing:
        raise GcalInputError(f"{where}: missing column {', '.join(repr(c) for c in missing)}"
                             + (f" ({why})" if why else ""))
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise GcalInputError(f"{where}: duplicate column {', '.join(repr(c) for c in dupes)}")


def check_rows(table: Table, where: str) -> dict[str, int]:
    """At least one row, each with as many cells as the header; returns ``{column: index}``."""
    if table.n == 0:
        raise GcalInputError(f"{where}: no configurations")
    if table.columns is None:
        header = table.header
        for i, r in enumerate(table.rows):
            if len(r) != len(header):
                raise GcalInputError(f"{where} row {i + 1}: {len(r)} cells, header has {len(header)}")
        import pyarrow as pa
        object.__setattr__(table, "columns", [pa.array(list(c), type=pa.string()) for c in zip(*table.rows)])
    return {h: j for j, h in enumerate(table.header)}


def numbers(table: Table, names, where: str, bound=lambda name: math.inf, unit=lambda name: "",
            required: str | None = None) -> np.ndarray:
    """``(table.n, len(names))`` floats of the columns ``names``; NaN for an empty cell or an absent column.

    A cell must be a plain decimal number within ``±bound(name)`` (in
    ``unit(name)``). ``required``: empty cells are refused, with this reason
    (e.g. ``"leg readings are required on every row"``). The first bad cell
    of the first column that has one is reported.
    """
    import pyarrow.compute as pc
    out = np.full((table.n, len(names)), np.nan)
    for j, name in enumerate(names):
        if name not in table.header:
            continue
        cells = table.column(name)
        number, empty, values = _parse(cells)
        limit = bound(name)
        with np.errstate(invalid="ignore"):
            outside = number & ~(np.abs(values) <= limit)
        bad = (empty & bool(required)) | (~number & ~empty) | outside
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise _cell_error(where, i, name, cells[i].as_py(), required, limit, unit(name))
        out[number, j] = values[number]
    return out


def integers(table: Table, name: str, where: str, largest: int) -> np.ndarray:
    """``(table.n,)`` integers 0…``largest`` of column ``name`` (at most ten digits), -1 for an empty cell."""
    import pyarrow as pa
    import pyarrow.compute as pc
    cells = table.column(name)
    empty = _flags(pc.equal(cells, ""))
    digits = _flags(pc.match_substring_regex(cells, r"^[0-9]{1,10}$"))
    values = pc.cast(pc.if_else(pa.array(digits), cells, "0"), pa.int64()).to_numpy(zero_copy_only=False)
    bad = ~empty & (~digits | (values > largest))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise GcalInputError(f"{where} row {i + 1}: {name!r} must be an integer in 0…{largest}, "
                             f"got {show_cell(cells[i].as_py())}")
    return np.where(digits, values, -1)


def _parse(cells) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(number, empty, values)`` of trimmed cells: which are numbers, which empty, and the float64 values.

    The usual column is cast in one pass (empty cells as "0"): the cells
    pyarrow's parser reads as finite numbers are exactly those
    :data:`NUMBER` matches (tests/test_csv_table.py checks every short
    string of digits, signs, points, exponents and letters), so where the
    cast succeeds with finite values only, every non-empty cell is a
    number. Otherwise (a cell that is no number, a non-finite spelling, a
    number too large for a double) the regular expression decides cell by
    cell.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    is_empty = pc.equal(cells, "")
    empty = _flags(is_empty)
    try:
        values = pc.cast(pc.if_else(is_empty, "0", cells), pa.float64()).to_numpy(zero_copy_only=False)
        if np.isfinite(values).all():
            return ~empty, empty, values
    except pa.ArrowInvalid:
        pass
    is_number = pc.match_substring_regex(cells, NUMBER)
    return _flags(is_number), empty, _floats(pc.if_else(is_number, cells, "nan"))


def _floats(cells) -> np.ndarray:
    """The float64 values of cells that are all numbers (or "nan"), each the double nearest its decimal."""
    import pyarrow as pa
    import pyarrow.compute as pc
    try:
        return pc.cast(cells, pa.float64()).to_numpy(zero_copy_only=False)
    except pa.ArrowInvalid:         # a spelling pyarrow's parser refuses and Python's accepts: Python decides
        return np.array([float(c) for c in cells.to_pylist()])


def _flags(array) -> np.ndarray:
    return array.to_numpy(zero_copy_only=False).astype(bool)


def _cell_error(where: str, i: int, name: str, cell: str, required, limit: float, u: str) -> GcalInputError:
    """The message of a bad cell (row ``i`` + 1 of column ``name``), in the order the checks are made."""
    import pyarrow as pa
    import pyarrow.compute as pc
    shown_unit = f" {u}" if u else ""
    if cell == "":
        return GcalInputError(f"{where} row {i + 1}: empty {name!r}; {required}")
    if pc.match_substring_regex(pa.array([cell]), NOT_FINITE, ignore_case=True)[0].as_py():
        return GcalInputError(f"{where} row {i + 1}: {name!r} is {cell!r}; measurements must be finite "
                              "(leave the cell empty for 'not measured')")
    if not pc.match_substring_regex(pa.array([cell]), NUMBER)[0].as_py():
        return GcalInputError(f"{where} row {i + 1}: {name!r} is not a number: {show_cell(cell)}")
    return GcalInputError(f"{where} row {i + 1}: {name!r} is {show_cell(cell)}{shown_unit}; no robot "
                          f"gives that (expected within ±{limit:.4g}{shown_unit})")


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


# --- writing ----------------------------------------------------------------------------------------

def csv_text(columns: dict) -> str:
    """CSV text of ``{name: cells}``: float arrays (NaN or ±inf: an empty cell) or strings, all of one length.

    Floats are written as the shortest decimal that reads back to the same
    double (pyarrow's formatting: ``0.00001``, ``123456``, ``1.2345e+17``);
    strings are quoted where the csv module would quote them (a comma, a
    quote or a line break inside). Lines end in ``\\n``; the header is the
    first line.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    cells = []
    for values in columns.values():
        if isinstance(values, np.ndarray) and values.dtype.kind == "f":
            values = np.ascontiguousarray(values, dtype=np.float64)
            text = pc.cast(pa.array(values, mask=~np.isfinite(values)), pa.string())
            cells.append(pc.fill_null(text, ""))
        else:
            cells.append(_quoted(pa.array(list(values), type=pa.string())))
    head = io.StringIO()
    csv.writer(head, lineterminator="\n").writerow(list(columns))
    if not cells or len(cells[0]) == 0:
        return head.getvalue()
    lines = pc.binary_join_element_wise(*cells, ",") if len(cells) > 1 else cells[0]
    body = pc.binary_join(pa.ListArray.from_arrays(pa.array([0, len(lines)], type=pa.int32()), lines), "\n")
    return head.getvalue() + body[0].as_py() + "\n"


def _quoted(text):
    """String cells quoted as the csv module's minimal quoting does: where a comma, quote or line break is inside."""
    import pyarrow.compute as pc
    needs = pc.match_substring_regex(text, r'[,"\r\n]')
    escaped = pc.binary_join_element_wise('"', pc.replace_substring(text, '"', '""'), '"', "")
    return pc.if_else(needs, escaped, text)
