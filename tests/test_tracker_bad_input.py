"""Malformed exports, readings and pairings: one line naming the file, the row and the column; exit 2; nothing written.

Each case starts from good files (a Leica-style export, a SpatialAnalyzer
export and the readings of one simulated campaign, which import cleanly:
checked first) and breaks one thing.
"""
import csv
import io

import pytest

from gcal.cli import main
from gcal.model.robot import TABLE_1
from gcal.tracker_samples import leica_export, readings_csv, sa_export, simulate_tracker_campaign

N = 12
X, UX, UY, Q0, TARGET, TEMP, TIME, DELETE = 0, 4, 5, 8, 13, 14, 17, 19


@pytest.fixture(scope="module")
def good():
    campaign, _ = simulate_tracker_campaign(TABLE_1, N, seed=9)
    return (list(csv.reader(io.StringIO(leica_export(campaign, decimals=4)))),
            list(csv.reader(io.StringIO(readings_csv(campaign)))), sa_export(campaign).splitlines())


def _write(path, rows):
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    path.write_text(out.getvalue(), encoding="utf-8")


def _cell(row, col, value):
    def change(leica, readings, sa):
        leica[row][col] = value
    return change


def _readings(row, col, value):
    def change(leica, readings, sa):
        readings[row][col] = value
    return change


def _quaternion(row, values):
    def change(leica, readings, sa):
        for r in range(1, N + 1):
            leica[r][Q0:Q0 + 4] = ["1", "0", "0", "0"]
        leica[row][Q0:Q0 + 4] = values
    return change


def _drop_column(rows_of, col):
    def change(leica, readings, sa):
        for r in (leica if rows_of == "leica" else readings):
            del r[col]
    return change


def _sa(fn):
    def change(leica, readings, sa):
        sa[:] = fn(sa)
    return change


def _append_reading(leica, readings, sa):
    readings.append(list(readings[-1]))
    readings[-1][0] = str(N + 1)


