"""Plans: assembled, deterministic, better than random campaigns; the plan and candidate files; the plan CLI."""
import json

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.planning import plan as P
from gcal.analysis.accuracy import accuracy
from gcal.estimation.calibration import calibrate
from gcal.io.campaign import read_campaign
from gcal.estimation.graph import Problem
from gcal.io.noise import Noise
from gcal.analysis.paper import identify_method
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot
from gcal.simulation.simulator import measure, perturb_robot, sample_poses
from tests.conftest import PLAN_SPECS as SPECS, assert_one_line_error as one_line_error, run_cli as run


def test_the_plan_is_deterministic_for_a_seed_and_beats_random_selection():
    a = P.make_plan(TABLE_1, SPECS["position"], 30, pool_size=2000, criterion="max-std", seed=0)
    b = P.make_plan(TABLE_1, SPECS["position"], 30, pool_size=2000, criterion="max-std", seed=0)
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_array_equal(a.std, b.std)
    assert a.equivalent_random >= 4 * 30          # the benchmark's target for max-std on position
    assert a.random_std > 2.5 * a.largest[1]


def test_a_planned_campaign_calibrates_within_4_sigma_and_more_accurately_than_as_many_random():
    # Held-out accuracy against *three times* as many random configurations does not hold
    # (docs/planning.md gives the numbers): this test checks the same-size comparison, over 3 trials.
    spec, n = SPECS["position"], 30
    candidates = P.sample_candidates(TABLE_1, spec, 3000, np.random.default_rng(5))
    plan = P.make_plan(TABLE_1, spec, n, candidates=candidates, criterion="d", seed=5, compare=False)
    ident = identify_method(TABLE_1, spec)
    noise = Noise()
    planned_rms, random_rms = [], []
    for trial in range(3):
        rng = np.random.default_rng([6, trial])
        true = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
        planned = P.Candidates(plan.world_R_ee, plan.world_t_ee, plan.lock, plan.lock_set, "plan")
        R, t = P.commanded_poses(true, TABLE_1, planned, plan.q)
        result = calibrate(Problem(TABLE_1, measure(true, spec, R, t, rng, noise), spec.layout(), noise),
                           method="position")
        free = [result.names.index(p) for p in plan.names]
        error = (result.estimate - geometry_vector(true, spec.layout()))[free]
        assert np.all(np.abs(error) < 4 * result.std[free])
        np.testing.assert_allclose(result.std[free], plan.std, rtol=0.05)    # linearised at the truth, not nominal
        rows = rng.choice(candidates.n, n, replace=False)
        R1, t1 = candidates.world_R_ee[rows], candidates.world_t_ee[rows]
        random = calibrate(Problem(TABLE_1, measure(true, spec, R1, t1, rng, noise), spec.layout(), noise),
                           method="position")
        held = measure(true, spec, *sample_poses(true, 300, rng))          # exact: the error is the model's alone
        planned_rms.append(accuracy(result.robot, held).position.rms)
        random_rms.append(accuracy(random.robot, held).position.rms)
    assert np.all(np.array(planned_rms) < np.array(random_rms)), (planned_rms, random_rms)


# --- command line ----------------------------------------------------------------------------------


