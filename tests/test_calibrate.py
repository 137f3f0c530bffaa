"""Calibration: exact recovery, honest σ, robust kernels, held-out accuracy, bad campaigns.

The truth is the nominal Table 1 robot plus 1 mm / 1 mrad on its identifiable
parameters (:func:`gcal.simulation.simulator.perturb_robot`), so that the gauge (the
non-identifiable parameters, held at nominal) is the truth's too.
"""
import functools
import json
import importlib
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.analysis.accuracy import accuracy, holdout_split
from gcal.analysis.design import SIMULATED_REFERENCE
from gcal.estimation.calibration import Robust, Settings, calibrate as calibrate_alone, scaled_gradient
from gcal.errors import GcalInputError
from gcal.factors.encoders import predict_ujoint_angles
from gcal.factors.locked_joint import predict_sjoint_rotation
from gcal.estimation.graph import Problem
from gcal.model.lie import base_frame
from gcal.model.lie import logmap
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import PAPER_ROWS, identify_method
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, sample_locked_sjoint, sample_locked_ujoint, simulate_campaign

# The module of the calibration (gcal.calibrate is the public API function).
calibrate_module = importlib.import_module("gcal.estimation.calibration")
# As the API calls it: with the simulated reference that says whether a campaign has enough configurations.
calibrate = functools.partial(calibrate_alone, reference=SIMULATED_REFERENCE)
ROWS = {row.slug: row for row in PAPER_ROWS}
every_row = pytest.mark.parametrize("slug", ROWS)
POSITION = MethodSpec("position")


@functools.cache
def identifiable(spec: MethodSpec) -> tuple[str, ...]:
    return identify_method(TABLE_1, spec).identifiable


def simulated(spec: MethodSpec, n_configs: int, seed: int, noise: Noise | None):
    """``(problem, truth, identifiable indices)``: a campaign measured on a perturbed Table 1."""
    rng = np.random.default_rng(seed)
    layout = spec.layout()
    truth = perturb_robot(TABLE_1, layout, identifiable(spec), rng)
    campaign, _, _ = simulate_campaign(truth, spec, n_configs, rng, noise=noise)
    return Problem(TABLE_1, campaign, layout, noise or Noise()), truth, layout.indices(identifiable(spec))


@every_row
def test_noise_free_data_are_recovered_to_1e_9(slug):
    spec = ROWS[slug].spec
    problem, truth, idx = simulated(spec, spec.default_configurations(), seed=1, noise=None)
    result = calibrate(problem, method=spec.describe())
    assert result.converged, result.message
    assert set(result.identifiability.identifiable) == set(identifiable(spec))
    err = result.estimate[idx] - geometry_vector(truth, problem.layout)[idx]
    assert np.abs(err).max() < 1e-9


@every_row
def test_with_realistic_noise_every_identifiable_parameter_is_within_4_sigma(slug):
    spec = ROWS[slug].spec
    problem, truth, idx = simulated(spec, spec.default_configurations(), seed=2, noise=Noise())
    result = calibrate(problem, method=spec.describe())
    assert 0.8 <= result.fit.reduced_chi2 <= 1.2, result.fit
    if spec.describe() == "locked S4":
        # A single locked S-joint is strongly nonlinear at this size (§4.4.2): LM crawls along a curved
        # valley and the linearized σ means nothing. The result must say so rather than claim success.
        assert not result.fit.linear
        return
    assert result.converged, result.message
    assert result.trusted, result.fit.advice
    z = (result.estimate[idx] - geometry_vector(truth, problem.layout)[idx]) / result.std[idx]
    assert np.all(result.std[idx] > 0)
    assert np.abs(z).max() < 4, dict(zip(np.array(problem.layout.names)[idx], np.round(z, 2)))


@functools.cache
def campaign_with_outliers(seed: int = 7, n_configs: int = 100, fraction: float = 0.02, size: float = 5e-3):
    """A position campaign with ``fraction`` of its rows' positions moved by ``size`` m in random directions."""
    problem, truth, idx = simulated(POSITION, n_configs, seed, Noise())
    rng = np.random.default_rng(seed + 1)
    rows = np.sort(rng.choice(n_configs, round(fraction * n_configs), replace=False))
    direction = rng.normal(size=(rows.size, 3))
    position = problem.campaign.position.copy()
    position[rows] += size * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    return replace(problem, campaign=replace(problem.campaign, position=position)), truth, idx, rows


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_a_robust_kernel_calibrates_through_2_percent_gross_outliers_and_lists_exactly_them(kernel):
    problem, truth, idx, outliers = campaign_with_outliers()
    result = calibrate(problem, method="position", robust=Robust(kernel))
    assert result.converged, result.message
    assert [(k, kind) for k, kind, _ in result.downweighted] == [(int(k), "position") for k in outliers]
    z = (result.estimate[idx] - geometry_vector(truth, problem.layout)[idx]) / result.std[idx]
    assert np.abs(z).max() < 4


