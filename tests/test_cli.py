"""End-to-end tests of the ``gcal`` command line, run in-process through ``gcal.cli.main``."""
import importlib
import json
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.io.campaign import campaign_csv, read_campaign
from gcal.cli import main
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import PAPER_ROWS
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml
from gcal.simulation.simulator import Workspace, perturb_robot, simulate_campaign
from tests.conftest import ROOT, assert_one_line_error, identifiable, run_cli as run


def test_identify_json_follows_the_spec(tmp_path, capsys):
    out = tmp_path / "id.json"
    code, text, _ = run(capsys, "identify", "--method", "position", "--configs", "60", "--json", out)
    assert code == 0 and "rank              39" in text
    data = json.loads(out.read_text())
    for key in ("method", "n_params", "n_configurations", "n_equations", "rank", "priority_order", "identifiable",
                "non_identifiable", "grouping", "condition_number", "rank_gap_decades"):
        assert key in data
    assert data["n_params"] == 42 and data["n_configurations"] == 60 and data["n_equations"] == 180
    assert data["non_identifiable"] == ["yB2", "zB2", "zB6"]
    assert set(data["identifiable"]) | set(data["non_identifiable"]) == set(data["priority_order"])
    # grouping: identifiable name -> {non-identifiable name: coefficient}
    for name, row in data["grouping"].items():
        assert name in data["identifiable"] and set(row) <= set(data["non_identifiable"])
    assert data["rank_gap_decades"] > 8


def test_identify_with_locks_encoders_and_a_user_order(tmp_path, capsys):
    code, text, _ = run(capsys, "identify", "--method", "locked", "--locked", "U1,S4")
    assert code == 0 and "rank              30" in text
    code, text, _ = run(capsys, "identify", "--method", "encoders", "--encoders", "1.1,1.2,3.1")
    assert code == 0 and "rank              30" in text
    order = tmp_path / "order.txt"
    names = list(json.loads(_identify_json(tmp_path, capsys))["priority_order"])
    order.write_text("\n".join(reversed(names)))
    out = tmp_path / "rev.json"
    code, _, _ = run(capsys, "identify", "--method", "position", "--order", order, "--json", out)
    data = json.loads(out.read_text())
    assert code == 0 and data["rank"] == 39 and data["priority_order"] == list(reversed(names))


def _identify_json(tmp_path, capsys):
    out = tmp_path / "default.json"
    run(capsys, "identify", "--method", "position", "--json", out)
    return out.read_text()


@pytest.mark.parametrize("argv, words", [
    (["identify", "--method", "teleport"], ["unknown method", "teleport"]),
    (["identify", "--method", "locked", "--locked", "U7"], ["U7", "names no joint"]),
    (["identify", "--method", "locked", "--locked", "Q1"], ["Q1"]),
    (["identify", "--method", "encoders", "--encoders", "1.3"], ["1.3"]),
    (["identify", "--method", "position", "--locked", "U1"], ["--locked"]),
    (["identify"], ["--method"]),
    (["identify", "--method", "position", "--configs", "many"], ["--configs"]),
    (["calibrate", "--data", "/nonexistent.csv"], ["no such file"]),
])
def test_bad_cli_input_is_one_line_and_status_2(capsys, argv, words):
    code, _, err = run(capsys, *argv)
    assert_one_line_error(code, err, *words)


def test_robot_file_missing_a_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(robot_toml(TABLE_1).replace("offsets", "offset"))
    code, _, err = run(capsys, "identify", "--method", "pose", "--robot", bad)
    assert_one_line_error(code, err, str(bad), "offsets")


@pytest.fixture(scope="module")
def position_campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    assert main(["simulate", "--method", "position", "--configs", "200", "--seed", "3",
                 "--out", str(d / "camp.csv")]) == 0
    return d / "camp.csv"


