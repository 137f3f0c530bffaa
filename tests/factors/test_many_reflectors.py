"""Any number of reflectors: the rank for N = 3, 4, 5 against a numerical Jacobian, recovery with reflectors hidden,
and every refusal as one exit-2 line (the batched blocks against the factors for N = 4: test_reflectors.py)."""
import functools
import json

import numpy as np
import pytest

from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import identify_problem
from gcal.errors import GcalInputError
from gcal.factors.reflectors import MAX_REFLECTORS, MEASUREMENT, reflector_columns, reflector_names
from gcal.factors.registry import geometry_vector, nominal_values
from gcal.io.campaign import campaign_csv
from gcal.io.robot_file import robot_toml
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.lie import Frames, expmap
from gcal.model.parameters import frame_names
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.conftest import assert_one_line_error
from tests.factors.jacobians import assert_within_4_sigma, method_identifiability
from tests.factors.test_reflectors import closure_measurements

ORIGIN = Frames(expmap(np.array([0.1, -0.2, 0.7])), np.array([1.5, -0.4, 0.3]))
POSE_RANK = 42        # the pose method on Table 1: every geometry parameter


def spec(n):
    return MethodSpec("reflectors", reflectors=n)


@pytest.mark.parametrize("n", [3, 4, 5])
@pytest.mark.parametrize("frame", [False, True], ids=["base", "instrument"])
def test_the_rank_is_the_pose_methods_less_six_plus_three_per_reflector(n, frame):
    """42 − 6 + 3·N, from the SVD of central differences of the readings, independent of the factors.

    The step h leaves the null directions O(h²) of the leading singular value
    and the DKM solves to 1e-13 m: a gap of six decades or more separates them.
    """
    layout = spec(n).layout()
    layout = layout.__class__(measured=layout.measured, frame=True) if frame else layout
    assert layout.measured == tuple(name for j in range(1, n + 1) for name in reflector_names(j))
    campaign, _, _ = simulate_campaign(TABLE_1, spec(n), 15, np.random.default_rng(7))
    g0, h = geometry_vector(TABLE_1, layout), 1e-6
    J = np.column_stack([(closure_measurements(g0 + h * e, campaign.q, layout, ORIGIN)
                          - closure_measurements(g0 - h * e, campaign.q, layout, ORIGIN)) / (2 * h)
                         for e in np.eye(layout.size)])
    s = np.linalg.svd(J, compute_uv=False)
    expected = POSE_RANK - 6 + 3 * n
    assert int(np.sum(s > s[0] * 1e-6)) == expected
    assert s[expected - 1] / s[0] > 1e-4 and s[expected] / s[0] < 1e-8
    problem = Problem(TABLE_1, campaign, layout, frame_origin=ORIGIN if frame else None)
    assert identify_problem(problem, initial_state(problem), method="reflectors").rank == expected


def test_four_reflectors_some_hidden_at_some_configurations_recover_the_geometry_within_4_sigma():
    rng = np.random.default_rng(21)
    ident = method_identifiability(spec(4), "reflectors")
    assert ident.rank == POSE_RANK - 6 + 12 and set(ident.non_identifiable) == set(frame_names()[6:])
    truth = perturb_robot(TABLE_1, spec(4).layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec(4), 60, rng, noise=Noise())
    data = campaign.measurements["reflectors"]
    data[0::3, 3:6] = np.nan            # r2 hidden at every third configuration
    data[1::4, 9:12] = np.nan           # r4 at every fourth
    data[2::5, 0:3] = np.nan            # r1 at every fifth
    mask = MEASUREMENT.measured_mask(campaign)[:, :4]
    assert (~mask).sum() == 20 + 15 + 12 and mask.sum(axis=1).min() == 1     # row 58 sees r3 alone
    result = calibrate(Problem(TABLE_1, campaign, spec(4).layout(), Noise()), method="reflectors 4")
    assert result.converged and result.trusted, (result.message, result.fit)
    assert_within_4_sigma(result, truth, spec(4).layout(), ident.identifiable)
    idx = spec(4).layout().indices(ident.identifiable)
    assert np.abs((geometry_vector(TABLE_1, spec(4).layout())[idx] - geometry_vector(truth, spec(4).layout())[idx])
                  / result.std[idx]).max() > 10       # the estimate moved many σ from the nominal


