"""The CSV reader and writer: the same cells as Python's csv module, numbers that read back exactly."""
import csv
import io
import itertools
import math
import re

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest

from gcal.io.csv_table import (CONTROL, Table, _may_hold_control, _parse, check_rows, csv_text, integers, numbers,
                               read_table)
from gcal.errors import GcalInputError
from gcal.text import first_control

WHERE = "test file"


def table_of(tmp_path, text, name="t.csv"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    table = read_table(path, WHERE, 2**20, 10_000)
    check_rows(table, WHERE)
    return table


def csv_module_rows(text):
    """What Python's csv module makes of ``text``: header and non-blank rows (the reference)."""
    rows = list(csv.reader(io.StringIO(text.removeprefix("\ufeff"), newline="")))
    return [h.strip() for h in rows[0]], [r for r in rows[1:] if any(c.strip() for c in r)]


@pytest.mark.parametrize("text", [
    "a,b,c\n1,2,3\n4,5,6\n",
    "a,b,c\r\n1,2,3\r\n4,5,6",                            # CRLF, no final line break
    "\ufeffa, b ,c\n1,2,3\n\n,,\n  ,\t, \n4,5,6\n\n",      # byte-order mark, blank rows of any length
    'a,b,c\n1,"x,y",3\n"4",5,"say ""hi"""\n',             # quoted cells
    'a,b,c\n1,"two, three",3\n',                          # a comma inside a quoted cell
    "a,b\n\t1\t, 2 \n",                                   # tabs and spaces around a cell
    '"a","b","c"\n1,2,3\n',                               # a quoted header
    "a,b,c\r1,2,3\r4,5,6\r",                              # old Mac line ends
])
def test_cells_are_those_of_the_csv_module(tmp_path, text):
    table = table_of(tmp_path, text)
    header, rows = csv_module_rows(text)
    assert table.header == header and table.n == len(rows)
    for j, name in enumerate(header):
        assert table.raw(name) == [r[j] for r in rows]
        assert table.text(name) == [r[j].strip() for r in rows]


CONTROL_TAIL = "names and free text must be printable, on one line"


@pytest.mark.parametrize("text, message", [
    ('a,b,c\n1,"two\nlines",3\n', "row 1, column 'b': contains a line feed (U+000A) at character 4"),
    ("a,b\n1,2\n3,x\ty\n", "row 2, column 'b': contains a tab (U+0009) at character 2"),
    ("a,b\n1,2\u2028\n", "row 1, column 'b': contains a control character (U+2028) at character 2"),
    ("a,b\n1,\x1b[2J\n\x07,2\n", "row 1, column 'b': contains an escape (U+001B) at character 1"),
    ("a,b\n1,2\nx\x7f,2\n", "row 2, column 'a': contains a control character (U+007F) at character 2"),
    ("a,b\x0cc\n1,2\n", "header, column 2: contains a control character (U+000C) at character 2"),
])
@pytest.mark.parametrize("quoted", [False, True])      # read by pyarrow, or (a quoted header) by the csv module
def test_a_control_character_is_refused_naming_row_and_column(tmp_path, text, message, quoted):
    if quoted:
        head, _, body = text.partition("\n")
        text = ",".join(f'"{h}"' for h in head.split(",")) + "\n" + body
    with pytest.raises(GcalInputError) as exc:
        table_of(tmp_path, text)
    assert str(exc.value) == f"{WHERE} {message}; {CONTROL_TAIL}"


def test_the_fast_control_checks_agree_with_gcal_text_on_every_character():
    chars = [chr(c) for c in range(0x10000) if not 0xD800 <= c <= 0xDFFF]      # a lone surrogate is no UTF-8
    refused = [first_control(ch) is not None for ch in chars]
    flagged = pc.match_substring_regex(pa.array(chars), CONTROL).to_pylist()
    assert flagged == refused and sum(refused) == 67        # C0, DEL, C1, U+2028, U+2029
    # The byte scan flags every control character but the line ends (a quote: maybe a line end inside a cell).
    scanned = [_may_hold_control(f"a,b\n1,x{ch}y\n".encode()) for ch in chars]
    assert scanned == [r and ch not in "\n\r" or ch == '"' for ch, r in zip(chars, refused)]


@pytest.mark.parametrize("text, message", [
    ("a,b,c\n1,2,3\n4,5\n", "test file row 2: 2 cells, header has 3"),
    ("a,b,c\n1,2,3\n\n4,5,6,7\n", "test file row 2: 4 cells, header has 3"),
    ("a,b,c\n\n  \n", "test file: no configurations"),
    ("", "test file: empty file"),
])
def test_a_bad_structure_names_the_row(tmp_path, text, message):
    with pytest.raises(GcalInputError) as exc:
        table_of(tmp_path, text)
    assert str(exc.value) == message


def test_numbers_are_parsed_as_python_parses_them(tmp_path):
    cells = ["0.1", "-2", "+.5", "5.", "1e-300", "4.9e-324", "1.7976931348623157e308", "-0", "00012.50",
             "0.30000000000000004", "123456789012345678901234567890", ""]
    table = table_of(tmp_path, "x,y\n" + "".join(f"{c},1\n" for c in cells))
    got = numbers(table, ("x", "y", "absent"), WHERE)
    expected = [float(c) if c else math.nan for c in cells]
    np.testing.assert_array_equal(got[:, 0], expected)     # bit for bit (NaN where empty)
    assert np.signbit(got[cells.index("-0"), 0])
    assert np.all(got[:, 1] == 1) and np.all(np.isnan(got[:, 2]))


@pytest.mark.parametrize("cell, message", [
    ("abc", "test file row 2: 'x' is not a number: 'abc'"),
    ("1e5x", "test file row 2: 'x' is not a number: '1e5x'"),
    ("0x10", "test file row 2: 'x' is not a number: '0x10'"),
    ("1_000", "test file row 2: 'x' is not a number: '1_000'"),
    ("nan", "test file row 2: 'x' is 'nan'; measurements must be finite (leave the cell empty for 'not measured')"),
    ("-Infinity", "test file row 2: 'x' is '-Infinity'; measurements must be finite (leave the cell empty for "
                  "'not measured')"),
    ("3", "test file row 2: 'x' is '3' m; no robot gives that (expected within ±2 m)"),
    ("1e999", "test file row 2: 'x' is '1e999' m; no robot gives that (expected within ±2 m)"),
    ("", "test file row 2: empty 'x'; needed here"),
])
def test_the_first_bad_cell_is_named(tmp_path, cell, message):
    table = table_of(tmp_path, f"y,x\nz,1\n1,{cell}\n2,also bad\n")
    with pytest.raises(GcalInputError) as exc:
        numbers(table, ("x",), WHERE, bound=lambda name: 2.0, unit=lambda name: "m", required="needed here")
    assert str(exc.value) == message


def test_integers(tmp_path):
    table = table_of(tmp_path, "k,v\n1,7\n2,\n3, 0012 \n")
    assert integers(table, "v", WHERE, 100).tolist() == [7, -1, 12]
    for bad in ("-1", "1.0", "101", "12345678901"):
        table = table_of(tmp_path, f"k,v\n1,7\n2,{bad}\n")
        with pytest.raises(GcalInputError, match=r"^test file row 2: 'v' must be an integer in 0…100, got "):
            integers(table, "v", WHERE, 100)


def test_written_numbers_read_back_exactly(tmp_path):
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(size=500), rng.normal(size=200) * 1e-7, 10.0 ** rng.uniform(-300, 300, 300),
                        [0.0, -0.0, 5e-324, 1.7976931348623157e308, 0.1, 1e16, 1e-5, np.nan, np.inf]])
    text = csv_text({"x": x, "label": [f"r{k}" for k in range(len(x))]})
    table = table_of(tmp_path, text)
    back = numbers(table, ("x",), WHERE)[:, 0]
    finite = np.isfinite(x)
    assert np.array_equal(back[finite], x[finite]) and np.all(np.isnan(back[~finite]))
    assert np.array_equal(np.signbit(back[finite]), np.signbit(x[finite]))
    assert table.raw("label") == [f"r{k}" for k in range(len(x))]


