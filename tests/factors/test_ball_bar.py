"""Telescopic ball bar: ``d = ‖T·p_e − p_b‖``, its Jacobians, its registry entry, and recovery by calibration."""
import functools

import numpy as np
import pytest

from gcal.factors import keys
from gcal.estimation.calibration import calibrate
from gcal.io.campaign import read_campaign, write_campaign
from gcal.errors import GcalInputError
from gcal.factors.ball_bar import (BASE_PIVOT, MEASUREMENT, PLATFORM_PIVOT, make_ball_bar_factor, predict_bar_length,
                                   residual_bar_length)
from gcal.factors.registry import BY_NAME, geometry_vector
from gcal.estimation.graph import Problem
from gcal.estimation.identifiability import identify_problem
from gcal.estimation.graph import initial_state
from gcal.io.methods import METHODS, MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import FRAME_NAMES
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.factors.jacobians import (assert_factors_equal_block, assert_jacobians_match_numerical,
                                     assert_linearization_consistent, near_home_pose, perturbed_geometry, unit_noise,
                                     values_from)
from tests.tolerances import ROUNDING

SPEC = MethodSpec("ballbar")
LAYOUT = SPEC.layout()
X, G = keys.pose(0), keys.GEOMETRY


def random_configuration(seed):
    rng = np.random.default_rng(seed)
    return near_home_pose(rng), perturbed_geometry(rng, LAYOUT), 0.9 + rng.normal(scale=0.01)


CONFIGURATIONS = [random_configuration(seed) for seed in range(6)]


def factor_and_values(pose, g, d):
    return make_ball_bar_factor(X, G, d, LAYOUT, unit_noise(1)), {X: pose, G: g}


def test_the_ball_bar_is_registered_with_its_method_noise_key_and_pivots():
    assert BY_NAME["ballbar"] is MEASUREMENT and "ballbar" in METHODS
    assert Noise().ballbar == 1e-6
    assert LAYOUT.measured == BASE_PIVOT + PLATFORM_PIVOT
    # Method parameters come before the base and platform coordinates in the priority order.
    order = LAYOUT.priority_order()
    assert order.index("bar_zB") < order.index("xA2")


@pytest.mark.parametrize("pose, g, d", CONFIGURATIONS)
def test_jacobians_match_numerical(pose, g, d):
    assert_jacobians_match_numerical(*factor_and_values(pose, g, d))


@pytest.mark.parametrize("pose, g, d", CONFIGURATIONS)
def test_error_is_the_distance_between_the_pivots_minus_the_reading(pose, g, d):
    factor, assignment = factor_and_values(pose, g, d)
    assert_linearization_consistent(factor, assignment)
    p_b, p_e = g[LAYOUT.indices(BASE_PIVOT)], g[LAYOUT.indices(PLATFORM_PIVOT)]
    expected = np.linalg.norm(pose.transformFrom(p_e) - p_b) - d
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), [expected], rtol=0, atol=ROUNDING)
    R, t = pose.rotation().matrix()[None], pose.translation()[None]
    np.testing.assert_array_equal(predict_bar_length(R, t, p_b, p_e), predict_bar_length(R, t, p_b, p_e, H=[]))


def test_the_custom_factors_equal_the_batched_residual():
    """The campaign's Block equals the factors' errors and Jacobians, configuration by configuration."""
    assert_factors_equal_block(MEASUREMENT, SPEC, Noise().ballbar, residual_bar_length)


def test_a_campaign_file_keeps_its_ball_bar_column(tmp_path):
    campaign, _, _ = simulate_campaign(TABLE_1, SPEC, 5, np.random.default_rng(5), noise=Noise())
    write_campaign(campaign, tmp_path / "c.csv")
    assert "ballbar" in (tmp_path / "c.csv").read_text().splitlines()[0].split(",")
    back = read_campaign(tmp_path / "c.csv")
    np.testing.assert_array_equal(back.measurements["ballbar"], campaign.measurements["ballbar"])
    (tmp_path / "bad.csv").write_text((tmp_path / "c.csv").read_text().replace("ballbar", "BallBar"))
    with pytest.raises(GcalInputError, match="'BallBar' names no measurement"):
        read_campaign(tmp_path / "bad.csv")


