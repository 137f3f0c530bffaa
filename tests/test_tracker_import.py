"""``gcal import tracker``: exports as trackers write them, and the readings, give back the campaign measured."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcal.api import calibrate
from gcal.io.campaign import read_campaign
from gcal.cli import main
from gcal.model.lie import matrix_to_quaternion
from gcal.planning.monte_carlo import geometry_nees, mean_nees_interval
from gcal.model.robot import TABLE_1
from gcal.tracker_samples import LEICA_HEADER, leica_export, readings_csv, sa_export, simulate_tracker_campaign

EPS = np.finfo(float).eps
N = 80


@pytest.fixture(scope="module")
def measured():
    """A tracker campaign in the tracker's frame, each point's σ drawn in 2…12 µm (a factor of 6)."""
    campaign, truth = simulate_tracker_campaign(TABLE_1, N, seed=5)
    sigma = campaign.sigmas["sigma_px"]
    assert sigma.max() / sigma.min() > 5.5
    return campaign, truth


def _files(tmp_path, campaign, export=leica_export, name="leica.csv", **readings):
    (tmp_path / name).write_text(export(campaign), encoding="utf-8")
    (tmp_path / "readings.csv").write_text(readings_csv(campaign, **readings))
    return tmp_path / name, tmp_path / "readings.csv"


def _import(tmp_path, *extra, points=None):
    points = points or [tmp_path / "leica.csv"]
    argv = ["import", "tracker", *sum((["--points", str(p)] for p in points), []),
            "--readings", str(tmp_path / "readings.csv"), "--out", str(tmp_path / "campaign.csv"), *extra]
    assert main(argv) == 0
    return read_campaign(tmp_path / "campaign.csv")


def _same_readings(a, b):
    """Positions, σ and leg readings equal to the rounding of a round trip through millimetres."""
    assert np.array_equal(a.q, b.q)
    assert np.abs(a.position - b.position).max() <= 4 * EPS * np.abs(b.position).max()
    for name in ("sigma_px", "sigma_py", "sigma_pz"):
        assert np.abs(a.sigmas[name] - b.sigmas[name]).max() <= 4 * EPS * b.sigmas[name].max()


def test_a_leica_export_in_mm_calibrates_to_the_estimate_of_the_campaign_itself(tmp_path, measured, capsys):
    """Exported in mm with U(95) = 2σ, imported, calibrated: the estimate of calibrating the original directly.

    The imported readings differ from the original by the rounding of ×1000 and ÷1000 (checked first, a
    few ulp); both calibrations take the same Levenberg-Marquardt path, so the estimates differ by that
    rounding times the condition of the whitened system: 1e-9 leaves it a factor of 1e6.
    """
    campaign, _ = measured
    _files(tmp_path, campaign)
    imported = _import(tmp_path)
    out = capsys.readouterr().out
    assert "paired by configuration id" in out and "k = 2" in out
    _same_readings(imported, campaign)
    direct, via = calibrate(campaign), calibrate(imported)
    assert direct.result.status == via.result.status == "converged"
    a, b = direct.result.estimate, via.result.estimate
    assert np.linalg.norm(a - b) <= 1e-9 * np.linalg.norm(a)
    assert np.allclose(direct.result.std, via.result.std, rtol=1e-9, equal_nan=True)
    # and the σ are used: without them the estimate moves by far more than the rounding
    plain = calibrate(replace(imported, sigmas={}))
    assert np.linalg.norm(plain.result.estimate - a) > 1e3 * np.linalg.norm(a - b)


def test_the_import_keeps_what_the_tracker_recorded(tmp_path, measured):
    campaign, _ = measured
    _files(tmp_path, campaign)
    imported = _import(tmp_path)
    extra = imported.extra
    assert extra["target"][:2] == ["P001", "P002"] and extra["config"][-1] == str(N)
    assert extra["tracker_time"][1] == "2026-03-10T09:00:30.043"
    assert extra["time"][1] == "2026-03-10T09:00:29.543"          # the controller's own column, carried
    assert float(extra["temperature_c"][10]) == pytest.approx(20.1)
    assert float(extra["pressure_mbar"][0]) == 1013.2 and float(extra["humidity_percent"][0]) == 41.0


@pytest.mark.parametrize("join, drop", [("order", ()), ("time", ()), ("auto", ("config",)), ("auto", ("config", "time"))])
def test_every_join_pairs_the_same_rows(tmp_path, measured, join, drop, capsys):
    """By id (the default here), by time stamp, by row order: the same campaign, the readings shuffled or not."""
    campaign, _ = measured
    _files(tmp_path, campaign)
    lines = (tmp_path / "readings.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [j for j, h in enumerate(header) if h not in drop]
    (tmp_path / "readings.csv").write_text("\n".join(",".join(line.split(",")[j] for j in keep) for line in lines))
    imported = _import(tmp_path, "--join", join)
    expected = {"time": "by time stamp", "order": "by row order"}.get(join) or (
        "by time stamp" if drop == ("config",) else "by row order")
    assert expected in capsys.readouterr().out
    _same_readings(imported, campaign)


def test_shuffled_readings_are_paired_by_id_and_by_time(tmp_path, measured):
    campaign, _ = measured
    _files(tmp_path, campaign)
    lines = (tmp_path / "readings.csv").read_text().splitlines()
    order = np.random.default_rng(1).permutation(N)
    (tmp_path / "readings.csv").write_text("\n".join([lines[0]] + [lines[1 + k] for k in order]) + "\n")
    for join in ("id", "time"):
        imported = _import(tmp_path, "--join", join)
        assert np.array_equal(imported.q, campaign.q[order])
        assert np.abs(imported.position - campaign.position[order]).max() <= 4 * EPS * 3.0


def test_spatial_analyzer_and_a_mapped_csv_in_inches_give_the_same_campaign(tmp_path, measured):
    campaign, _ = measured
    _files(tmp_path, campaign, export=sa_export, name="sa.txt")
    _same_readings(_import(tmp_path, points=[tmp_path / "sa.txt"]), campaign)
    inch = 0.0254
    rows = ["Point;East;North;Up;Uncert"] + [
        f"pt{k + 1};{float(p[0]) / inch!r};{float(p[1]) / inch!r};{float(p[2]) / inch!r};{2 * float(s) / inch!r}"
        for k, (p, s) in enumerate(zip(campaign.position, campaign.sigmas["sigma_px"]))]
    (tmp_path / "plain.csv").write_text("\n".join(rows) + "\n")
    imported = _import(tmp_path, "--columns", "x=East,y=North,z=Up,u=Uncert,name=Point", "--length-units", "in",
                       "--id-pattern", r"pt(\d+)", points=[tmp_path / "plain.csv"])
    assert np.abs(imported.position - campaign.position).max() <= 8 * EPS * 3.0
    assert np.allclose(imported.sigmas["sigma_pz"], campaign.sigmas["sigma_pz"], rtol=8 * EPS)


def test_two_exports_are_read_in_order_and_the_coverage_factor_divides(tmp_path, measured):
    campaign, _ = measured
    _files(tmp_path, campaign)
    text = leica_export(campaign).splitlines(keepends=True)
    (tmp_path / "a.csv").write_text("".join(text[:41]), encoding="utf-8")
    (tmp_path / "b.csv").write_text(text[0] + "".join(text[41:]), encoding="utf-8")
    imported = _import(tmp_path, "--coverage-factor", "3", points=[tmp_path / "a.csv", tmp_path / "b.csv"])
    assert np.allclose(imported.sigmas["sigma_py"], campaign.sigmas["sigma_py"] * 2 / 3, rtol=8 * EPS)


def _leica_rows(campaign, quaternions, *, unit="mm", scale=1e3, delete=None):
    header = list(LEICA_HEADER)
    header[:7] = [h.replace("[mm]", f"[{unit}]") for h in header[:7]]
    lines = [",".join(header) + ","]                   # a trailing separator: one more, empty, column
    for k, (p, quat) in enumerate(zip(campaign.position, quaternions)):
        u = 2 * float(campaign.sigmas["sigma_px"][k]) * scale
        mark = "X" if delete is not None and k in delete else ""
        lines.append(",".join([*(repr(float(v) * scale) for v in p), repr(u * np.sqrt(3)), *[repr(u)] * 3, "0.1",
                               *(repr(float(v)) for v in quat), "", f"P{k + 1:03d}", "20.5", "1001", "40",
                               "'10.03.2026 09:00:00.043", "No", mark]) + ",")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("scalar", ["first", "last"])
def test_a_probes_quaternion_with_the_scalar_first_or_last_and_lengths_in_metres(tmp_path, measured, scalar):
    campaign, _ = measured
    rng = np.random.default_rng(2)
    w = rng.normal(size=(N, 4))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    wxyz = np.where(w[:, :1] < 0, -w, w)
    written = wxyz if scalar == "first" else np.c_[wxyz[:, 1:], wxyz[:, :1]]
    (tmp_path / "leica.csv").write_text(_leica_rows(campaign, written, unit="m", scale=1.0), encoding="utf-8")
    (tmp_path / "readings.csv").write_text(readings_csv(campaign))
    imported = _import(tmp_path, "--scalar", scalar)
    assert np.allclose(imported.orientation, wxyz, atol=4 * EPS)
    assert float(imported.extra["tilt_rad"][0]) == pytest.approx(0.1 * np.pi / 180, rel=4 * EPS)
    assert np.abs(imported.position - campaign.position).max() <= 4 * EPS * 3.0
    assert np.allclose(matrix_to_quaternion(np.eye(3)[None])[0], [1, 0, 0, 0])


def test_rows_ending_with_a_separator_the_header_lacks(tmp_path, measured):
    campaign, _ = measured
    _files(tmp_path, campaign)
    lines = (tmp_path / "leica.csv").read_text(encoding="utf-8").splitlines()
    (tmp_path / "leica.csv").write_text("\n".join(lines[:1] + [line + "," for line in lines[1:]]) + "\n",
                                        encoding="utf-8")
    _same_readings(_import(tmp_path), campaign)


def test_points_marked_deleted_are_left_out_and_said(tmp_path, measured, capsys):
    campaign, _ = measured
    quats = np.full((N, 4), np.nan)
    (tmp_path / "leica.csv").write_text(_leica_rows(campaign, quats, delete={3}).replace("nan", ""),
                                        encoding="utf-8")
    readings = readings_csv(campaign).splitlines(keepends=True)
    (tmp_path / "readings.csv").write_text("".join(readings[:4] + readings[5:]))
    imported = _import(tmp_path)
    assert "1 marked deleted left out" in capsys.readouterr().out
    assert imported.n == N - 1 and "P004" not in imported.extra["target"]


@pytest.mark.slow      # about 15 s: 30 trials of simulate, export, import and calibrate, twice
def test_through_the_import_nees_is_honest_with_the_points_sigma_and_not_with_the_default(tmp_path):
    """30 campaigns (σ of the points 2…12 µm), each exported, imported, calibrated in the tracker's frame.

    The mean NEES over the identifiable geometry must fall inside its exact 99.9 %
    interval χ²(30·b)/30 with the σ columns, and outside with them dropped (every
    point then weighted by the default --noise position, 10 µm).
    """
    trials, n = 30, 100
    nees = {"weighted": [], "dropped": []}
    for k in range(trials):
        campaign, truth = simulate_tracker_campaign(TABLE_1, n, seed=1000 + k)
        _files(tmp_path, campaign)
        main(["import", "tracker", "--points", str(tmp_path / "leica.csv"), "--readings",
              str(tmp_path / "readings.csv"), "--out", str(tmp_path / "campaign.csv")])
        imported = read_campaign(tmp_path / "campaign.csv")
        for label, c in (("weighted", imported), ("dropped", replace(imported, sigmas={}))):
            run = calibrate(c)
            value, e = geometry_nees(run.result, run.problem.layout, truth)
            nees[label].append(value)
    lo, hi = mean_nees_interval(trials, e.size, 0.999)
    assert lo <= np.mean(nees["weighted"]) <= hi, (np.mean(nees["weighted"]), lo, hi)
    assert not lo <= np.mean(nees["dropped"]) <= hi, (np.mean(nees["dropped"]), lo, hi)


def test_the_example_of_the_walk_through_imports(tmp_path, capsys):
    examples = Path(__file__).resolve().parent.parent / "examples" / "tracker"
    assert main(["import", "tracker", "--points", str(examples / "leica_export.csv"), "--readings",
                 str(examples / "readings.csv"), "--out", str(tmp_path / "c.csv")]) == 0
    out = capsys.readouterr().out
    assert "80 points" in out and "paired by configuration id" in out
    c = read_campaign(tmp_path / "c.csv")
    assert c.n == 80 and 5.5 < c.sigmas["sigma_px"].max() / c.sigmas["sigma_px"].min() < 6.5


def test_every_flag_of_import_tracker_states_its_default_and_the_example_parses(capsys):
    import argparse
    import shlex
    from gcal.cli import build_parser
    parser = build_parser()
    top = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["import"]
    tracker = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction)).choices["tracker"]
    for action in tracker._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            text = action.help or ""
            assert ("(required)" in text) if action.required else ("default" in text), (action.option_strings, text)
            if not action.required and action.default is not None:
                assert f"default {action.default:g}" in text if isinstance(action.default, float) else \
                    f"default {action.default}" in text, (action.option_strings, text)
    with pytest.raises(SystemExit):
        main(["import", "tracker", "--help"])
    example = capsys.readouterr().out.rsplit("example:", 1)[1].strip()
    args = parser.parse_args(shlex.split(example)[1:])
    assert args.command == "import" and args.source == "tracker"