def test_written_text_is_quoted_as_the_csv_module_quotes_it(tmp_path):
    labels = ["plain", "a,b", 'say "hi"', "two\nlines", " padded ", ""]
    text = csv_text({"label": labels, "x": np.arange(len(labels), dtype=float)})
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["label", "x"])
    writer.writerows([[s, str(k)] for k, s in enumerate(labels)])
    assert text == out.getvalue()
    # A line break is written quoted, so that the file stays CSV; reading refuses it (no control characters).
    with pytest.raises(GcalInputError, match=r"^test file row 4, column 'label': contains a line feed"):
        table_of(tmp_path, text)
    printable = [s for s in labels if "\n" not in s]
    text = csv_text({"label": printable, "x": np.arange(len(printable), dtype=float)})
    assert table_of(tmp_path, text).raw("label") == printable
    # A carriage return is quoted too (the csv module, ending lines in \n, would not: the file would not be CSV).
    text = csv_text({"label": ["cr\rhere", "x"]})
    assert text == 'label\n"cr\rhere"\nx\n'
    with pytest.raises(GcalInputError, match=r"^test file row 1, column 'label': contains a carriage return"):
        table_of(tmp_path, text)


def test_an_empty_column_set_writes_the_header_only():
    assert csv_text({"a": np.empty(0), "b": []}) == "a,b\n"


def test_a_cell_is_a_number_exactly_when_the_pattern_says_so():
    # Every string of up to four characters from digits, signs, point, exponent, space and two letters
    # (11110 strings): accepted with float()'s value exactly where the reference pattern (ASCII digits)
    # matches, and not a number everywhere else, whether or not the column also holds good numbers.
    pattern = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", re.ASCII)
    alphabet = "01+-.eE xn"
    strings = ["".join(p) for n in range(1, 5) for p in itertools.product(alphabet, repeat=n)]
    strings = sorted({s.strip() for s in strings} - {""})
    good = [s for s in strings if pattern.fullmatch(s)]
    table = Table(header=["x"], columns=[pa.array(good)])
    assert numbers(table, ("x",), WHERE).ravel().tolist() == [float(s) for s in good]
    bad = sorted(set(strings) - set(good))
    for cells in (bad, good[:50] + bad):
        number, empty, _ = _parse(pa.array(cells))
        assert not (number | empty)[-len(bad):].any() and number[:-len(bad)].all()
    with pytest.raises(GcalInputError, match=r"^test file row 2: 'x' is "):
        numbers(Table(header=["x"], columns=[pa.array(["1", "1e"])]), ("x",), WHERE)
