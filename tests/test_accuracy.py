"""Positioning accuracy on held-out configurations: the errors of a model, before and after calibration."""
from dataclasses import replace

import numpy as np
import pytest

from gcal.analysis.accuracy import ErrorStats, accuracy, holdout_split, registered_accuracy
from gcal.errors import GcalInputError
from gcal.model.lie import Frames, expmap
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from tests.conftest import simulated_campaign

POSITION, POSE = MethodSpec("position"), MethodSpec("pose")


def test_error_stats_are_mean_rms_and_max():
    e = np.array([3.0, 4.0, 0.0, 1.0])
    s = ErrorStats.of(e)
    assert (s.mean, s.max) == (2.0, 4.0) and s.rms == pytest.approx(np.sqrt(26 / 4))


def test_holdout_split_partitions_the_rows_with_the_fraction_held_out():
    train, test = holdout_split(50, 0.2, np.random.default_rng(3))
    assert len(test) == 10 and len(train) == 40
    assert sorted(np.r_[train, test]) == list(range(50)) and list(train) == sorted(train)
    again = holdout_split(50, 0.2, np.random.default_rng(3))
    assert np.array_equal(again[0], train) and np.array_equal(again[1], test)
    for bad in (-0.1, 1.0, 2.0):
        with pytest.raises(GcalInputError, match="--holdout must be a fraction in"):
            holdout_split(50, bad, np.random.default_rng(0))


def test_the_true_robot_is_exact_on_noise_free_data_and_the_nominal_one_is_not():
    tiny = Noise(q=1e-12, position=1e-12, orientation=1e-12)
    truth, campaign = simulated_campaign(POSE, 20, seed=4, noise=tiny)
    exact = accuracy(truth, campaign)
    assert exact.n == 20 and exact.position.max < 1e-9 and exact.orientation.max < 1e-9
    nominal = accuracy(TABLE_1, campaign)
    assert nominal.position.rms > 1e-4        # the perturbation of simulate is about 1 mm per parameter
    assert nominal.position_errors.shape == (20,) and nominal.predicted_positions.shape == (20, 3)


def test_a_registration_removes_where_the_instrument_stands():
    truth, campaign = simulated_campaign(POSITION, 40, seed=6, noise=Noise(q=1e-12, position=1e-12))
    R_I, t_I = expmap(np.array([[0.1, -0.2, 0.3]]))[0], np.array([0.5, -1.0, 2.0])
    moved = replace(campaign, position=campaign.position @ R_I.T + t_I)
    assert accuracy(truth, moved).position.rms > 0.1                          # off by the tracker's pose
    frames = Frames(instrument_R_base=R_I, instrument_t_base=t_I)
    assert accuracy(truth, moved, frames).position.max < 1e-9
    train, held_out = moved.subset(np.arange(30)), moved.subset(np.arange(30, 40))
    registered = registered_accuracy(truth, train, held_out)
    assert registered.registered and registered.position.max < 1e-8


def test_accuracy_needs_measured_positions():
    _, campaign = simulated_campaign(MethodSpec("inclinometers"), 10, seed=1)
    with pytest.raises(GcalInputError, match="needs held-out configurations with a measured position"):
        accuracy(TABLE_1, campaign)
