"""A robot with more than six legs: ``robots/eight_legs.toml``, a redundantly actuated hexapod.

With ``n = 8`` legs there are ``P = 7n = 56`` geometry parameters. The paper's
convention carries over: the frame-defining joints are 1, 2 and n, the pose
method identifies all ``P``, the position method ``P − 3`` (``yB2 zB2 zBn``),
the self-calibration methods ``P − 12`` (the frame coordinates of joints 1, 2
and n). The rows of ``W`` a six-leg robot does not have (the ``n − 6``
directions of the exact leg rows that no pose change reaches) are checked
against a direct kinematic model run on a perturbed robot, and the ranks
against GTSAM's elimination of the noisy campaign's graph.
"""
import functools
import json
from pathlib import Path

import gtsam
import numpy as np
import pytest

from gcal.factors import keys
from gcal.estimation.calibration import calibrate
from gcal.io.campaign import Campaign, read_campaign, write_campaign
from gcal.cli import main
from gcal.factors.encoders import make_encoder_factor
from gcal.factors.registry import geometry_vector, nominal_values
from gcal.factors.leg_length import make_leg_length_factor, residual_leg_readings
from gcal.factors.locked_joint import make_locked_sjoint_factor, make_locked_ujoint_factor
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import analyse, exact_leg_elimination, geometry_jacobian, identify_problem
from gcal.model.kinematics import direct_kinematics, home_pose, leg_jacobian, leg_lengths, readings
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import INCLINOMETER_GAUGE, identify_method
from gcal.model.parameters import Layout, frame_names
from gcal.model.robot import Robot
from gcal.io.robot_file import load_robot, robot_toml
from gcal.simulation.simulator import perturb_robot, sample_poses, simulate_campaign
from tests.factors.jacobians import assert_jacobians_match_numerical, unit_noise

ROBOT_FILE = Path(__file__).resolve().parent.parent / "robots" / "eight_legs.toml"
ROBOT = load_robot(ROBOT_FILE)
N = ROBOT.n_legs
P = 7 * N
FRAME = set(frame_names(N))

SPECS = {
    "pose": MethodSpec("pose", n_legs=N),
    "position": MethodSpec("position", n_legs=N),
    "inclinometers": MethodSpec("inclinometers", n_legs=N),
    "locked U1,S4": MethodSpec("locked", locked=("U1", "S4"), n_legs=N),
    "encoders 1.1": MethodSpec("encoders", encoders=((1, 1),), n_legs=N),
    "encoders 1.1,1.2,3.1,3.2,5.1,5.2": MethodSpec("encoders", encoders=((1, 1), (1, 2), (3, 1), (3, 2), (5, 1),
                                                                          (5, 2)), n_legs=N),
    "encoders 8.1,8.2": MethodSpec("encoders", encoders=((8, 1), (8, 2)), n_legs=N),
}
# Expected rank and non-identifiable set (None: only the count is stated, see the inclinometer test).
EXPECTED = {
    "pose": (P, set()),
    "position": (P - 3, {"yB2", "zB2", f"zB{N}"}),
    "inclinometers": (P + 1 - 7, None),
    "locked U1,S4": (P - 12, FRAME),
    "encoders 1.1": (P - 12, FRAME),
    "encoders 1.1,1.2,3.1,3.2,5.1,5.2": (P - 12, FRAME),
    "encoders 8.1,8.2": (P - 12, FRAME),
}


@functools.cache
def identified(name):
    return identify_method(ROBOT, SPECS[name])


# --- the robot file and the names -----------------------------------------------------------------

def test_the_robot_file_follows_the_paper_frame_convention_and_is_well_conditioned_at_home():
    assert N == 8 and ROBOT.base.shape == ROBOT.platform.shape == (8, 3) and ROBOT.offsets.shape == (8,)
    for points in (ROBOT.base, ROBOT.platform):
        assert np.all(points[0] == 0) and points[1, 1] == points[1, 2] == 0 and points[N - 1, 2] == 0
    R, t = home_pose(ROBOT)
    lengths = leg_lengths(R[None], t[None], ROBOT)[0]
    lo, hi = ROBOT.leg_length
    assert hi - lo >= 0.3 and np.all((lengths > lo) & (lengths < hi))
    assert np.linalg.cond(leg_jacobian(R[None], t[None], ROBOT)[0]) < 30