def test_without_a_robust_kernel_the_outliers_spoil_the_estimate():
    problem, truth, idx, _ = campaign_with_outliers()
    plain = calibrate(problem, method="position")
    robust = calibrate(problem, method="position", robust=Robust("huber"))
    true = geometry_vector(truth, problem.layout)[idx]
    assert plain.downweighted == []
    assert np.abs(plain.estimate[idx] - true).max() > 10 * np.abs(robust.estimate[idx] - true).max()


def test_held_out_position_error_falls_at_least_20_times():
    noise = Noise(position=1e-5)   # a laser tracker's 10 µm
    problem, _, _ = simulated(POSITION, 70, seed=3, noise=noise)
    train, test = holdout_split(problem.campaign.n, 0.2, np.random.default_rng(3))
    result = calibrate(replace(problem, campaign=problem.campaign.subset(train)), method="position")
    held_out = problem.campaign.subset(test)
    before, after = accuracy(TABLE_1, held_out), accuracy(result.robot, held_out)
    assert held_out.n == 14
    assert before.position.rms > 1e-3        # about 1 mm of geometric error shows
    assert before.position.rms > 20 * after.position.rms


def needed_configurations(spec: MethodSpec, n_configs: int) -> int:
    problem, _, _ = simulated(spec, n_configs, seed=4, noise=None)
    with pytest.raises(GcalInputError, match=r"too few configurations .* needs at least \d+ configurations") as err:
        calibrate(problem, method=spec.describe())
    return int(re.search(r"needs at least (\d+) configurations", str(err.value)).group(1))


def test_too_few_configurations_say_how_many_are_needed():
    # At least one configuration per three unknowns: positions give three equations each.
    assert needed_configurations(POSITION, 5) >= math.ceil(identify_method(TABLE_1, POSITION).rank / 3)


@pytest.mark.parametrize("slug", list(ROWS))
def test_the_number_of_configurations_named_is_enough(slug):
    spec = ROWS[slug].spec
    smallest = 2 * len(spec.locked) if spec.method == "locked" else 3
    needed = needed_configurations(spec, smallest)
    problem, _, _ = simulated(spec, needed, seed=5, noise=None)
    result = calibrate(problem, method=spec.describe())
    assert result.status == "converged", result.message
    assert result.identifiability.rank == ROWS[slug].rank          # the method's whole rank, as the paper's


def test_readings_out_of_reach_are_refused():
    problem, _, _ = simulated(POSITION, 20, seed=6, noise=None)
    q = problem.campaign.q.copy()
    q[4, 2] += 0.5                        # leg 3 of configuration 5 half a metre longer than the stroke
    with pytest.raises(GcalInputError, match=r"configuration 5: .* outside the robot's reach"):
        calibrate(replace(problem, campaign=replace(problem.campaign, q=q)), method="position")


# --- honest results: status, goodness of fit, linearity ----------------------------------------------

def test_reduced_chi2_is_near_one_with_the_true_noise_and_flags_a_noise_understated_3_times():
    problem, truth, idx = simulated(POSITION, 150, seed=8, noise=Noise())
    true_noise = calibrate(problem, method="position")
    assert true_noise.trusted and 0.8 <= true_noise.fit.reduced_chi2 <= 1.2
    assert true_noise.fit.p_value > 0.001 and true_noise.fit.advice == ""
    understated = replace(problem, noise=Noise().scaled(1 / 3))
    low = calibrate(understated, method="position")
    assert low.converged and not low.fit.consistent and not low.trusted
    assert low.fit.p_value < 0.001 and 2.5 < low.fit.noise_scale < 3.5
    assert "larger than the stated noise" in low.fit.advice
    estimated = calibrate(understated, method="position", noise_scale="estimate")
    assert estimated.noise_scale_applied and not low.noise_scale_applied
    ratio = estimated.std[idx] / true_noise.std[idx]
    assert np.all(np.abs(ratio - 1) < 0.1), ratio
    assert np.all(low.std[idx] < 0.5 * true_noise.std[idx])      # without the estimate: σ 3× too small