def test_plan_cli_writes_the_plan_file_json_and_plots_and_simulate_measures_exactly_there(tmp_path, capsys):
    out, js, plots = tmp_path / "plan.csv", tmp_path / "plan.json", tmp_path / "plots"
    code, text, err = run(capsys, "plan", "--method", "position", "--configs", "24", "--pool", "600", "--criterion",
                          "max-std", "--workers", "1", "--frame", "base", "--out", out, "--json", js, "--plots", plots)
    assert code == 0, err
    assert "equivalent" in text and "largest σ" in text
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["config"] + [f"q{i}" for i in range(1, 7)] + list(P.TARGET_COLUMNS)
    data = json.loads(js.read_text())
    assert data["criterion"] == "max-std" and data["n_configurations"] == 24 and len(data["parameters"]) == 39
    assert data["frame"] == "base" and "frame         base" in text
    assert data["equivalent_random"]["configurations"] >= 24
    assert {p.name for p in plots.iterdir()} == {"sigma_vs_configurations.png", "planned_poses.png"}
    campaign_file = tmp_path / "campaign.csv"
    code, _, err = run(capsys, "simulate", "--method", "position", "--plan", out, "--noise-free", "--out",
                       campaign_file)
    assert code == 0, err
    campaign = read_campaign(campaign_file)
    planned, q, config = P.read_targets(out, TABLE_1, SPECS["position"], need_q=True, what="plan")
    np.testing.assert_allclose(campaign.q, q, atol=1e-12)      # the user commands q, the true robot goes there
    assert campaign.extra["config"] == config
    true = load_robot(campaign_file.with_suffix(".truth.toml"))
    offset = np.linalg.norm(campaign.position - planned.world_t_ee, axis=1)
    assert 1e-5 < offset.max() < 0.02                          # the true robot lands near, not on, the targets
    assert true.name.endswith("truth")
    noisy = tmp_path / "noisy.csv"                             # measured with noise, the plan calibrates
    code, _, err = run(capsys, "simulate", "--method", "position", "--plan", out, "--out", noisy)
    assert code == 0, err
    code, _, err = run(capsys, "calibrate", "--data", noisy, "--out", tmp_path / "r.json")
    assert code == 0, err


def test_locked_plan_round_trip_keeps_the_lock_on_the_true_robot(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    code, _, err = run(capsys, "plan", "--method", "locked", "--configs", "18", "--pool", "600", "--workers", "1",
                       "--out", out)
    assert code == 0, err
    assert out.read_text().splitlines()[0].endswith("lock,lock_set")
    campaign_file = tmp_path / "c.csv"
    code, _, err = run(capsys, "simulate", "--method", "locked", "--plan", out, "--out", campaign_file)
    assert code == 0, err
    code, text, err = run(capsys, "calibrate", "--data", campaign_file)
    assert code == 0, err
    assert "rank         30" in text
    # the plan file is itself a valid candidate file
    code, _, err = run(capsys, "plan", "--method", "locked", "--configs", "18", "--candidates", out, "--workers", "1",
                       "--out", tmp_path / "again.csv")
    assert code == 0, err


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(str(x) for x in r) for r in rows) + "\n")
    return path


def _good_rows(n=40):
    R, t = sample_poses(TABLE_1, n, np.random.default_rng(8))
    from gcal.model.lie import matrix_to_quaternion
    return np.hstack([t, matrix_to_quaternion(R)])


@pytest.mark.parametrize("mutate, words", [
    (lambda h, r: (h[:-1], [x[:-1] for x in r]), ["missing column", "target_qz"]),
    (lambda h, r: (h, [r[0][:2] + ["abc"] + r[0][3:]] + r[1:]), ["row 1", "target_pz", "not a number"]),
    (lambda h, r: (h, r[:3] + [[x if j != 3 else 2.0 for j, x in enumerate(r[3])]] + r[4:]), ["row 4", "unit"]),
    (lambda h, r: (h, r[:1] + [[x if j != 2 else x + 0.6 for j, x in enumerate(r[1])]] + r[2:]), ["row 2", "leg"]),
    (lambda h, r: (h, r[:2] + [["nan"] + r[2][1:]] + r[3:]), ["row 3", "target_px"]),
])
def test_candidates_file_errors_name_file_row_and_column(tmp_path, capsys, mutate, words):
    header, rows = list(P.TARGET_COLUMNS), [list(map(float, r)) for r in _good_rows()]
    header, rows = mutate(header, rows)
    path = _write(tmp_path / "cand.csv", header, rows)
    out = tmp_path / "plan.csv"
    code, _, err = run(capsys, "plan", "--method", "position", "--configs", "20", "--candidates", path, "--out", out)
    one_line_error(code, err, "cand.csv", *words)
    assert not out.exists()


def test_candidates_file_q_must_match_the_nominal_robot(tmp_path, capsys):
    from gcal.model.kinematics import readings
    from gcal.model.lie import quaternion_to_matrix
    rows = _good_rows()
    q = readings(quaternion_to_matrix(rows[:, 3:]), rows[:, :3], TABLE_1)
    q[5, 2] += 1e-4
    path = _write(tmp_path / "cand.csv", [f"q{i}" for i in range(1, 7)] + list(P.TARGET_COLUMNS),
                  np.hstack([q, rows]).tolist())
    code, _, err = run(capsys, "plan", "--method", "position", "--configs", "20", "--candidates", path,
                       "--out", tmp_path / "p.csv")
    one_line_error(code, err, "row 6", "'q3'", "nominal")