def test_names_and_priority_order_for_eight_legs():
    layout = ROBOT.layout()
    names = layout.names
    assert len(names) == P and names[:3] == ("xA1", "yA1", "zA1") and names[3 * N - 1] == "zA8"
    assert names[3 * N:3 * N + 3] == ("xB1", "yB1", "zB1") and names[-1] == "qoff8"
    order = layout.priority_order()
    assert sorted(order) == sorted(names)
    assert order[:N] == tuple(f"qoff{i}" for i in range(1, N + 1))
    assert order[-12:] == ("xA1", "yA1", "yA2", "zA1", "zA2", "zA8", "xB1", "yB1", "yB2", "zB1", "zB2", "zB8")
    priority_2 = order[N:-12]
    assert len(priority_2) == 2 * (3 * N - 6)
    assert priority_2[:N - 1] == tuple(f"xA{i}" for i in range(2, N + 1))
    assert [n for n in priority_2 if n.startswith("zA")] == [f"zA{i}" for i in range(3, N)]
    g = np.random.default_rng(0).normal(size=P)
    moved = ROBOT.with_vector(layout, g)
    np.testing.assert_array_equal(geometry_vector(moved, layout), g)
    assert moved.base[N - 1, 2] == g[layout.index("zA8")] and moved.offsets[N - 1] == g[layout.index("qoff8")]


def test_a_six_leg_layout_keeps_the_paper_names():
    assert Layout().priority_order()[-12:] == ("xA1", "yA1", "yA2", "zA1", "zA2", "zA6",
                                               "xB1", "yB1", "yB2", "zB1", "zB2", "zB6")
    assert Layout().size == 42 and Layout(measured=("gamma",)).index("gamma") == 42


def test_the_robot_file_round_trips(tmp_path):
    (tmp_path / "r.toml").write_text(robot_toml(ROBOT))
    back = load_robot(tmp_path / "r.toml")
    for attr in ("base", "platform", "offsets"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(ROBOT, attr))
    assert nominal_values(back) == nominal_values(ROBOT)


def test_a_campaign_of_twelve_legs_round_trips_with_two_digit_columns(tmp_path):
    # Six pairs of legs, laid out as in eight_legs.toml: 60° sectors instead of 90°.
    base, platform = (np.radians(np.ravel([[60 * k + lo, 60 * k + hi] for k in range(6)])) for lo, hi in ((10, 50),
                                                                                                        (20, 40)))
    ring = lambda angles, radius: radius * np.c_[np.cos(angles), np.sin(angles), np.zeros(len(angles))]  # noqa: E731
    robot = Robot("twelve", base=ring(base, 0.6), platform=ring(platform, 0.3), offsets=np.full(12, 0.8),
                  leg_length=(0.8, 1.2))
    spec = MethodSpec("encoders", encoders=((12, 1), (10, 2)), encoder_offsets=True, n_legs=12)
    assert spec.layout().names[-2:] == ("t1off12", "t2off10") and geometry_vector(robot, spec.layout()).shape == (7 * 12 + 2,)
    campaign, _, _ = simulate_campaign(robot, spec, 5, np.random.default_rng(0))
    write_campaign(campaign, tmp_path / "c.csv")
    assert tmp_path.joinpath("c.csv").read_text().splitlines()[0].endswith("q12,theta2_10,theta1_12")
    back = read_campaign(tmp_path / "c.csv", 12)
    np.testing.assert_array_equal(back.q, campaign.q)
    np.testing.assert_array_equal(back.encoders, campaign.encoders)


# --- direct kinematics by least squares -----------------------------------------------------------

def test_dkm_inverts_exact_readings_and_finds_the_least_squares_pose_of_noisy_ones():
    rng = np.random.default_rng(0)
    R, t = sample_poses(ROBOT, 40, rng)
    R1, t1, ok = direct_kinematics(readings(R, t, ROBOT), ROBOT)
    assert ok.all()
    np.testing.assert_allclose(t1, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R1, R, rtol=0, atol=1e-12)
    noisy = readings(R, t, ROBOT) + rng.normal(0.0, 1e-5, (40, N))
    R2, t2, ok = direct_kinematics(noisy, ROBOT)
    assert ok.all()
    e = leg_lengths(R2, t2, ROBOT) - (noisy + ROBOT.offsets)
    assert np.abs(e).max() > 1e-6                       # redundant noisy readings: no pose fits them exactly
    gradient = np.einsum("nli,nl->ni", leg_jacobian(R2, t2, ROBOT), e)
    assert np.abs(gradient).max() < 1e-13               # but the pose found is a stationary point of ‖e‖²
    assert np.abs(t2 - t).max() < 3e-4                  # 10 µm of leg noise, amplified by the conditioning