def test_the_linearity_check_flags_a_single_locked_s_joint_and_passes_the_position_method():
    spec = ROWS["4_4_2_locked_S4"].spec
    problem, _, _ = simulated(spec, spec.default_configurations(), seed=2, noise=Noise())
    s4 = calibrate(problem, method=spec.describe())
    assert not s4.fit.linear and not s4.trusted
    assert "not linear" in s4.fit.advice and "lock set" in s4.fit.advice
    problem, _, _ = simulated(POSITION, 150, seed=8, noise=Noise())
    assert calibrate(problem, method="position").fit.linear


def _in_millimetres(problem):
    return replace(problem, campaign=replace(problem.campaign, position=1000 * problem.campaign.position))


NOT_CONVERGED = {   # status: (edit of the problem, settings, words of the message)
    "max-iterations": (lambda problem: problem, Settings(max_iterations=1), "maximum number of iterations (1)"),
    "no-descent": (_in_millimetres, Settings(), "damping reached its cap"),
}


@pytest.mark.parametrize("status", NOT_CONVERGED)
def test_a_calibration_that_does_not_converge_is_returned_untrusted_with_its_reason(status):
    """The non-convergence path at the library level: a status, not an exception; never trusted (so the CLI
    exits 3 and writes no robot file); a JSON without NaN that says why."""
    edit, settings, words = NOT_CONVERGED[status]
    problem, _, _ = simulated(POSITION, 100, seed=9, noise=Noise())
    result = calibrate(edit(problem), method="position", settings=settings)
    assert result.status == status and not result.converged and not result.trusted
    assert words in result.message
    assert result.iterations <= settings.max_iterations and np.all(np.isfinite(result.estimate))
    out = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert out["status"] == status and out["converged"] is False and out["message"] == result.message
    if status == "max-iterations":
        assert result.iterations == 1
    else:
        assert "millimetres" in result.fit.advice


def test_a_nan_in_a_jacobian_gives_the_non_finite_status_and_no_nan_in_the_json(monkeypatch):
    problem, _, _ = simulated(POSITION, 100, seed=9, noise=Noise())
    real, calls = calibrate_module.residual_blocks, []

    def poisoned(problem, state):
        blocks = real(problem, state)
        calls.append(1)
        if len(calls) > 1:                      # every evaluation after the first
            blocks[0].geom[0, 0, 3] = np.nan        # the stored Jacobian, dense or compact
        return blocks
    monkeypatch.setattr(calibrate_module, "residual_blocks", poisoned)
    result = calibrate(problem, method="position")
    assert result.status == "non-finite" and not result.trusted
    json.dumps(result.to_json(), allow_nan=False)


def test_the_gradient_test_is_scale_free_and_zero_at_the_solution():
    problem, _, _ = simulated(POSITION, 60, seed=10, noise=Noise())
    result = calibrate(problem, method="position")
    free = np.flatnonzero(result.identifiable)
    at_solution = scaled_gradient(problem, result.blocks, free)
    assert at_solution < Settings().gradient_tolerance
    start = calibrate(problem, method="position", settings=Settings(max_iterations=1))
    assert scaled_gradient(problem, start.blocks, free) > 1e3 * at_solution
    louder = replace(problem, noise=Noise().scaled(7.0))    # the same residuals, another noise level
    assert scaled_gradient(louder, result.blocks, free) == pytest.approx(at_solution, rel=1e-6)


def test_locked_joint_play_in_simulate_is_what_the_lock_factors_assume():
    """U-joint: θ1, θ2 of the leg spread by N(0, play²); S-joint: R_legᵀ·R_k spread by Exp(N(0, play²·I))."""
    R0, _ = base_frame(TABLE_1.base)
    play = 1e-4
    R, t = sample_locked_ujoint(TABLE_1, 1, 400, np.random.default_rng(12), play=play)
    theta = predict_ujoint_angles(R, t, TABLE_1.base[0], TABLE_1.platform[0], R0)
    assert np.allclose(theta.std(axis=0), play, rtol=0.15)
    R, t = sample_locked_sjoint(TABLE_1, 4, 400, np.random.default_rng(12), play=play)
    rel = predict_sjoint_rotation(R, t, TABLE_1.base[3], TABLE_1.platform[3], R0)
    spread = logmap(np.swapaxes(rel[:1], -1, -2) @ rel[1:])         # relative to the first pose
    assert np.allclose(spread.std(axis=0), play, rtol=0.15)
    R, t = sample_locked_ujoint(TABLE_1, 1, 50, np.random.default_rng(12))            # no play by default
    theta = predict_ujoint_angles(R, t, TABLE_1.base[0], TABLE_1.platform[0], R0)
    assert np.abs(theta - theta[0]).max() < 1e-12