def test_simulate_then_calibrate_end_to_end(position_campaign, tmp_path, capsys):
    """Positions in the base frame, calibrated in the paper's convention (``--frame base``)."""
    truth = load_robot(position_campaign.with_suffix(".truth.toml"))
    result, robot_out = tmp_path / "result.json", tmp_path / "cal.toml"
    code, text, _ = run(capsys, "calibrate", "--data", position_campaign, "--frame", "base", "--holdout", "0.2",
                        "--out", result, "--robot-out", robot_out)
    assert code == 0, text
    data = json.loads(result.read_text())
    assert data["method"] == "position" and data["rank"] == 39 and data["converged"]
    assert set(data["residuals"]) == {"q", "position"}
    params = data["parameters"]
    assert len(params) == 42 and not params["yB2"]["identifiable"] and params["yB2"]["std"] == 0
    calibrated = load_robot(robot_out)
    true_vec = dict(zip(Layout().names, geometry_vector(truth, Layout())))
    z = [(p["estimate"] - true_vec[n]) / p["std"] for n, p in params.items() if p["identifiable"]]
    assert max(abs(v) for v in z) < 4.5
    assert np.allclose(geometry_vector(calibrated, Layout()), [params[n]["estimate"] for n in Layout().names])
    acc = data["accuracy"]
    assert acc["held_out"] == 40 and acc["after"]["position"]["rms"] < acc["before"]["position"]["rms"] / 20


def _edit_csv(src, dst, edit):
    lines = src.read_text().splitlines()
    dst.write_text("\n".join(edit(lines)) + "\n")
    return dst


@pytest.mark.parametrize("case, words", [
    ("missing_q", ["q3"]),
    ("nan", ["nan"]),
    ("lock_label", ["U9"]),
    ("lock_one_row", ["one row"]),
    ("out_of_reach", ["reach"]),
    ("too_few", ["too few configurations", "at least"]),
])
def test_bad_campaign_files(position_campaign, tmp_path, capsys, case, words):
    header = position_campaign.read_text().splitlines()[0].split(",")
    q3 = header.index("q3")

    def edit(lines):
        if case == "missing_q":
            return [",".join(c for j, c in enumerate(l.split(",")) if j != q3) for l in lines]
        if case == "nan":
            row = lines[5].split(",")
            row[q3] = "nan"
            return lines[:5] + [",".join(row)] + lines[6:]
        if case in ("lock_label", "lock_one_row"):
            label = "U9" if case == "lock_label" else "U1"
            out = [lines[0] + ",lock,lock_set"]
            out += [l + ("," + label + ",0" if k == 3 else ",,") for k, l in enumerate(lines[1:])]
            return out
        if case == "out_of_reach":
            row = lines[7].split(",")
            row[q3] = "2.5"
            return lines[:7] + [",".join(row)] + lines[8:]
        return lines[:9]   # 8 configurations: not enough for 39 parameters
    bad = _edit_csv(position_campaign, tmp_path / f"{case}.csv", edit)
    result, robot_out = tmp_path / "result.json", tmp_path / "robot.toml"
    code, _, err = run(capsys, "calibrate", "--data", bad, "--out", result, "--robot-out", robot_out)
    assert_one_line_error(code, err, *words)
    assert not result.exists() and not robot_out.exists()


def test_robust_calibration_lists_the_outliers(tmp_path, capsys):
    camp = tmp_path / "camp.csv"
    assert main(["simulate", "--method", "position", "--configs", "150", "--seed", "5", "--out", str(camp)]) == 0
    capsys.readouterr()
    c = read_campaign(camp)
    rng = np.random.default_rng(0)
    bad_rows = np.sort(rng.choice(c.n, 3, replace=False))
    lines = camp.read_text().splitlines()
    px = lines[0].split(",").index("px")
    for k in bad_rows:
        row = lines[k + 1].split(",")
        row[px] = repr(float(row[px]) + 5e-3)
        lines[k + 1] = ",".join(row)
    camp.write_text("\n".join(lines) + "\n")
    result = tmp_path / "r.json"
    code, text, _ = run(capsys, "calibrate", "--data", camp, "--robust", "huber", "--out", result)
    assert code == 0
    listed = sorted({d["configuration"] - 1 for d in json.loads(result.read_text())["downweighted"]})
    assert listed == list(bad_rows)
    assert "down-weighted" in text