# --- the exact-leg elimination ------------------------------------------------------------------------

def test_exact_leg_elimination_is_the_first_order_dkm_of_a_perturbed_robot():
    """``K`` predicts how the least-squares DKM pose moves, ``Q2ᵀH_G`` the leg residual it leaves."""
    rng = np.random.default_rng(3)
    layout = ROBOT.layout()
    R, t = sample_poses(ROBOT, 5, rng)
    q = readings(R, t, ROBOT)
    _, H_pose, H_geom = residual_leg_readings(R, t, geometry_vector(ROBOT, layout), layout, q)
    K, redundant = exact_leg_elimination(H_pose, H_geom)
    assert K.shape == (5, 6, P) and redundant.shape == (5, N - 6, P)
    dg = rng.normal(0.0, 1e-7, P)
    moved = ROBOT.with_vector(layout, geometry_vector(ROBOT, layout) + dg)
    R1, t1, ok = direct_kinematics(q, moved, R, t)
    assert ok.all()
    # A pose change of ~1e-6 is predicted to first order: the second-order rest is ~1e-12.
    np.testing.assert_allclose(t1 - t, -np.einsum("nij,j->ni", R @ K[:, 3:], dg), rtol=0, atol=2e-11)
    residual = leg_lengths(R1, t1, moved) - (q + moved.offsets)
    np.testing.assert_allclose(np.linalg.norm(residual, axis=1), np.linalg.norm(redundant @ dg, axis=1),
                               rtol=1e-4, atol=1e-15)


# --- ranks with the default campaign sizes ------------------------------------------------------------

@pytest.mark.parametrize("name", SPECS)
def test_ranks_and_non_identifiable_sets(name):
    ident = identified(name)
    rank, expected = EXPECTED[name]
    assert ident.n_configurations == SPECS[name].default_configurations()
    assert ident.rank == rank, ident.non_identifiable
    if expected is not None:
        assert set(ident.non_identifiable) == expected
    assert ident.rank_gap_decades > 8


def test_the_leg_readings_alone_identify_all_but_the_frame_coordinates():
    """The n − 6 rows of W that six legs do not have: a redundant robot calibrates itself from its own legs."""
    R, t = sample_poses(ROBOT, 60, np.random.default_rng(0))
    problem = Problem(ROBOT, Campaign.empty(readings(R, t, ROBOT)), ROBOT.layout())
    ident = identify_problem(problem, initial_state(problem, guess=(R, t)), method="legs only")
    assert ident.n_equations == 60 * (N - 6)
    assert ident.rank == P - 12 and set(ident.non_identifiable) == FRAME and ident.rank_gap_decades > 8


def test_inclinometers_leave_four_base_and_three_platform_parameters_with_the_paper_gauge_admissible():
    ident = identified("inclinometers")
    assert sorted(n[1] for n in ident.non_identifiable) == ["A"] * 4 + ["B"] * 3
    assert ident.admissible_gauge(INCLINOMETER_GAUGE)


@pytest.mark.parametrize("name", ["position", "locked U1,S4", "encoders 1.1"])
def test_the_marginal_information_of_the_noisy_graph_gives_the_same_rank_and_set(name):
    """GTSAM's QR elimination of the whitened graph (legs with noise) against W with the legs exact."""
    spec = SPECS[name]
    campaign, _, _ = simulate_campaign(ROBOT, spec, spec.default_configurations(), np.random.default_rng(0))
    problem = Problem(ROBOT, campaign, spec.layout(), Noise())
    state = initial_state(problem)
    paper = identify_problem(problem, state, method=name)
    W = geometry_jacobian(problem, state)
    marginal = analyse(W, problem.layout.names, problem.layout.priority_order(), method=name,
                       n_configurations=campaign.n, n_equations=W.shape[0])
    assert marginal.rank == paper.rank == EXPECTED[name][0]
    assert marginal.non_identifiable == paper.non_identifiable


# --- Jacobians of the factors on eight legs ------------------------------------------------------------

def _pose_and_geometry(seed, layout):
    rng = np.random.default_rng(seed)
    R, t = home_pose(ROBOT)
    pose = gtsam.Pose3(gtsam.Rot3(R).retract(rng.normal(scale=0.1, size=3)), t + rng.normal(scale=0.03, size=3))
    return pose, geometry_vector(ROBOT, layout) + rng.normal(scale=0.01, size=layout.size), rng