def test_the_default_places_of_more_reflectors_are_distinct_and_off_one_line():
    values = nominal_values(TABLE_1)
    points = np.array([[values[n] for n in reflector_names(j)] for j in range(1, MAX_REFLECTORS + 1)])
    assert len({tuple(p) for p in points}) == MAX_REFLECTORS
    np.testing.assert_array_equal(points[:3, :2], TABLE_1.platform[[0, 2, 4], :2])    # legs 1, 3, 5 as before
    np.testing.assert_array_equal(points[6:, 2], TABLE_1.platform[:, 2] + 0.04)      # a second round, 2 cm higher


# --- refusals -----------------------------------------------------------------------------------------

@functools.cache
def _campaign_lines(n=4):
    """The lines of a simulated campaign of ``n`` reflectors, 40 configurations."""
    campaign, _, _ = simulate_campaign(TABLE_1, spec(n), 40, np.random.default_rng(5), noise=Noise())
    return campaign_csv(campaign).splitlines()


def _write(path, lines, drop=(), empty=()):
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if c not in drop]
    rows = [line.split(",") for line in lines]
    for r in rows[1:]:
        for c in empty:
            r[header.index(c)] = ""
    path.write_text("\n".join(",".join(r[i] for i in keep) for r in rows) + "\n")
    return path


def test_fewer_than_three_reflectors_is_refused_naming_the_file_and_reflectors(cli, tmp_path):
    lines = _campaign_lines()
    data = _write(tmp_path / "two.csv", lines, drop=reflector_columns(3) + reflector_columns(4))
    code, _, err = cli("calibrate", "--data", data, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "two.csv", "r1, r2", "at least 3")
    assert not (tmp_path / "R.json").exists()


def test_a_reflector_never_measured_is_refused_naming_its_columns(cli, tmp_path):
    data = _write(tmp_path / "never.csv", _campaign_lines(), empty=reflector_columns(2))
    code, _, err = cli("calibrate", "--data", data, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "never.csv", "r2", "r2_px", "no configuration")


def test_a_thirteenth_reflector_is_refused_not_carried_along(cli, tmp_path):
    path = tmp_path / "r13.csv"
    lines = _campaign_lines()
    path.write_text("\n".join([lines[0].replace("r4_px,r4_py,r4_pz", "r13_px,r13_py,r13_pz")] + lines[1:]) + "\n")
    code, _, err = cli("calibrate", "--data", path, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "r13.csv", "'r13_px'", "j = 1 … 12")


def test_reflectors_need_not_be_numbered_without_a_gap(cli, tmp_path):
    """r1, r3, r4: three reflectors, their unknowns r1, r3, r4."""
    data = _write(tmp_path / "gap.csv", _campaign_lines(), drop=reflector_columns(2))
    code, _, err = cli("calibrate", "--data", data, "--frame", "base", "--out", tmp_path / "R.json")
    assert code == 0, err
    result = json.loads((tmp_path / "R.json").read_text())
    assert result["rank"] == POSE_RANK - 6 + 9 and "r4_x" in result["parameters"] and "r2_x" not in result["parameters"]


def test_a_robot_file_placing_other_reflectors_than_the_campaign_measures_is_refused(cli, tmp_path):
    data = _write(tmp_path / "c.csv", _campaign_lines())
    robot = tmp_path / "r.toml"
    robot.write_text(robot_toml(TABLE_1) + "[reflectors]\nr1 = [0.1, 0.0, 0.05]\nr2 = [0.0, 0.3, 0.05]\n"
                     "r3 = [-0.2, 0.1, 0.05]\n")
    code, _, err = cli("calibrate", "--data", data, "--robot", robot, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "[reflectors]", "r1, r2, r3,", "r1, r2, r3, r4")