LEICA, READINGS, SA = "leica.csv", "readings.csv", "sa.txt"
CASES = {
    # --- the Leica-style export: header and units
    "no Z column": (_drop_column("leica", 2), [], LEICA, ["missing column Z"]),
    "a length in feet": (_cell(0, X, "X  [ft]"), [], LEICA, ["column 'X [ft]'", "unit 'ft'"]),
    "a coordinate without a unit": (_cell(0, 1, "Y"), [], LEICA, ["column 'Y'", "no unit"]),
    "a tilt in grad": (_cell(0, 7, "Tilt  [grad]"), [], LEICA, ["column 'Tilt [grad]'", "an angle in deg or rad"]),
    "X given twice": (_cell(0, 1, "X  [mm]"), [], LEICA, ["both 'X [mm]'"]),
    "a temperature in °F": (_cell(0, TEMP, "Temperature  [°F]"), [], LEICA, ["column 'Temperature [°F]'", "°F"]),
    "a pressure in kPa": (_cell(0, 15, "Pressure  [kPa]"), [], LEICA, ["column 'Pressure [kPa]'", "kPa"]),
    "U(95) X without Y and Z": (lambda l, r, s: [row.__delitem__(UY) for row in l], [], LEICA,
                                ["U(95) X, U(95) Y, U(95) Z", "together"]),
    "Q0 without Q1…Q3": (lambda l, r, s: [row.__delitem__(Q0 + 1) for row in l], [], LEICA,
                         ["Q0, Q1, Q2, Q3", "together"]),
    # --- the Leica-style export: cells
    "X not a number": (_cell(3, X, "12,5"), [], LEICA, ["row 3", "column 'X [mm]'", "not a number"]),
    "X is nan": (_cell(2, X, "nan"), [], LEICA, ["row 2", "column 'X [mm]'", "finite"]),
    "X is inf": (_cell(2, X, "-inf"), [], LEICA, ["row 2", "column 'X [mm]'", "finite"]),
    "X empty": (_cell(4, X, ""), [], LEICA, ["row 4", "column 'X [mm]'", "empty"]),
    "X a thousand km away": (_cell(5, X, "1e12"), [], LEICA, ["row 5", "column 'X [mm]'", "out of range"]),
    "a negative U(95)": (_cell(5, UX, "-0.01"), [], LEICA, ["row 5", "column 'U(95) X [mm]'", "positive"]),
    "a zero U(95)": (_cell(6, UX, "0"), [], LEICA, ["row 6", "column 'U(95) X [mm]'", "positive"]),
    "U(95) Y empty beside X": (_cell(2, UY, ""), [], LEICA, ["row 2", "'U(95) Y [mm]'", "all given or all empty"]),
    "no U(95) on one row": (lambda l, r, s: l[7].__setitem__(slice(UX, UX + 3), ["", "", ""]), [], LEICA,
                            ["row 7", "no uncertainty"]),
    "a U(95) of half a metre": (lambda l, r, s: l[3].__setitem__(slice(UX, UX + 3), ["500"] * 3), [], LEICA,
                                ["row 3", "σ = U(95)/k", "outside"]),
    "a quaternion not of unit norm": (_quaternion(2, ["1", "0.1", "0", "0"]), [], LEICA, ["row 2", "Q0", "norm"]),
    "a quaternion half given": (_quaternion(4, ["1", "", "", ""]), [], LEICA, ["row 4", "'Q1'", "all given or all empty"]),
    "a garbled time stamp": (_cell(3, TIME, "'32.13.2026 25:61:00"), [], LEICA,
                             ["row 3", "column 'Time Stamp'", "not a time stamp"]),
    "a time stamp with a zone": (_cell(3, TIME, "2026-03-10T09:00:00+01:00"), [], LEICA,
                                 ["row 3", "column 'Time Stamp'", "time zone"]),
    "an empty time stamp": (_cell(6, TIME, ""), [], LEICA, ["row 6", "column 'Time Stamp'", "empty time stamp"]),
    "a short row": (lambda l, r, s: l[5].__delitem__(slice(10, 20)), [], LEICA, ["row 5", "cells"]),
    "every point deleted": (lambda l, r, s: [row.__setitem__(DELETE, "X") for row in l[1:]], [], LEICA, ["no points"]),
    "a header only": (lambda l, r, s: l.__delitem__(slice(1, None)), [], LEICA, ["no points"]),
    # --- pairing
    "two points for one configuration": (_cell(5, TARGET, "P003"), [], LEICA,
                                         ["row 3", "row 5", "two points for configuration 3"]),
    "a target without an id": (_cell(4, TARGET, "Nest A"), ["--join", "id"], LEICA,
                               ["row 4", "'Nest A'", "no configuration id"]),
    "a target the readings do not have": (_cell(4, TARGET, "P099"), [], LEICA, ["row 4", "configuration 99"]),
    "a reading without a point": (_append_reading, [], READINGS, [f"row {N + 1}", "has no point"]),
    "a configuration twice in the readings": (_readings(3, 0, "2"), [], READINGS, ["rows 2 and 3", "configuration 2 twice"]),
    "a config that is no id": (_readings(5, 0, "home"), [], READINGS, ["row 5", "column 'config'", "'home'"]),
    "row order with one reading more": (_append_reading, ["--join", "order"], READINGS,
                                        [f"{N} points", f"{N + 1} rows", f"row {N + 1}", "unpaired"]),
    "a time gap over the tolerance": (lambda l, r, s: None, ["--join", "time", "--time-tolerance", "0.2"], LEICA,
                                      ["row 1", "readings.csv row 1", "0.500 s away", "--time-tolerance 0.2"]),
    "two readings within the tolerance": (lambda l, r, s: None, ["--join", "time", "--time-tolerance", "40"], LEICA,
                                          ["row 1", "rows 1 and 2", "both within"]),
    "pairing by time without a time column": (_drop_column("readings", 7), ["--join", "time"], READINGS,
                                              ["no 'time' column"]),
    "pairing by id without a config column": (_drop_column("readings", 0), ["--join", "id"], READINGS,
                                              ["no 'config' column"]),
    # --- the readings file
    "a leg reading not a number": (_readings(2, 3, "0.1x"), [], READINGS, ["row 2", "'q3'", "not a number"]),
    "a leg reading empty": (_readings(4, 6, ""), [], READINGS, ["row 4", "'q6'", "required on every row"]),
    "no q6": (_drop_column("readings", 6), [], READINGS, ["q1…qn", "found 5"]),
    "a position in the readings": (lambda l, r, s: [row.append("px" if i == 0 else "1") for i, row in enumerate(r)],
                                   [], READINGS, ["column 'px'", "written by the import"]),
    "a σ of a position in the readings": (lambda l, r, s: [row.append("sigma_px" if i == 0 else "1e-6")
                                                           for i, row in enumerate(r)], [], READINGS,
                                          ["column 'sigma_px'", "only sigma_q"]),
    "a garbled controller time": (_readings(3, 7, "yesterday"), [], READINGS, ["row 3", "column 'time'", "not a time stamp"]),
    # --- the SpatialAnalyzer export
    "SA without a units line": (_sa(lambda s: [x for x in s if "Units" not in x]), [], SA, ["no units line"]),
    "SA in furlongs": (_sa(lambda s: [x.replace("Millimeters", "Furlongs") for x in s]), [], SA, ["'Furlongs'"]),
    "SA with another header": (_sa(lambda s: [x.replace("Target X", "Point X") for x in s]), [], SA,
                               ["'Collection Group Point X Y Z'"]),
    "SA with a short row": (_sa(lambda s: s[:5] + [" ".join(s[5].split()[:-2])] + s[6:]), [], SA, ["row 3", "cells"]),
    "SA with a bad number": (_sa(lambda s: s[:4] + [s[4].replace(s[4].split()[4], "1.2.3")] + s[5:]), [], SA,
                             ["row 2", "column 'Y'", "not a number"]),
    # --- flags
    "--columns with an unknown key": (lambda l, r, s: None, ["--columns", "x=X,y=Y,z=Z,w=W"], "--columns", ["'w=W'"]),
    "--columns without z": (lambda l, r, s: None, ["--columns", "x=X,y=Y"], "--columns", ["z missing"]),
    "--columns naming no column": (lambda l, r, s: None, ["--columns", "x=X,y=Y,z=Up", "--length-units", "mm"], LEICA,
                                   ["--columns x=X", "no column 'X'"]),
    "--columns without --length-units": (lambda l, r, s: None, ["--columns", "x=X  [mm],y=Y  [mm],z=Z  [mm]"], LEICA,
                                         ["needs --length-units"]),
    "--id-pattern without a group": (lambda l, r, s: None, ["--id-pattern", r"P\d+"], "--id-pattern", ["needs a group"]),
    "--id-pattern not a regex": (lambda l, r, s: None, ["--id-pattern", "P(("], "--id-pattern",
                                 ["not a regular expression"]),
    "--coverage-factor 0": (lambda l, r, s: None, ["--coverage-factor", "0"], "--coverage-factor", ["positive"]),
    "--coverage-factor 20": (lambda l, r, s: None, ["--coverage-factor", "20"], "--coverage-factor", ["(0, 10]"]),
    "--time-tolerance -1": (lambda l, r, s: None, ["--time-tolerance=-1"], "--time-tolerance", ["positive"]),
}