@pytest.mark.parametrize("seed", range(3))
def test_leg_length_and_encoder_jacobians_match_numerical(seed):
    layout = ROBOT.layout(measured=("t1off8", "t2off7"))
    pose, g, rng = _pose_and_geometry(seed, layout)
    X, G = keys.pose(0), keys.GEOMETRY
    legs = make_leg_length_factor(X, G, rng.normal(0.2, 0.01, N), layout, unit_noise(N))
    assert_jacobians_match_numerical(legs, {X: pose, G: g})
    angles = ((8, 1), (7, 2), (2, 1), (5, 2))         # legs 1, 2, 8 define F_0; 5 and 7 do not
    encoders = make_encoder_factor(X, G, angles, rng.normal(scale=0.1, size=4), layout, unit_noise(4))
    assert_jacobians_match_numerical(encoders, {X: pose, G: g})


@pytest.mark.parametrize("leg", [1, 7, 8])
def test_locked_joint_jacobians_match_numerical(leg):
    layout = ROBOT.layout()
    pose, g, rng = _pose_and_geometry(leg, layout)
    X, G, L = keys.pose(0), keys.GEOMETRY, keys.lock_set(0)
    ujoint = make_locked_ujoint_factor(X, G, L, leg, layout, unit_noise(2))
    assert_jacobians_match_numerical(ujoint, {X: pose, G: g, L: rng.normal(scale=0.2, size=2)})
    sjoint = make_locked_sjoint_factor(X, G, L, leg, layout, unit_noise(3))
    assert_jacobians_match_numerical(sjoint, {X: pose, G: g, L: gtsam.Rot3.Expmap(rng.normal(scale=0.3, size=3))})


# --- recovery ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["pose", "position", "locked U1,S4", "encoders 8.1,8.2"])
def test_with_noise_every_identifiable_parameter_is_recovered_within_4_sigma(name):
    spec = SPECS[name]
    rng = np.random.default_rng(11)
    truth = perturb_robot(ROBOT, spec.layout(), identified(name).identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec, spec.default_configurations(), rng, noise=Noise())
    problem = Problem(ROBOT, campaign, spec.layout(), Noise())
    result = calibrate(problem, method=spec.describe())
    assert result.converged and result.trusted, (result.message, result.fit)
    idx = problem.layout.indices(identified(name).identifiable)
    assert set(result.identifiability.identifiable) == set(identified(name).identifiable)
    z = (result.estimate[idx] - geometry_vector(truth, problem.layout)[idx]) / result.std[idx]
    assert np.all(result.std[idx] > 0)
    assert np.abs(z).max() < 4, dict(zip(np.array(problem.layout.names)[idx], np.round(z, 2)))
    nominal_error = np.linalg.norm(geometry_vector(ROBOT, problem.layout)[idx] - geometry_vector(truth, problem.layout)[idx])
    assert np.linalg.norm(result.estimate[idx] - geometry_vector(truth, problem.layout)[idx]) < nominal_error / 3


# --- through the command line ------------------------------------------------------------------------