def test_the_robot_file_table_gives_the_nominal_pivots(tmp_path):
    text = (robot_toml(TABLE_1) + "[ballbar]\nbase = [0.4, 0.3, -0.05]\nplatform = [0.0, 0.2, 0.1]\n")
    (tmp_path / "r.toml").write_text(text)
    robot = load_robot(tmp_path / "r.toml")
    g = geometry_vector(robot, LAYOUT)
    np.testing.assert_array_equal(g[LAYOUT.indices(BASE_PIVOT + PLATFORM_PIVOT)], [0.4, 0.3, -0.05, 0.0, 0.2, 0.1])
    assert load_robot_roundtrip(robot, tmp_path).measured == robot.measured
    # Without the table: the centroids of the joints.
    np.testing.assert_allclose(geometry_vector(TABLE_1, LAYOUT)[LAYOUT.indices(BASE_PIVOT)], TABLE_1.base.mean(axis=0))
    (tmp_path / "bad.toml").write_text(robot_toml(TABLE_1) + "[ballbar]\nbase = [0.4, 0.3]\n")
    with pytest.raises(GcalInputError, match=r"\[ballbar\] 'base' must be \[x, y, z\]"):
        load_robot(tmp_path / "bad.toml")


def load_robot_roundtrip(robot, tmp_path):
    (tmp_path / "again.toml").write_text(robot_toml(robot))
    return load_robot(tmp_path / "again.toml")


@functools.cache
def identifiability():
    campaign, R, t = simulate_campaign(TABLE_1, SPEC, SPEC.default_configurations(), np.random.default_rng(0))
    problem = Problem(TABLE_1, campaign, LAYOUT)
    return identify_problem(problem, initial_state(problem, guess=(R, t)), method="ballbar")


def test_identify_finds_the_self_calibration_rank():
    """Distances are blind to a rigid motion of the base (with p_b) and of the platform (with p_e): P − 12."""
    ident = identifiability()
    assert (len(ident.priority_order), ident.rank) == (48, 36)
    assert set(ident.non_identifiable) == set(FRAME_NAMES)


def test_with_realistic_noise_every_identifiable_parameter_is_within_4_sigma():
    rng = np.random.default_rng(11)
    ident = identifiability()
    truth = perturb_robot(TABLE_1, LAYOUT, ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, SPEC, SPEC.default_configurations(), rng, noise=Noise())
    result = calibrate(Problem(TABLE_1, campaign, LAYOUT, Noise()), method="ballbar")
    assert result.converged and result.trusted, (result.message, result.fit)
    idx = LAYOUT.indices(ident.identifiable)
    z = (result.estimate[idx] - geometry_vector(truth, LAYOUT)[idx]) / result.std[idx]
    assert np.all(result.std[idx] > 0)
    assert np.abs(z).max() < 4, dict(zip(ident.identifiable, np.round(z, 2)))
    assert np.abs(result.estimate[idx] - geometry_vector(truth, LAYOUT)[idx]).max() > 0    # it did estimate something


def test_the_command_line_simulates_identifies_and_calibrates_a_ball_bar(cli, tmp_path):
    """The ball bar through ``gcal``, as a user runs it: the method is read from the ``ballbar`` column."""
    import json
    data, out, robot_out = tmp_path / "bb.csv", tmp_path / "R.json", tmp_path / "T.toml"
    code, _, err = cli("simulate", "--method", "ballbar", "--seed", 3, "--out", data)
    assert code == 0, err
    code, printed, err = cli("calibrate", "--data", data, "--out", out, "--robot-out", robot_out)
    assert code == 0, err
    result = json.loads(out.read_text())
    assert result["method"] == "ballbar" and result["status"] == "converged" and result["fit"]["consistent"]
    assert result["rank"] == 36
    assert {"bar_xA", "bar_zB"} <= {n for n, p in result["parameters"].items() if p["identifiable"]}
    assert set(result["residuals"]) == {"q", "ballbar"}
    assert "ballbar" in printed and "µm" in printed
    assert set(BASE_PIVOT) <= set(load_robot(robot_out).measured)
    code, _, err = cli("calibrate", "--data", data, "--method", "position", "--out", tmp_path / "P.json")
    assert code == 2 and "no columns" in err


@pytest.mark.parametrize("length", ["0", "-0.5", "-0.0"])
def test_a_zero_or_negative_ball_bar_length_is_bad_input_naming_file_row_and_column(tmp_path, capsys, length):
    from tests.conftest import assert_one_line_error, run_cli
    campaign, _, _ = simulate_campaign(TABLE_1, SPEC, 30, np.random.default_rng(6), noise=Noise())
    write_campaign(campaign, tmp_path / "c.csv")
    lines = (tmp_path / "c.csv").read_text().splitlines()
    col = lines[0].split(",").index("ballbar")
    row = next(k for k in range(1, len(lines)) if lines[k].split(",")[col] != "")
    cells = lines[row].split(",")
    cells[col] = length
    lines[row] = ",".join(cells)
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "calibrate", "--data", tmp_path / "bad.csv", "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, str(tmp_path / "bad.csv"), f"row {row}", "'ballbar'", "positive")
    assert not (tmp_path / "R.json").exists()
