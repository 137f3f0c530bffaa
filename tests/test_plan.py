"""Planning the configurations to measure: the predicted covariance, the search, the files, the claims."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcal import plan as P
from gcal.accuracy import accuracy
from gcal.calibrate import calibrate
from gcal.campaign import read_campaign
from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.graph import Problem
from gcal.lie import Frames
from gcal.lie import expmap
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.paper import frame_layout, identify_method
from gcal.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES
from gcal.robot import TABLE_1, load_robot
from gcal.simulate import measure, perturb_robot, sample_poses

ROOT = Path(__file__).resolve().parent.parent
SECOND = load_robot(ROOT / "robots" / "second_hexapod.toml")
SPECS = {"position": MethodSpec("position"), "encoders": MethodSpec("encoders", encoders=((1, 1),)),
         "locked": MethodSpec("locked", locked=("U1", "S4")), "pose": MethodSpec("pose"),
         "inclinometers": MethodSpec("inclinometers")}


def _info(robot, spec, size, seed=0, noise=Noise()):
    candidates = P.sample_candidates(robot, spec, size, np.random.default_rng(seed))
    ident = identify_method(robot, spec, seed=seed)
    return candidates, P.candidate_information(robot, spec, candidates, ident.identifiable, noise)


@pytest.mark.parametrize("method", ["position", "encoders", "locked", "pose", "inclinometers"])
def test_predicted_std_equals_what_calibrate_reports_at_those_configurations(method):
    spec = SPECS[method]
    noise = Noise(q=3e-6, position=2e-5, angle=1e-5, lock=2e-6)
    n = 30 if method != "encoders" else 48
    plan = P.make_plan(TABLE_1, spec, n, pool_size=400, noise=noise, seed=2, compare=False)
    locks = {"lock": plan.lock, "lock_set": plan.lock_set} if method == "locked" else {}
    campaign = measure(TABLE_1, spec, plan.world_R_ee, plan.world_t_ee, **locks)     # noise-free, nominal robot
    result = calibrate(Problem(TABLE_1, campaign, spec.layout(), noise), method=spec.describe())
    free = [result.names.index(n) for n in plan.names]
    assert np.all(result.identifiable[free]) and result.rank == len(plan.names)
    np.testing.assert_allclose(plan.std, result.std[free], rtol=1e-6)


# An instrument 2 m away, turned 30° about a tilted axis: a frame far from the planner's identity origin.
FAR = Frames(expmap(np.radians(30.0) * np.array([1.0, 2.0, 2.0]) / 3.0), np.array([2.0, 0.0, 0.0]))


@pytest.mark.parametrize("method, rank, size", [("position", 39, 48), ("pose", 42, 54)])
def test_frame_estimate_predicts_what_calibrate_frame_estimate_reports(method, rank, size):
    spec = SPECS[method]
    noise = Noise(q=3e-6, position=2e-5, orientation=1e-5)
    plan = P.make_plan(TABLE_1, spec, 30, pool_size=400, noise=noise, seed=2, compare=False, frame="estimate")
    layout = frame_layout(spec)
    assert plan.frame == "estimate" and plan.to_json()["frame"] == "estimate"
    assert layout.size == size and len(plan.names) == rank
    frames = INSTRUMENT_FRAME_NAMES + (TARGET_FRAME_NAMES if method == "pose" else ())
    assert set(frames) <= set(plan.names)                          # the frame charts are planned for
    base = P.make_plan(TABLE_1, spec, 30, pool_size=400, noise=noise, seed=2, compare=False)
    assert set(base.names) - set(plan.names)                      # the base coordinates the frame absorbs
    campaign = measure(TABLE_1, spec, plan.world_R_ee, plan.world_t_ee, frames=FAR)   # noise-free, nominal robot
    result = calibrate(Problem(TABLE_1, campaign, layout, noise), method=spec.describe())
    free = [result.names.index(n) for n in plan.names]
    assert np.all(result.identifiable[free]) and result.rank == rank
    np.testing.assert_allclose(plan.std, result.std[free], rtol=1e-6)


@pytest.mark.parametrize("method", ["position", "pose"])
def test_frame_estimate_prediction_does_not_depend_on_where_the_instrument_stands(method):
    spec = SPECS[method]
    candidates = P.sample_candidates(TABLE_1, spec, 120, np.random.default_rng(4))
    names = identify_method(TABLE_1, spec, frame=True).identifiable
    rows = np.arange(0, 120, 3)
    cov = [P.geometry_covariance(P.candidate_information(TABLE_1, spec, candidates, names, Noise(), frame=True,
                                                         frame_origin=origin), rows)
           for origin in (None, FAR)]
    np.testing.assert_allclose(np.sqrt(np.diag(cov[1])), np.sqrt(np.diag(cov[0])), rtol=1e-6)
    assert cov[0].shape == (len(names),) * 2


def test_rank_r_updates_equal_a_fresh_inverse_and_scans_equal_direct_evaluation():
    _, info = _info(TABLE_1, SPECS["locked"], 200, seed=1)
    rng = np.random.default_rng(0)
    rows = rng.choice(200, 40, replace=False)
    for criterion in P.CRITERIA:
        design = P._Design(info, criterion)
        design.reset(design.information(rows[:30]))
        design.chosen[rows[:30]] = True
        design.members = list(rows[:30])
        for k in rows[30:36]:
            design.update(int(k), 1)
        for k in rows[:4]:
            design.update(int(k), -1)
        M = design.information()
        np.testing.assert_allclose(design.M, M, rtol=1e-9, atol=1e-9 * np.abs(M).max())
        C = np.linalg.inv(M)
        np.testing.assert_allclose(design.C[:info.b, :info.b], C[:info.b, :info.b], rtol=1e-6,
                                   atol=1e-9 * np.abs(C[:info.b, :info.b]).max())
        FC = info.F @ C
        if criterion != "d":                       # D-optimality keeps only F_k C F_kᵀ
            np.testing.assert_allclose(design.G, FC, rtol=1e-6, atol=1e-8 * np.abs(FC).max())
        FCF = np.einsum("kap,kcp->kac", FC, info.F)
        np.testing.assert_allclose(design.Q, FCF, rtol=1e-6, atol=1e-8 * np.abs(FCF).max())
        members = np.flatnonzero(design.chosen)
        if criterion == "d":                       # an exchange scored without moving
            k, cand = members[3], np.flatnonzero(~design.chosen)[:8]
            for j, loss in zip(cand, design.exchange_losses_d(k, cand)):
                direct = _loss("d", P.geometry_covariance(info, np.r_[np.setdiff1d(members, [k]), j]), info)
                assert loss == pytest.approx(direct, rel=1e-7), (k, j)
        for sign, cand in ((1, np.flatnonzero(~design.chosen)[:8]), (-1, members[:8])):
            losses = design.scan(cand, sign)
            for k, loss in zip(cand, losses):
                new = np.setdiff1d(members, [k]) if sign < 0 else np.r_[members, k]
                cov = P.geometry_covariance(info, new)
                direct = _loss(criterion, cov, info)
                # The spectral criteria score only their shortlist (inf elsewhere); the smallest
                # eigenvalues of C carry the round-off of the updates, hence their looser tolerance.
                if np.isfinite(loss):
                    rel = 1e-7 if criterion in ("d", "a", "max-std") else 1e-5
                    assert loss == pytest.approx(direct, rel=rel, abs=1e-12), (criterion, sign, k)


def _loss(criterion, cov, info):
    idx = P.indices_of(cov, info.position_weight)
    if criterion == "d":
        return -math.log(idx["d"])
    if criterion in ("a", "max-std", "i"):
        return idx[criterion]
    return -idx[criterion]


@pytest.mark.parametrize("criterion", ["d", "max-std", "e", "i"])
def test_no_single_exchange_improves_the_final_design(criterion):
    _, info = _info(TABLE_1, SPECS["position"], 150, seed=3)
    search = P.optimise(info, 20, criterion)
    assert len(set(search.rows.tolist())) == 20
    best = _loss(criterion, P.geometry_covariance(info, search.rows), info)
    assert best == pytest.approx(search.loss, rel=1e-9)
    outside = np.setdiff1d(np.arange(150), search.rows)
    for i in range(20):
        for j in outside:
            trial = search.rows.copy()
            trial[i] = j
            cov = P.geometry_covariance(info, trial)
            if cov is not None:
                assert _loss(criterion, cov, info) >= best - 1e-9 * abs(best), (i, j)


def test_the_plan_is_deterministic_for_a_seed_and_beats_random_selection():
    a = P.make_plan(TABLE_1, SPECS["position"], 30, pool_size=2000, criterion="max-std", seed=0)
    b = P.make_plan(TABLE_1, SPECS["position"], 30, pool_size=2000, criterion="max-std", seed=0)
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_array_equal(a.std, b.std)
    assert a.equivalent_random >= 4 * 30          # the benchmark's target for max-std on position
    assert a.random_std > 2.5 * a.largest[1]


@pytest.mark.parametrize("robot", [TABLE_1, SECOND], ids=["table-1", "second"])
def test_equivalent_random_size_is_the_smallest_random_campaign_as_good(robot):
    plan = P.make_plan(robot, SPECS["encoders"], 42, pool_size=1500, criterion="d", seed=1)
    info = plan.curves["info"]
    randoms = P.RandomCampaigns(info, np.random.default_rng([1, 1]))
    n, target = plan.equivalent_random, plan.indices["max-std"]
    assert randoms.median(n) <= target < randoms.median(n - 1)
    assert n >= 3 * 42                              # the benchmark's target for d on encoders


def test_visiting_order_is_a_permutation_and_2_opt_only_shortens_the_path():
    rng = np.random.default_rng(4)
    q = rng.uniform(0, 0.3, (40, 6))
    path = P._short_path(q, q.mean(axis=0))
    assert sorted(path.tolist()) == list(range(40))
    length = np.sum(np.linalg.norm(np.diff(q[path], axis=0), axis=1))
    # nearest neighbour alone, from the same start
    order, left = [path[0]], set(range(40)) - {path[0]}
    while left:
        nxt = min(left, key=lambda j: np.linalg.norm(q[order[-1]] - q[j]))
        order.append(nxt)
        left.remove(nxt)
    assert length <= np.sum(np.linalg.norm(np.diff(q[order], axis=0), axis=1)) + 1e-12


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
        error = (result.estimate - true.vector(spec.layout()))[free]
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


def test_too_few_configurations_is_bad_input():
    _, info = _info(TABLE_1, SPECS["position"], 100)
    with pytest.raises(GcalInputError, match="identify"):
        P.optimise(info, 5, "d")
    with pytest.raises(GcalInputError, match="criterion"):
        P.optimise(info, 30, "f")


# --- command line ----------------------------------------------------------------------------------

def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, *words):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcal: error: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]


def test_plan_cli_writes_the_plan_file_json_and_plots_and_simulate_measures_exactly_there(tmp_path, capsys):
    out, js, plots = tmp_path / "plan.csv", tmp_path / "plan.json", tmp_path / "plots"
    code, text, err = run(capsys, "plan", "--method", "position", "--configs", "24", "--pool", "600", "--criterion",
                          "max-std", "--workers", "1", "--out", out, "--json", js, "--plots", plots)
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
    from gcal.lie import matrix_to_quaternion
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
    from gcal.kinematics import readings
    from gcal.lie import quaternion_to_matrix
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