def test_collinear_nominal_reflectors_are_refused(cli, tmp_path):
    lines = _campaign_lines(3)
    data = _write(tmp_path / "c.csv", lines)
    robot = tmp_path / "line.toml"
    robot.write_text(robot_toml(TABLE_1) + "[reflectors]\nr1 = [0.0, 0.0, 0.05]\nr2 = [0.1, 0.1, 0.05]\n"
                     "r3 = [0.3, 0.3, 0.05]\n")
    code, _, err = cli("calibrate", "--data", data, "--robot", robot, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "r1, r2, r3", "one line")
    code, _, err = cli("identify", "--method", "reflectors", "--robot", robot)
    assert_one_line_error(code, err, "one line")


def test_too_many_reflectors_for_the_campaign_is_refused(cli, tmp_path):
    """Twelve reflectors are 72 unknowns; two configurations give 2·(6 + 36) equations, less 12 for the poses."""
    data = tmp_path / "c.csv"
    assert cli("simulate", "--method", "reflectors", "--reflectors", 12, "--configs", 2, "--out", data)[0] == 0
    code, _, err = cli("calibrate", "--data", data, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "too few configurations", "reflectors")


@pytest.mark.parametrize("flags, words", [
    (("--reflectors", 2), ("2 reflectors", "at least 3")),
    (("--reflectors", 13), ("13 reflectors", "at most 12")),
    (("--method", "position", "--reflectors", 4), ("--reflectors", "only for method 'reflectors'")),
])
def test_a_bad_reflector_count_on_the_command_line_is_one_line(cli, tmp_path, flags, words):
    argv = ("simulate",) + (() if "--method" in flags else ("--method", "reflectors")) + flags
    code, _, err = cli(*argv, "--out", tmp_path / "c.csv")
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "c.csv").exists()


def test_the_api_refuses_an_in_memory_campaign_of_two_reflectors():
    campaign, _, _ = simulate_campaign(TABLE_1, spec(3), 20, np.random.default_rng(1))
    campaign.measurements["reflectors"][:, 6:9] = np.nan
    with pytest.raises(GcalInputError, match="measures r1, r2: 2 reflectors"):
        Problem(TABLE_1, campaign, spec(3).layout())


@pytest.mark.parametrize("n", [4, 5])
def test_identify_simulate_montecarlo_and_plan_take_n_reflectors(cli, tmp_path, n):
    code, printed, err = cli("identify", "--method", "reflectors", "--reflectors", n)
    assert code == 0 and f"rank              {POSE_RANK - 6 + 3 * n}" in printed, err
    code, printed, err = cli("montecarlo", "--method", "reflectors", "--reflectors", n, "--trials", 3,
                             "--workers", 1, "--json", tmp_path / "mc.json")
    assert code == 0 and f"r{n}_z" in printed, err
    code, _, err = cli("plan", "--method", "reflectors", "--reflectors", n, "--configs", 20, "--pool", 200,
                       "--workers", 1, "--out", tmp_path / "plan.csv")
    assert code == 0, err
    code, _, err = cli("simulate", "--method", "reflectors", "--reflectors", n, "--plan", tmp_path / "plan.csv",
                       "--out", tmp_path / "c.csv")
    assert code == 0, err
    header = (tmp_path / "c.csv").read_text().splitlines()[0].split(",")
    assert [c for c in header if c.startswith("r")] == [c for j in range(1, n + 1) for c in reflector_columns(j)]


def test_a_robot_file_placing_four_reflectors_makes_four_the_default_count(cli, tmp_path):
    robot = tmp_path / "four.toml"
    robot.write_text(robot_toml(TABLE_1) + "[reflectors]\nr1 = [0.1, 0.0, 0.05]\nr2 = [0.0, 0.3, 0.05]\n"
                     "r3 = [-0.2, 0.1, 0.05]\nr4 = [0.0, -0.2, 0.05]\n")
    code, printed, err = cli("identify", "--method", "reflectors", "--robot", robot)
    assert code == 0 and f"rank              {POSE_RANK - 6 + 12}" in printed, err
    code, _, err = cli("simulate", "--method", "reflectors", "--reflectors", 3, "--robot", robot,
                       "--out", tmp_path / "c.csv")
    assert_one_line_error(code, err, "r1, r2, r3, r4", "--reflectors")
    assert not (tmp_path / "c.csv").exists()