def _run(tmp_path, good, change, extra, capsys, points=LEICA):
    leica, readings, sa = ([list(r) for r in good[0]], [list(r) for r in good[1]], list(good[2]))
    change(leica, readings, sa)
    _write(tmp_path / LEICA, leica)
    _write(tmp_path / READINGS, readings)
    (tmp_path / SA).write_text("\n".join(sa) + "\n")
    code = main(["import", "tracker", "--points", str(tmp_path / points), "--readings", str(tmp_path / READINGS),
                 "--out", str(tmp_path / "campaign.csv"), *extra])
    return code, capsys.readouterr()


@pytest.mark.parametrize("points", [LEICA, SA])
def test_the_good_files_import(tmp_path, good, capsys, points):
    code, out = _run(tmp_path, good, lambda l, r, s: None, [], capsys, points)
    assert code == 0, out.err
    assert (tmp_path / "campaign.csv").exists()


def test_there_are_at_least_forty_cases():
    assert len(CASES) >= 40


@pytest.mark.parametrize("case", list(CASES))
def test_a_malformed_export_or_pairing_is_one_line_and_exit_2(tmp_path, good, capsys, case):
    change, extra, where, words = CASES[case]
    code, out = _run(tmp_path, good, change, extra, capsys, SA if where == SA else LEICA)
    message = out.err.strip()
    assert code == 2, (case, out.err)
    assert "\n" not in message and "Traceback" not in out.err, message
    assert where in message, (where, message)
    for w in words:
        assert w in message, (w, message)
    assert not (tmp_path / "campaign.csv").exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temporary left either
