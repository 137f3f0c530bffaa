"""Readings as controllers write them: legs in mm or motor steps, encoder angles in [0, 2π) or in counts."""
import csv
import io
import json
import math

import numpy as np
import pytest

from gcal.errors import GcalInputError
from gcal.io.csv_table import Table, check_rows
from gcal.io.campaign import read_campaign, write_campaign
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.io.reading_units import ReadingUnits
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import simulate_campaign
from gcal.tracker_samples import leica_export, readings_csv, simulate_tracker_campaign
from tests.conftest import assert_one_line_error

EPS = np.finfo(float).eps
SPEC = MethodSpec("encoders", encoders=((1, 1), (1, 2), (3, 1)))
STEPS = 80_000.0                  # steps per metre: a 12.5 µm step
COUNTS = 2 ** 16


@pytest.fixture(scope="module")
def encoder_campaign():
    campaign, _, _ = simulate_campaign(TABLE_1, SPEC, 40, np.random.default_rng(8), noise=Noise())
    return campaign


def rewrite(path, out, fn):
    """``path`` with every cell ``(column, value) -> text`` rewritten by ``fn``; empty cells stay empty."""
    rows = list(csv.reader(path.open()))
    header = rows[0]
    body = [[c if c == "" else fn(h, float(c)) if (h.startswith(("q", "theta", "sigma_q"))) else c
             for h, c in zip(header, r)] for r in rows[1:]]
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows([header] + body)
    out.write_text(buffer.getvalue())
    return out


def as_controller(h, x):
    """Legs in steps (σ too), angles in [0, 2π)."""
    if h.startswith(("q", "sigma_q")):
        return repr(x * STEPS)
    return repr(x % (2 * math.pi))


def test_steps_and_angles_in_0_2pi_read_back_the_same_campaign(tmp_path, encoder_campaign):
    write_campaign(encoder_campaign, tmp_path / "c.csv")
    rewrite(tmp_path / "c.csv", tmp_path / "steps.csv", as_controller)
    back = read_campaign(tmp_path / "steps.csv", units=ReadingUnits("steps", STEPS))
    # ×S then ÷S: a few ulp of the reading; an angle plus 2π then minus 2π: a few ulp of 2π.
    np.testing.assert_allclose(back.q, encoder_campaign.q, rtol=4 * EPS, atol=0)
    used = np.isfinite(encoder_campaign.encoders)
    assert np.array_equal(np.isfinite(back.encoders), used)
    assert np.abs(back.encoders[used] - encoder_campaign.encoders[used]).max() <= 8 * EPS * 2 * math.pi
    assert np.all(back.encoders[used] > -math.pi) and np.all(back.encoders[used] <= math.pi)
    # Some angles were negative, so the file did hold angles in [π, 2π) that were wrapped back.
    assert (encoder_campaign.encoders[used] < 0).any()


def _convert(units, header, rows):
    """``units.convert`` on a table of ``rows``: the converted cells, row by row."""
    table = Table(header=header, columns=None, rows=rows)
    check_rows(table, "f")
    out = units.convert(table, "f")
    return [list(r) for r in zip(*(out.text(h) for h in header))]


