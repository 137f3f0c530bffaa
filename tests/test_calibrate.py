"""Calibration (issue 3): exact recovery, honest σ, robust kernels, held-out accuracy, bad campaigns.

The truth is the nominal Table 1 robot plus 1 mm / 1 mrad on its identifiable
parameters (:func:`gcal.simulate.perturb_robot`), so that the gauge (the
non-identifiable parameters, held at nominal) is the truth's too.
"""
import functools
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from gcal.accuracy import accuracy, holdout_split
from gcal.calibrate import Robust, calibrate
from gcal.errors import GcalInputError
from gcal.graph import Problem
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.paper import PAPER_ROWS, identify_method
from gcal.robot import TABLE_1
from gcal.simulate import perturb_robot, simulate_campaign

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
    err = result.estimate[idx] - truth.vector(problem.layout)[idx]
    assert np.abs(err).max() < 1e-9


@every_row
def test_with_realistic_noise_every_identifiable_parameter_is_within_4_sigma(slug):
    spec = ROWS[slug].spec
    problem, truth, idx = simulated(spec, spec.default_configurations(), seed=2, noise=Noise())
    result = calibrate(problem, method=spec.describe())
    assert result.converged, result.message
    z = (result.estimate[idx] - truth.vector(problem.layout)[idx]) / result.std[idx]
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
    z = (result.estimate[idx] - truth.vector(problem.layout)[idx]) / result.std[idx]
    assert np.abs(z).max() < 4


def test_without_a_robust_kernel_the_outliers_spoil_the_estimate():
    problem, truth, idx, _ = campaign_with_outliers()
    plain = calibrate(problem, method="position")
    robust = calibrate(problem, method="position", robust=Robust("huber"))
    true = truth.vector(problem.layout)[idx]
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
    calibrate(problem, method=spec.describe())


def test_readings_out_of_reach_are_refused():
    problem, _, _ = simulated(POSITION, 20, seed=6, noise=None)
    q = problem.campaign.q.copy()
    q[4, 2] += 0.5                        # leg 3 of configuration 5 half a metre longer than the stroke
    with pytest.raises(GcalInputError, match=r"configuration 5: .* outside the robot's reach"):
        calibrate(replace(problem, campaign=replace(problem.campaign, q=q)), method="position")