def test_montecarlo_prints_ratios_and_nees(capsys, tmp_path):
    out = tmp_path / "mc.json"
    code, text, err = run(capsys, "montecarlo", "--method", "position", "--trials", "20", "--json", out)
    assert code == 0 and "mean NEES" in text
    assert err == ""          # stderr is not a terminal here: no progress bar, nothing extra
    data = json.loads(out.read_text())
    assert data["trials"] == 20 and data["dof"] == 39 and math.isfinite(data["mean_nees"])


# --- an instrument in its own frame ----------------------------------------------------------------

@pytest.mark.parametrize("method, rank, n_params, absorbed", [
    ("position", 39, 48, ["xA1", "yA1", "yA2", "zA1", "zA2", "zA6", "yB2", "zB2", "zB6"]),
    ("pose", 42, 54, ["xA1", "yA1", "yA2", "zA1", "zA2", "zA6", "xB1", "yB1", "yB2", "zB1", "zB2", "zB6"]),
])
def test_identify_with_an_estimated_frame_names_the_absorbed_parameters(tmp_path, capsys, method, rank, n_params,
                                                                        absorbed):
    out = tmp_path / "id.json"
    code, text, _ = run(capsys, "identify", "--method", method, "--frame", "estimate", "--json", out)
    data = json.loads(out.read_text())
    assert code == 0 and f"rank              {rank}" in text
    assert (data["rank"], data["n_params"], data["non_identifiable"]) == (rank, n_params, absorbed)
    assert data["priority_order"][6:12] == ["frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y", "frame_z"]


@pytest.fixture(scope="module")
def tracker_campaign(tmp_path_factory):
    """A position campaign of the default size and noise, measured 2 m and 30° from the base."""
    d = tmp_path_factory.mktemp("tracker")
    assert main(["simulate", "--method", "position", "--seed", "4", "--instrument-frame", "2,0,0.5,0,0,30",
                 "--out", str(d / "camp.csv")]) == 0
    return d / "camp.csv"


def test_a_tracker_campaign_is_calibrated_in_the_robots_own_frame(tracker_campaign, tmp_path, capsys):
    import tomllib
    from gcal.model.lie import logmap
    truth_file = tracker_campaign.with_suffix(".truth.toml")
    truth, true_frame = load_robot(truth_file), tomllib.loads(truth_file.read_text())["measurement_frame"]
    result, robot_out = tmp_path / "result.json", tmp_path / "cal.toml"
    code, text, _ = run(capsys, "calibrate", "--data", tracker_campaign, "--holdout", "0.2", "--out", result,
                        "--robot-out", robot_out)
    assert code == 0, text
    data = json.loads(result.read_text())
    assert data["converged"] and data["rank"] == 39
    # the frame: instrument_T_base, recovered within 4σ of its body tangent [ω, v]
    frame = data["measurement_frame"]
    R, t, std = np.array(frame["rotation"]), np.array(frame["translation"]), np.array(frame["std"])
    R_true, t_true = np.array(true_frame["rotation"]), np.array(true_frame["translation"])
    eps = np.r_[logmap(R.T @ R_true), R.T @ (t_true - t)]
    assert np.all(np.abs(eps) < 4 * std), eps / std
    # the robot file: in the robot's own frame, within 4σ of the truth; held parameters at nominal
    params = data["parameters"]
    assert len(params) == 42
    held = [n for n, p in params.items() if not p["identifiable"]]
    assert held == ["xA1", "yA1", "zA1", "yA2", "zA2", "zA6", "yB2", "zB2", "zB6"]
    calibrated = dict(zip(Layout().names, geometry_vector(load_robot(robot_out), Layout())))
    true_vec = dict(zip(Layout().names, geometry_vector(truth, Layout())))
    nominal = dict(zip(Layout().names, geometry_vector(TABLE_1, Layout())))
    assert all(calibrated[n] == nominal[n] == true_vec[n] for n in held)
    z = [(calibrated[n] - true_vec[n]) / p["std"] for n, p in params.items() if p["identifiable"]]
    assert max(abs(v) for v in z) < 4
    # accuracy: the nominal robot after registration is off by millimetres, not by metres
    acc = data["accuracy"]
    assert acc["before"]["label"] == "nominal (registered)" and "nominal (registered)" in text
    assert 1e-4 < acc["before"]["position"]["rms"] < 1e-2
    assert acc["after"]["position"]["rms"] < acc["before"]["position"]["rms"] / 20