def test_counts_are_turned_into_wrapped_radians():
    units = ReadingUnits(counts_per_turn=COUNTS)
    header = ["q1", "theta1_1", "theta2_1", "sigma_theta1_1"]
    rows = [["1", str(COUNTS // 4), str(3 * COUNTS // 4), "2"], ["1", str(COUNTS // 2), "0", ""],
            ["1", str(-COUNTS // 4), str(COUNTS - 1), "1"]]
    out = _convert(units, header, rows)
    values = [[float(c) if c else None for c in r] for r in out]
    assert values[0][1:] == [math.pi / 2, -math.pi / 2, 2 * 2 * math.pi / COUNTS]
    assert values[1][1:3] == [math.pi, 0.0]                       # half a turn stays +π
    assert values[2][1] == -math.pi / 2 and values[2][2] == pytest.approx(-2 * math.pi / COUNTS, abs=1e-15)
    assert values[1][3] is None                                   # an empty σ stays empty
    assert _convert(ReadingUnits("mm"), ["q1", "sigma_q1"], [["1500", "0.002"]]) == [["1.5", "2e-06"]]


def test_a_calibration_in_mm_and_counts_equals_the_one_in_metres(cli, tmp_path, encoder_campaign):
    """A 2²⁴-count encoder rounds an angle by at most 0.19 µrad, 1 % of its 20 µrad noise: the same fit, the
    estimates within 0.05σ of each other (the rounding moves them by about 1 % of σ)."""
    write_campaign(encoder_campaign, tmp_path / "c.csv")
    counts = 2 ** 24

    def to_counts(h, x):
        if h.startswith(("q", "sigma_q")):
            return repr(x * 1000)
        return str(round((x % (2 * math.pi)) / (2 * math.pi) * counts) % counts)

    rewrite(tmp_path / "c.csv", tmp_path / "counts.csv", to_counts)
    code, _, err = cli("calibrate", "--data", tmp_path / "c.csv", "--out", tmp_path / "m.json")
    assert code == 0, err
    code, _, err = cli("calibrate", "--data", tmp_path / "counts.csv", "--leg-units", "mm", "--counts-per-turn",
                       counts, "--out", tmp_path / "c.json")
    assert code == 0, err
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("m.json", "c.json"))
    assert a["rank"] == b["rank"] and b["fit"]["consistent"]
    moved = [abs(p["estimate"] - b["parameters"][name]["estimate"]) / p["std"]
             for name, p in a["parameters"].items() if p["identifiable"]]
    assert 0 < max(moved) < 0.05, max(moved)


def test_import_tracker_reads_a_readings_file_in_millimetres(cli, tmp_path):
    campaign, _ = simulate_tracker_campaign(TABLE_1, 30, seed=4)
    (tmp_path / "leica.csv").write_text(leica_export(campaign), encoding="utf-8")
    (tmp_path / "readings_m.csv").write_text(readings_csv(campaign))
    rewrite(tmp_path / "readings_m.csv", tmp_path / "readings_mm.csv", lambda h, x: repr(x * 1000))
    for name, extra in (("m", ()), ("mm", ("--leg-units", "mm"))):
        code, _, err = cli("import", "tracker", "--points", tmp_path / "leica.csv", "--readings",
                           tmp_path / f"readings_{name}.csv", *extra, "--out", tmp_path / f"{name}.csv")
        assert code == 0, err
    a, b = read_campaign(tmp_path / "m.csv"), read_campaign(tmp_path / "mm.csv")
    np.testing.assert_allclose(b.q, a.q, rtol=4 * EPS, atol=0)
    # Without --leg-units the millimetres pass the import as metres; calibrate then finds them out of reach.
    code, _, err = cli("import", "tracker", "--points", tmp_path / "leica.csv", "--readings",
                       tmp_path / "readings_mm.csv", "--out", tmp_path / "as_m.csv")
    assert code == 0, err
    code, _, err = cli("calibrate", "--data", tmp_path / "as_m.csv", "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "configuration 1", "reach")


def test_the_flags_are_checked():
    for kwargs, words in (({"legs": "inch"}, "--leg-units"), ({"legs": "steps"}, "--steps-per-metre"),
                          ({"legs": "steps", "steps_per_metre": -5.0}, "--steps-per-metre"),
                          ({"legs": "mm", "steps_per_metre": 5.0}, "--steps-per-metre is for --leg-units steps"),
                          ({"counts_per_turn": 1}, "--counts-per-turn"),
                          ({"counts_per_turn": 4.5}, "--counts-per-turn")):
        with pytest.raises(GcalInputError, match=words):
            ReadingUnits(**kwargs)


BAD = {
    "counts beyond a turn": (("--counts-per-turn", "1000"), "theta1_1", lambda x: "1000", ["row 2", "'theta1_1'",
                                                                                           "--counts-per-turn 1000"]),
    "negative counts beyond half a turn": (("--counts-per-turn", "1000"), "theta1_1", lambda x: "-501",
                                           ["row 2", "'theta1_1'"]),
    "an angle beyond 2π": ((), "theta1_1", lambda x: "6.3", ["row 2", "'theta1_1'", "[0, 2π)"]),
    "an angle below −π": ((), "theta1_1", lambda x: "-3.2", ["row 2", "'theta1_1'"]),
    "steps without a scale": (("--leg-units", "steps"), None, None, ["--steps-per-metre"]),
    "a scale without steps": (("--steps-per-metre", "1000"), None, None, ["--steps-per-metre", "--leg-units steps"]),
    "a zero scale": (("--leg-units", "steps", "--steps-per-metre", "0"), None, None, ["--steps-per-metre"]),
    "a scale that is no number": (("--leg-units", "steps", "--steps-per-metre", "many"), None, None,
                                  ["--steps-per-metre"]),
    "counts per turn that are no integer": (("--counts-per-turn", "4096.5"), None, None, ["--counts-per-turn"]),
    "one count per turn": (("--counts-per-turn", "1"), None, None, ["--counts-per-turn"]),
    "an unknown leg unit": (("--leg-units", "inch"), None, None, ["--leg-units"]),
    "legs in mm read as metres": ((), "q1", lambda x: repr(x * 1000), ["configuration 1", "q1", "reach"]),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_units_exit_2_with_one_line(cli, tmp_path, encoder_campaign, case):
    flags, column, cell, words = BAD[case]
    write_campaign(encoder_campaign, tmp_path / "c.csv")
    data = tmp_path / "c.csv"
    if column is not None:
        rows = list(csv.reader(data.open()))
        j = rows[0].index(column)
        row = 2 if column.startswith("theta") else 1
        rows[row][j] = cell(float(rows[row][j]))
        data.write_text("\n".join(",".join(r) for r in rows) + "\n")
        words = words if column == "q1" else ["c.csv"] + words    # the reach check names the configuration
    code, _, err = cli("calibrate", "--data", data, *flags, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "R.json").exists()


@pytest.mark.parametrize("flags, words", [(("--leg-units", "steps"), ["--steps-per-metre"]),
                                          (("--leg-units", "steps", "--steps-per-metre", "-1"), ["--steps-per-metre"]),
                                          (("--counts-per-turn", "100"), ["unrecognized arguments"])])
def test_import_tracker_refuses_bad_unit_flags(cli, tmp_path, flags, words):
    """The readings file has no encoder angles: --counts-per-turn is not an import flag."""
    campaign, _ = simulate_tracker_campaign(TABLE_1, 10, seed=2)
    (tmp_path / "leica.csv").write_text(leica_export(campaign), encoding="utf-8")
    (tmp_path / "readings.csv").write_text(readings_csv(campaign))
    code, _, err = cli("import", "tracker", "--points", tmp_path / "leica.csv", "--readings", tmp_path / "readings.csv",
                       *flags, "--out", tmp_path / "c.csv")
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "c.csv").exists()
