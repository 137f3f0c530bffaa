"""Design analysis of simulated campaigns: identify_method, the instrument frame's layout, condition curves, σ."""
import json
import math

import numpy as np
import pytest

from gcal.analysis.design import _minimum_configurations, condition_curve, frame_layout, identify_method, predicted_std
from gcal.errors import GcalInputError
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES
from gcal.model.robot import TABLE_1

POSITION = MethodSpec("position")


def test_identify_method_uses_four_equations_per_parameter_by_default(table_1):
    ident = identify_method(table_1, POSITION)
    assert ident.n_configurations == POSITION.default_configurations() == math.ceil(4 * 42 / 3)
    assert ident.rank == 39 and set(ident.non_identifiable) == {"yB2", "zB2", "zB6"}
    small = identify_method(table_1, POSITION, n_configs=20, seed=3)
    assert small.n_configurations == 20 and small.rank == 39


def test_identify_method_is_deterministic_for_a_seed():
    a, b = identify_method(TABLE_1, POSITION, 30, seed=7), identify_method(TABLE_1, POSITION, 30, seed=7)
    assert a.condition_number == b.condition_number and np.array_equal(a.r_diag, b.r_diag)
    assert identify_method(TABLE_1, POSITION, 30, seed=8).condition_number != a.condition_number


def test_an_instrument_frame_adds_its_six_coordinates_and_takes_the_base_frame():
    layout = frame_layout(POSITION)
    assert layout.frame and not layout.target and layout.names[-6:] == INSTRUMENT_FRAME_NAMES
    assert frame_layout(MethodSpec("pose")).names[-12:] == INSTRUMENT_FRAME_NAMES + TARGET_FRAME_NAMES
    ident = identify_method(TABLE_1, POSITION, frame=True)
    assert ident.n_configurations == math.ceil(4 * layout.size / 3)
    assert ident.rank == 39 and {"xA1", "yA1", "zA1", "yA2", "zA2", "zA6"} <= set(ident.non_identifiable)
    for method in ("inclinometers", "locked"):
        spec = MethodSpec(method, locked=("U1",)) if method == "locked" else MethodSpec(method)
        with pytest.raises(GcalInputError, match="positions or poses"):
            frame_layout(spec)


def test_minimum_configurations_have_as_many_equations_as_parameters():
    assert _minimum_configurations(POSITION, 39) == 13
    locked = MethodSpec("locked", locked=("U1", "S4"))
    assert _minimum_configurations(locked, 30) == math.ceil(30 / locked.equations_per_configuration) + 2


def test_the_condition_curve_starts_at_full_rank_and_runs_over_growing_sizes():
    curve = condition_curve(TABLE_1, POSITION, 39, n_points=3, max_multiple=2.0)
    assert curve["n"] == sorted(set(curve["n"])) and len(curve["n"]) == 3
    assert curve["n"][-1] == round(2.0 * POSITION.default_configurations())
    assert all(r == 39 for r in curve["rank"])
    assert all(c >= 1 for c in curve["condition_number"])
    assert curve["condition_number"][0] > curve["condition_number"][-1]   # more configurations, better conditioned


def test_predicted_std_scales_with_the_noise_and_covers_the_identifiable_parameters():
    ident = identify_method(TABLE_1, POSITION)
    std = predicted_std(TABLE_1, POSITION, ident)
    assert list(std) == list(ident.identifiable) and all(0 < s < 1e-2 for s in std.values())
    double = predicted_std(TABLE_1, POSITION, ident, noise=Noise().scaled(2.0))
    assert all(double[n] == pytest.approx(2.0 * std[n], rel=1e-9) for n in std)


# --- the design analyses kept -------------------------------------------------------------------------

def _position_problem(n=60, seed=0, robot=TABLE_1):
    from gcal.estimation.graph import Problem
    from gcal.simulation.simulator import simulate_campaign
    campaign, _, _ = simulate_campaign(robot, POSITION, n, np.random.default_rng(seed), noise=Noise())
    return Problem(TABLE_1, campaign, POSITION.layout(), Noise())


def test_a_kept_design_analysis_is_the_one_made_afresh(monkeypatch):
    from gcal.analysis import design
    problem = _position_problem()
    monkeypatch.setattr(design, "_DESIGNS", {})
    kept = design.design_identifiability(problem, method="position", seed=1)
    assert design.design_identifiability(problem, method="position", seed=1) is kept
    monkeypatch.setattr(design, "_DESIGNS", {})
    fresh = design.design_identifiability(problem, method="position", seed=1)
    assert fresh is not kept and fresh.rank == kept.rank == 39
    np.testing.assert_array_equal(fresh.r_diag, kept.r_diag)
    np.testing.assert_array_equal(fresh.W, kept.W)


def test_a_design_is_kept_by_what_the_rows_measure_not_by_their_values(monkeypatch):
    from dataclasses import replace

    from gcal.analysis import design
    monkeypatch.setattr(design, "_DESIGNS", {})
    problem = _position_problem()
    kept = design.design_identifiability(problem, method="position")
    other_data = _position_problem(seed=5)                  # other configurations, the same columns measured
    assert design.design_identifiability(other_data, method="position") is kept
    for changed in (replace(problem, robot=replace(TABLE_1, offsets=TABLE_1.offsets + 1e-3)),
                    replace(problem, noise=Noise(position=2e-5)),
                    replace(problem, campaign=problem.campaign.subset(np.arange(59)))):
        assert design.design_identifiability(changed, method="position") is not kept
    assert design.design_identifiability(problem, method="position", seed=2) is not kept
    assert len(design._DESIGNS) == 5                      # one analysis each, the first kept for other_data


@pytest.mark.parametrize("n", [6, 7])
def test_the_stated_minimum_of_configurations_leaves_equations_to_test_the_fit(tmp_path, capsys, n):
    """Six or seven full poses: refused, naming the smallest count with more equations than unknowns.

    Method pose: six equations per configuration once the pose is eliminated, 42 identifiable parameters,
    so seven give 42 equations for 42 unknowns (nothing left for the χ² test) and eight are the minimum.
    """
    from tests.conftest import assert_one_line_error, run_cli
    code, _, _ = run_cli(capsys, "simulate", "--method", "pose", "--configs", n, "--seed", 2, "--out", tmp_path / "c.csv")
    assert code == 0
    code, _, err = run_cli(capsys, "calibrate", "--data", tmp_path / "c.csv", "--out", tmp_path / "R.json")
    per_row, rank = 6, identify_method(TABLE_1, MethodSpec("pose")).rank
    minimum = rank // per_row + 1
    assert minimum == 8
    assert_one_line_error(code, err, f"needs at least {minimum} configurations")
    code, _, err = run_cli(capsys, "simulate", "--method", "pose", "--configs", minimum, "--seed", 2,
                           "--out", tmp_path / "c8.csv")
    code, _, err = run_cli(capsys, "calibrate", "--data", tmp_path / "c8.csv", "--out", tmp_path / "R8.json")
    assert code in (0, 3) and json.loads((tmp_path / "R8.json").read_text())["fit"]["dof"] == minimum * per_row - rank