def test_base_frame_calibration_of_a_tracker_campaign_is_not_to_be_trusted(tracker_campaign, tmp_path, capsys):
    """The base joints take up the tracker's pose and the fit agrees with the noise; the base's motion gives it
    away: exit 3, the result written for diagnosis, no robot file."""
    result, robot_out = tmp_path / "result.json", tmp_path / "robot.toml"
    code, _, err = run(capsys, "calibrate", "--data", tracker_campaign, "--frame", "base", "--holdout", "0.2",
                       "--out", result, "--robot-out", robot_out)
    data = json.loads(result.read_text())
    found = re.search(r"another frame \(the base would move ([\d.]+) m and turn ([\d.]+)°\): use --frame estimate", err)
    assert code == 3 and found, err
    # |(2, 0, 0.5)| = 2.06 m and 30°, give or take the joint errors' millimetres
    assert abs(float(found.group(1)) - 2.06) < 0.01 and abs(float(found.group(2)) - 30) < 0.2
    assert data["fit"]["consistent"] and not robot_out.exists()
    assert data["frame_advice"] in err and data["frame_advice"].startswith("the measurements look like")
    assert "measurement_frame" not in data and data["accuracy"]["before"]["label"] == "nominal"
    assert data["accuracy"]["before"]["position"]["rms"] > 1.0          # metres: the tracker's offset


def test_a_pose_campaign_with_a_target_frame(tmp_path, capsys):
    camp, result = tmp_path / "pose.csv", tmp_path / "result.json"
    assert main(["simulate", "--method", "pose", "--seed", "2", "--instrument-frame=-1.5,2,0.3,0,10,-120",
                 "--target-frame", "0.02,0.03,0.05,0,0,45", "--out", str(camp)]) == 0
    code, text, _ = run(capsys, "calibrate", "--data", camp, "--holdout", "0.2", "--out", result)
    data = json.loads(result.read_text())
    assert code == 0 and data["converged"] and data["rank"] == 42 and "target_frame" in data
    assert [n for n, p in data["parameters"].items() if not p["identifiable"]] == [
        "xA1", "yA1", "zA1", "yA2", "zA2", "zA6", "xB1", "yB1", "zB1", "yB2", "zB2", "zB6"]
    assert data["accuracy"]["after"]["orientation"]["rms"] < data["accuracy"]["before"]["orientation"]["rms"]


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--method", "position", "--instrument-frame", "2,0,0", "--out", "x.csv"], ["--instrument-frame",
                                                                                            "six numbers"]),
    (["simulate", "--method", "inclinometers", "--instrument-frame", "2,0,0,0,0,30", "--out", "x.csv"],
     ["--instrument-frame", "inclinometers"]),
    (["simulate", "--method", "pose", "--target-frame", "0,0,0,0,0,1", "--out", "x.csv"], ["--target-frame"]),
    (["simulate", "--method", "position", "--instrument-frame", "2,0,0,0,0,30", "--target-frame", "0,0,0,0,0,1",
      "--out", "x.csv"], ["--target-frame", "pose"]),
    (["identify", "--method", "locked", "--frame", "estimate"], ["positions or poses"]),
    (["identify", "--method", "position", "--frame", "tracker"], ["--frame"]),
])
def test_bad_frame_flags(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, *argv)
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "x.csv").exists()