def test_plan_cli_rejects_bad_options_before_working(tmp_path, capsys):
    out = tmp_path / "p.csv"
    for argv, words in (
        (["--pool", "100", "--candidates", "x.csv"], ["--pool", "--candidates"]),
        (["--criterion", "best"], ["--criterion"]),
        (["--workers", "0"], ["--workers"]),
        (["--scheduler", "localhost:8786"], ["--scheduler", "tcp://"]),
        (["--pool", "10"], ["--pool"]),
        (["--configs", "0"], ["--configs"]),
    ):
        args = ["plan", "--method", "position", "--out", out]
        if "--configs" not in argv:
            args += ["--configs", "20"]
        code, _, err = run(capsys, *args, *argv)
        one_line_error(code, err, *words)
    tmp_path.joinpath("adir").mkdir()
    code, _, err = run(capsys, "plan", "--method", "position", "--configs", "20", "--out", tmp_path / "adir")
    one_line_error(code, err, "--out", "directory")
    assert not out.exists()


def test_simulate_plan_rejects_configs_and_a_plan_of_another_method(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert run(capsys, "plan", "--method", "position", "--configs", "20", "--pool", "300", "--workers", "1",
               "--out", out)[0] == 0
    code, _, err = run(capsys, "simulate", "--method", "position", "--plan", out, "--configs", "5",
                       "--out", tmp_path / "c.csv")
    one_line_error(code, err, "--configs", "--plan")
    code, _, err = run(capsys, "simulate", "--method", "locked", "--plan", out, "--out", tmp_path / "c.csv")
    one_line_error(code, err, "plan file", "lock")
    assert not (tmp_path / "c.csv").exists()


def test_simulate_plan_refuses_an_instrument_frame(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    code, _, err = run(capsys, "plan", "--method", "position", "--configs", "20", "--pool", "300", "--workers", "1",
                       "--out", out)
    assert code == 0, err
    campaign = tmp_path / "campaign.csv"
    code, _, err = run(capsys, "simulate", "--method", "position", "--plan", out, "--instrument-frame",
                       "2,0,0.5,0,0,30", "--out", campaign)
    assert code == 2 and "--plan" in err and "--instrument-frame" in err and len(err.strip().splitlines()) == 1
    assert not campaign.exists()


def test_plan_cli_frame_estimate_says_so_and_is_for_positions_and_poses_only(tmp_path, capsys):
    out, js = tmp_path / "plan.csv", tmp_path / "plan.json"
    code, text, err = run(capsys, "plan", "--method", "position", "--frame", "estimate", "--configs", "24",
                          "--pool", "300", "--workers", "1", "--out", out, "--json", js)
    assert code == 0, err
    data = json.loads(js.read_text())
    assert data["frame"] == "estimate" and "frame         estimate" in text
    assert len(data["parameters"]) == 39 and {"frame_rx", "frame_z"} <= set(data["parameters"])
    for method in ("inclinometers",):
        code, _, err = run(capsys, "plan", "--method", method, "--frame", "estimate", "--configs", "24",
                           "--out", tmp_path / "x.csv")
        one_line_error(code, err, "--frame base", method)
    assert not (tmp_path / "x.csv").exists()


def test_plan_and_calibrate_share_one_default_frame(tmp_path, capsys):
    """Without --frame, plan predicts for the frame calibrate estimates by default: an instrument frame
    for positions and poses, the base frame for the other methods."""
    for method, frame in (("position", "estimate"), ("inclinometers", "base")):
        js = tmp_path / f"{method}.json"
        code, _, err = run(capsys, "plan", "--method", method, "--configs", "24", "--pool", "300", "--workers", "1",
                           "--out", tmp_path / f"{method}.csv", "--json", js)
        assert code == 0, err
        assert json.loads(js.read_text())["frame"] == frame
    from gcal.api import calibration_frame
    campaign = read_campaign(_simulated(tmp_path, capsys))
    assert calibration_frame(None, campaign) is True      # calibrate's default for positions: estimate


def _simulated(tmp_path, capsys):
    out = tmp_path / "campaign.csv"
    assert run(capsys, "simulate", "--method", "position", "--configs", "20", "--out", out)[0] == 0
    return out


def test_plan_workspace_bounds_the_candidates(tmp_path, capsys):
    from gcal.model.kinematics import home_pose
    from gcal.model.lie import logmap
    (tmp_path / "ws.toml").write_text("x = 0.05\ny = 0.04\nz = 0.03\nrot = 5\n")
    R0, t0 = home_pose(TABLE_1)
    for workspace in ("x=±0.05,y=0.04,z=±0.03,rot=5", str(tmp_path / "ws.toml")):
        out, js = tmp_path / "plan.csv", tmp_path / "plan.json"
        code, _, err = run(capsys, "plan", "--method", "position", "--configs", "20", "--pool", "300", "--workers",
                           "1", "--workspace", workspace, "--out", out, "--json", js)
        assert code == 0, err
        assert "±50 mm x, ±40 mm y, ±30 mm z, ±5° roll/pitch/yaw" in json.loads(js.read_text())["candidates"]
        planned, _, _ = P.read_targets(out, TABLE_1, SPECS["position"], need_q=True, what="plan")
        shift = np.abs(planned.world_t_ee - t0)
        # The plan file's numbers are written with 17 significant digits: exact to rounding.
        assert np.all(shift <= np.array([0.05, 0.04, 0.03]) + 1e-12)
        # Each of roll, pitch, yaw within 5°: the rotation angle from home within √3 · 5°.
        angles = np.linalg.norm(logmap(np.swapaxes(planned.world_R_ee, 1, 2) @ R0), axis=1)
        assert np.all(angles <= np.radians(5) * np.sqrt(3) + 1e-12)


@pytest.mark.parametrize("value, words", [
    ("x=abc", ["--workspace", "x", "non-negative"]),
    ("x=-0.1", ["--workspace", "x", "non-negative"]),
    ("rot=95", ["--workspace", "rot", "90"]),
    ("w=0.1", ["--workspace", "unknown key", "'w'"]),
    ("x=0.1,x=0.2", ["--workspace", "twice"]),
    ("x", ["--workspace", "key=value"]),
    ("condition=1", ["--workspace", "condition"]),
    ("missing.toml", ["--workspace", "missing.toml", "no such file"]),
    ("BAD", ["--workspace", "bad.toml", "unknown key"]),
])
def test_bad_workspace_exits_2_naming_the_flag(tmp_path, capsys, value, words):
    (tmp_path / "bad.toml").write_text("x = 0.1\nspeed = 3\n")
    value = str(tmp_path / "bad.toml") if value == "BAD" else value
    out = tmp_path / "p.csv"
    code, _, err = run(capsys, "plan", "--method", "position", "--configs", "20", "--workspace", value, "--out", out)
    one_line_error(code, err, *words)
    assert not out.exists()
def test_a_plan_with_a_leg_reading_column_of_a_leg_the_robot_lacks_is_refused_as_a_campaign_is(tmp_path, capsys):
    code, _, _ = run(capsys, "plan", "--method", "position", "--configs", "20", "--pool", "300",
                     "--out", tmp_path / "plan.csv")
    assert code == 0
    rows = (tmp_path / "plan.csv").read_text().splitlines()
    (tmp_path / "q7.csv").write_text("\n".join([rows[0] + ",q7"] + [r + ",0.1" for r in rows[1:]]) + "\n")
    code, _, err = run(capsys, "simulate", "--method", "position", "--plan", tmp_path / "q7.csv",
                       "--out", tmp_path / "c.csv")
    one_line_error(code, err, str(tmp_path / "q7.csv"), "'q7'", "names no leg of this robot")
    assert not (tmp_path / "c.csv").exists()
    code, _, err = run(capsys, "plan", "--method", "position", "--configs", "5", "--candidates", tmp_path / "q7.csv",
                       "--out", tmp_path / "p2.csv")
    one_line_error(code, err, "'q7'")