def test_identify_simulate_calibrate_through_the_cli(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["identify", "--method", "encoders", "--encoders", "8.1,7.2", "--robot", str(ROBOT_FILE),
                 "--json", str(tmp_path / "i.json")]) == 0
    ident = json.loads((tmp_path / "i.json").read_text())
    assert ident["n_params"] == P and ident["rank"] == P - 12 and set(ident["non_identifiable"]) == FRAME
    assert main(["simulate", "--method", "locked", "--locked", "U8,S1", "--robot", str(ROBOT_FILE), "--seed", "2",
                 "--out", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert [h for h in header if h.startswith("q")] == [f"q{i}" for i in range(1, N + 1)]
    assert read_campaign(out, N).lock_sets()[0][:2] in {("U", 8), ("S", 1)}
    assert main(["calibrate", "--data", str(out), "--robot", str(ROBOT_FILE), "--out", str(tmp_path / "r.json"),
                 "--robot-out", str(tmp_path / "r.toml")]) == 0
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["converged"] and result["rank"] == P - 12 and len(result["parameters"]) == P
    assert load_robot(tmp_path / "r.toml").n_legs == N
    capsys.readouterr()


def test_plan_then_simulate_the_plan_then_calibrate(tmp_path, capsys):
    plan, data = tmp_path / "plan.csv", tmp_path / "c.csv"
    common = ["--method", "locked", "--locked", "U8,S1", "--robot", str(ROBOT_FILE)]
    assert main(["plan", *common, "--configs", "30", "--pool", "500", "--out", str(plan)]) == 0
    header = plan.read_text().splitlines()[0].split(",")
    assert header[:N + 1] == ["config"] + [f"q{i}" for i in range(1, N + 1)] and header[-2:] == ["lock", "lock_set"]
    assert main(["simulate", *common, "--plan", str(plan), "--out", str(data)]) == 0
    assert main(["calibrate", "--data", str(data), "--robot", str(ROBOT_FILE), "--out", str(tmp_path / "r.json")]) == 0
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["rank"] == P - 12 and result["fit"]["consistent"]
    capsys.readouterr()


def test_export_json_writes_eight_legs_and_linuxcnc_refuses_them(tmp_path, capsys):
    assert main(["export", str(ROBOT_FILE), "--format", "json", "--units", "m", "--out", str(tmp_path / "r.json")]) == 0
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["n_joints"] == N and [j["leg"] for j in data["joints"]] == list(range(1, N + 1))
    np.testing.assert_array_equal([j["base"] for j in data["joints"]], ROBOT.base)
    capsys.readouterr()
    assert main(["export", str(ROBOT_FILE), "--format", "linuxcnc", "--out", str(tmp_path / "r.hal")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcal: error: ") and "6 struts" in err[0] and "8 legs" in err[0]
    assert not (tmp_path / "r.hal").exists()


# --- bad input: exit 2, one line naming the key ---------------------------------------------------------

def _robot_text(**changes):
    lines = {key: value for key, value in (line.split(" = ", 1) for line in robot_toml(ROBOT).splitlines())}
    lines.update(changes)
    return "\n".join(f"{k} = {v}" for k, v in lines.items()) + "\n"


FIVE = "[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0]]"
SIX = "[[0, 0, 0], [0.1, 0, 0], [0.3, 0.4, 0], [0.2, 0.5, 0], [-0.2, 0.5, 0], [-0.2, 0.4, 0]]"
BAD_ROBOTS = {
    "five legs": (_robot_text(base=FIVE, platform=FIVE, offsets="[0.8, 0.8, 0.8, 0.8, 0.8]"),
                  ["'base'", "at least 6 rows"]),
    "platform of six rows for eight legs": (_robot_text(platform=SIX), ["'platform'", "8 rows", "one per leg"]),
    "seven offsets for eight legs": (_robot_text(offsets="[0.8, 0.8, 0.8, 0.8, 0.8, 0.8, 0.8]"),
                                     ["'offsets'", "8 numbers"]),
    "encoder offsets of six legs": (_robot_text(encoder_offsets="[[0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]]"),
                                    ["'encoder_offsets'", "8 rows"]),
    "A1, A2, A8 collinear": (_robot_text(base=robot_toml(ROBOT).split("base = ")[1].split("\n")[0].replace(
        "[-0.2196, 0.2196, 0.0]]", "[0.3, 0.0, 0.0]]")), ["'base'", "A1, A2 and A8"]),
}


@pytest.mark.parametrize("case", BAD_ROBOTS, ids=list(BAD_ROBOTS))
def test_a_bad_n_leg_robot_file_is_one_line_and_status_2(tmp_path, capsys, case):
    text, words = BAD_ROBOTS[case]
    (tmp_path / "r.toml").write_text(text)
    code = main(["identify", "--method", "pose", "--robot", str(tmp_path / "r.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("gcal: error: robot file "), err
    for word in words:
        assert word in err[0], err[0]


@pytest.fixture(scope="module")
def six_leg_campaign(tmp_path_factory):
    path = tmp_path_factory.mktemp("six") / "c.csv"
    assert main(["simulate", "--method", "position", "--configs", "30", "--out", str(path)]) == 0
    return path


@pytest.mark.parametrize("argv, words", [
    (["identify", "--method", "encoders", "--encoders", "9.1"], ["encoder 9.1", "1…8"]),
    (["identify", "--method", "locked", "--locked", "U1,S9"], ["'S9'", "U1…U8"]),
    (["calibrate", "--data", "SIX"], ["campaign file", "'q7'", "q1…q8"]),
])
def test_options_and_campaigns_naming_legs_beyond_the_robot_are_refused(tmp_path, capsys, six_leg_campaign, argv,
                                                                        words):
    argv = [str(six_leg_campaign) if a == "SIX" else a for a in argv] + ["--robot", str(ROBOT_FILE)]
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("gcal: error: "), err
    for word in words:
        assert word in err[0], err[0]


def test_a_six_leg_robot_still_refuses_a_seventh_leg(capsys):
    assert main(["identify", "--method", "encoders", "--encoders", "7.1"]) == 2
    err = capsys.readouterr().err
    assert "encoder 7.1" in err and "1…6" in err