def test_locked_sets_with_play_give_a_consistent_fit():
    spec = ROWS["4_4_3_locked_U1_S4"].spec
    noise = replace(Noise(), lock=2e-5)          # play large enough to dominate the lock residuals
    problem, _, _ = simulated(spec, spec.default_configurations(), seed=11, noise=noise)
    result = calibrate(problem, method=spec.describe())
    assert result.trusted and 0.8 <= result.fit.reduced_chi2 <= 1.2
    assumes_less = calibrate(replace(problem, noise=replace(noise, lock=2e-6)), method=spec.describe())
    assert not assumes_less.fit.consistent


def test_a_nan_at_the_start_gives_the_non_finite_status_after_zero_iterations(monkeypatch):
    problem, _, _ = simulated(POSITION, 100, seed=9, noise=Noise())
    real = calibrate_module.residual_blocks

    def poisoned(problem, state):
        blocks = real(problem, state)
        blocks[-1].error[0, 0] = np.inf
        return blocks
    monkeypatch.setattr(calibrate_module, "residual_blocks", poisoned)
    result = calibrate(problem, method="position")
    assert result.status == "non-finite" and result.iterations == 0
    assert result.fit.chi2 is None and not result.fit.consistent
    data = result.to_json()
    json.dumps(data, allow_nan=False)
    assert all(p["std"] is None for p in data["parameters"].values() if p["identifiable"])


def test_an_admissible_gauge_of_the_users_gives_the_same_fit_with_its_parameters_held():
    """The paper's inclinometer gauge (eqs. 16-17) instead of QR's choice: another chart of the same minimum."""
    from gcal.analysis.paper import INCLINOMETER_GAUGE
    spec = MethodSpec("inclinometers")
    problem, _, _ = simulated(spec, 60, seed=5, noise=Noise())
    ours = calibrate(problem, method=spec.describe())
    theirs = calibrate(problem, method=spec.describe(), gauge=INCLINOMETER_GAUGE)
    assert ours.converged and theirs.converged
    assert set(ours.identifiability.non_identifiable) != set(INCLINOMETER_GAUGE)
    assert theirs.identifiability.non_identifiable == INCLINOMETER_GAUGE
    held = problem.layout.indices(INCLINOMETER_GAUGE)
    np.testing.assert_array_equal(theirs.estimate[held], theirs.nominal_vector[held])
    assert np.all(theirs.std[held] == 0) and theirs.rank == ours.rank == 36
    assert theirs.cost == pytest.approx(ours.cost, rel=1e-6)
    for kind, rms in ours.residual_rms.items():
        assert theirs.residual_rms[kind] == pytest.approx(rms, rel=1e-4)


def test_a_gauge_that_is_not_admissible_is_refused_before_the_fit():
    problem, _, _ = simulated(POSITION, 40, seed=5, noise=Noise())
    with pytest.raises(GcalInputError, match="gauge yB2 zB2 is not admissible: it leaves zB6 undetermined"):
        calibrate(problem, method="position", gauge=("yB2", "zB2"))


def test_a_campaign_at_a_few_poses_is_judged_by_its_own_information():
    """60 configurations at 5 poses (each measured 12 times): the design of 60 random poses is not this campaign.

    The design-based gauge of the simulated design claims the position
    method's 39 parameters; the campaign's own information has 15 (three
    equations per distinct pose), and calibrate says what to add.
    """
    from gcal.analysis.design import design_identifiability
    from gcal.estimation.identifiability import campaign_identifiability
    problem, _, _ = simulated(POSITION, 5, seed=6, noise=None)
    problem = replace(problem, campaign=problem.campaign.subset(np.arange(60) % 5))
    assert design_identifiability(problem, method="position").rank == 39
    own = campaign_identifiability(problem, method="position")
    assert own.rank == 15 and own.rank_gap_decades > 6
    with pytest.raises(GcalInputError, match=r"too close together for method position: 60 configurations identify 15 "
                                             r"parameters, the method identifies 39; they cannot estimate .*Add "
                                             r"configurations that move the robot more"):
        calibrate(problem, method="position")