def test_frame_estimate_needs_positions(tmp_path, capsys):
    camp = tmp_path / "incl.csv"
    assert main(["simulate", "--method", "inclinometers", "--configs", "30", "--out", str(camp)]) == 0
    code, _, err = run(capsys, "calibrate", "--data", camp, "--frame", "estimate")
    assert_one_line_error(code, err, "--frame estimate", "positions")
# --- untrusted results: exit 3, JSON with the status, no robot file -------------------------------

def _simulated_csv(path, spec, n, seed, robot=TABLE_1, noise=Noise(), workspace=Workspace(), edit=None):
    """A campaign CSV measured on ``robot`` perturbed, optionally edited as a Campaign."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(robot, spec.layout(), identifiable(spec, robot), rng)
    campaign, _, _ = simulate_campaign(truth, spec, n, rng, noise=noise, workspace=workspace)
    if edit is not None:
        campaign = edit(campaign)
    path.write_text(campaign_csv(campaign))
    return path


def _in_reach_of_table_1(campaign):
    legs = campaign.q + TABLE_1.offsets
    return campaign.subset(np.flatnonzero(np.all((legs > 0.86) & (legs < 1.2), axis=1)))


def _swap_legs_2_and_3(campaign):
    return replace(campaign, q=campaign.q[:, [0, 2, 1, 3, 4, 5]])


UNTRUSTED = {
    # case: (method, configurations, seed, robot, workspace, edit, extra argv, expected status, words in stderr);
    # the position campaigns are simulated in the base frame, so they are calibrated with --frame base
    "wrong robot": (MethodSpec("position"), 200, 3, load_robot(ROOT / "robots" / "second_hexapod.toml"),
                    Workspace(), _in_reach_of_table_1, ["--frame", "base"], "no-descent", ["damping reached its cap"]),
    "swapped legs": (MethodSpec("position"), 120, 3, TABLE_1, Workspace(), _swap_legs_2_and_3, ["--frame", "base"],
                     "max-iterations", ["maximum number of iterations"]),
    "degrees": (MethodSpec("inclinometers"), 100, 4, TABLE_1, Workspace(rotation=math.radians(1.5)),
                lambda c: replace(c, alpha=np.degrees(c.alpha)), [], "max-iterations",
                ["maximum number of iterations", "look like degrees"]),
    "max iterations": (MethodSpec("position"), 100, 9, TABLE_1, Workspace(), None, ["--frame", "base", "--max-iterations", "1"],
                       "max-iterations", ["maximum number of iterations (1)"]),
    "damping cap": (MethodSpec("position"), 100, 9, TABLE_1, Workspace(),
                    lambda c: replace(c, position=1000 * c.position), ["--frame", "base"], "no-descent",
                    ["damping reached its cap", "millimetres"]),
    "noise understated 3x": (MethodSpec("position"), 100, 9, TABLE_1, Workspace(), None,
                             ["--frame", "base", "--noise", "q=6.667e-7,position=3.333e-6"], "converged",
                             ["larger than the stated noise"]),
}


@pytest.mark.parametrize("case", UNTRUSTED)
def test_an_untrusted_calibration_exits_3_writes_its_json_and_no_robot_file(tmp_path, capsys, case):
    spec, n, seed, robot, workspace, edit, argv, status, words = UNTRUSTED[case]
    data = _simulated_csv(tmp_path / "camp.csv", spec, n, seed, robot=robot, workspace=workspace, edit=edit)
    result, robot_out = tmp_path / "result.json", tmp_path / "cal.toml"
    code, text, err = run(capsys, "calibrate", "--data", data, "--out", result, "--robot-out", robot_out, *argv)
    assert code == 3, (text, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcal: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]
    assert "cal.toml not written" in lines[0]
    out = json.loads(result.read_text())
    assert out["status"] == status and out["converged"] is (status == "converged")
    assert set(out["fit"]) >= {"chi2", "dof", "reduced_chi2", "noise_scale", "p_value", "consistent", "linear"}
    assert not robot_out.exists()
    if case == "noise understated 3x":
        assert out["fit"]["p_value"] < 0.001 and out["fit"]["consistent"] is False
    if case == "degrees":
        assert "degrees" in out["fit"]["advice"]
    code, _, _ = run(capsys, "calibrate", "--data", data, "--out", result, "--robot-out", robot_out, "--force", *argv)
    assert code == 3 and robot_out.exists()          # --force writes it, and the status stays 3


def test_a_nan_during_the_fit_exits_3_with_the_non_finite_status(tmp_path, capsys, monkeypatch):
    calibrate_module = importlib.import_module("gcal.estimation.calibration")
    data = _simulated_csv(tmp_path / "camp.csv", MethodSpec("position"), 100, 9)
    real, calls = calibrate_module.residual_blocks, []

    def poisoned(problem, state):
        blocks = real(problem, state)
        calls.append(1)
        if len(calls) > 1:
            blocks[0].error[0, 2] = np.nan
        return blocks
    monkeypatch.setattr(calibrate_module, "residual_blocks", poisoned)
    result, robot_out = tmp_path / "result.json", tmp_path / "cal.toml"
    code, _, err = run(capsys, "calibrate", "--data", data, "--out", result, "--robot-out", robot_out)
    assert code == 3 and "NaN" in err and len(err.strip().splitlines()) == 1
    assert json.loads(result.read_text())["status"] == "non-finite" and not robot_out.exists()


def test_the_noise_scale_estimate_is_said_in_the_summary_and_json(tmp_path, capsys):
    data = _simulated_csv(tmp_path / "camp.csv", MethodSpec("position"), 100, 9)
    result = tmp_path / "result.json"
    code, text, _ = run(capsys, "calibrate", "--data", data, "--out", result, "--noise-scale", "estimate")
    assert code == 0 and "--noise-scale estimate" in text and "residuals agree with the stated noise" in text
    out = json.loads(result.read_text())
    assert out["noise_scale_applied"] is True and out["status"] == "converged" and out["fit"]["consistent"]


def test_exit_codes_are_in_the_help(capsys):
    for argv in (["--help"], ["calibrate", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = capsys.readouterr().out
        assert "exit status" in text and "0 success" in text and "2 bad input" in text and "3 the computation ran" in text


@pytest.mark.parametrize("row", PAPER_ROWS, ids=[row.slug for row in PAPER_ROWS])
def test_identify_json_is_written_for_every_method_of_the_paper_table(tmp_path, capsys, row):
    spec = row.spec
    argv = ["identify", "--method", spec.method, "--json", tmp_path / "id.json"]
    if spec.locked:
        argv += ["--locked", ",".join(spec.locked)]
    if spec.encoders:
        argv += ["--encoders", ",".join(f"{i}.{j}" for i, j in spec.encoders)]
    code, text, _ = run(capsys, *argv)
    assert code == 0
    data = json.loads((tmp_path / "id.json").read_text())      # strict JSON: no Infinity or NaN
    assert data["rank"] == row.rank
    if data["non_identifiable"]:
        assert data["rank_gap_decades"] > 8
    else:
        assert data["rank_gap_decades"] is None and "nothing dropped" in text


def test_positions_in_millimetres_in_a_trackers_own_frame_are_named_as_millimetres(tmp_path, capsys):
    """In an instrument frame the registration absorbs the size of the values; their spread still gives them away."""
    data = tmp_path / "tracker.csv"
    code, _, err = run(capsys, "simulate", "--method", "position", "--configs", "80", "--seed", "7",
                       "--instrument-frame", "2.5,0,0.3,0,0,40", "--out", data)
    assert code == 0, err
    campaign = read_campaign(data)
    in_mm = tmp_path / "tracker_mm.csv"
    in_mm.write_text(campaign_csv(replace(campaign, measurements={**campaign.measurements,
                                                                 "position": 1000 * campaign.position})))
    code, _, err = run(capsys, "calibrate", "--data", in_mm, "--holdout", "0.25", "--out", tmp_path / "r.json")
    lines = err.strip().splitlines()
    assert code == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert "positions look like millimetres" in lines[0] and "give the positions in metres" in lines[0]
