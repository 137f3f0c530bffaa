"""Bed probe: ``h(T·o) = h_k``, its Jacobians, its registry entry, and recovery by calibration."""
import functools

import numpy as np
import pytest

from gcal.errors import GcalInputError
from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import identify_problem
from gcal.factors import keys
from gcal.factors.probe import BED, MEASUREMENT, OFFSET, make_probe_factor, residual_height
from gcal.factors.registry import BY_NAME, geometry_vector
from gcal.io.campaign import read_campaign, write_campaign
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

SPEC = MethodSpec("probe")
LAYOUT = SPEC.layout()
X, G = keys.pose(0), keys.GEOMETRY


def random_configuration(seed):
    rng = np.random.default_rng(seed)
    g = perturbed_geometry(rng, LAYOUT)
    g[LAYOUT.indices(OFFSET)] = rng.normal(scale=0.03, size=3)          # a probe beside the nozzle
    g[LAYOUT.indices(BED)] = [rng.normal(scale=0.01), *rng.normal(scale=0.02, size=2)]   # a tilted bed
    return near_home_pose(rng), g, 1.0 + rng.normal(scale=0.01)


CONFIGURATIONS = [random_configuration(seed) for seed in range(6)]


def test_the_probe_is_registered_with_its_method_noise_key_and_unknowns():
    assert BY_NAME["probe"] is MEASUREMENT and "probe" in METHODS
    assert Noise().probe == 1e-5
    assert LAYOUT.measured == OFFSET + BED


@pytest.mark.parametrize("pose, g, h", CONFIGURATIONS)
def test_jacobians_match_numerical(pose, g, h):
    assert_jacobians_match_numerical(make_probe_factor(X, G, h, LAYOUT, unit_noise(1)), {X: pose, G: g})


@pytest.mark.parametrize("pose, g, h", CONFIGURATIONS)
def test_error_is_the_probe_points_height_above_the_bed_minus_the_reading(pose, g, h):
    factor = make_probe_factor(X, G, h, LAYOUT, unit_noise(1))
    assert_linearization_consistent(factor, {X: pose, G: g})
    o = g[LAYOUT.indices(OFFSET)]
    z0, tx, ty = g[LAYOUT.indices(BED)]
    p = pose.transformFrom(o)
    # the distance from p to the plane through (0, 0, z0) with normal (−tx, −ty, 1), written independently
    n = np.array([-tx, -ty, 1.0]) / np.linalg.norm([-tx, -ty, 1.0])
    expected = n @ (p - [0.0, 0.0, z0]) - h
    np.testing.assert_allclose(factor.unwhitenedError(values_from({X: pose, G: g})), [expected], rtol=0, atol=ROUNDING)


def test_the_custom_factors_equal_the_batched_residual():
    """The campaign's Block equals the factors' errors and Jacobians, configuration by configuration."""
    assert_factors_equal_block(MEASUREMENT, SPEC, Noise().probe, residual_height)


def test_a_campaign_file_keeps_its_probe_column(tmp_path):
    campaign, _, _ = simulate_campaign(TABLE_1, SPEC, 5, np.random.default_rng(5), noise=Noise())
    write_campaign(campaign, tmp_path / "c.csv")
    assert "probe_z" in (tmp_path / "c.csv").read_text().splitlines()[0].split(",")
    back = read_campaign(tmp_path / "c.csv")
    np.testing.assert_array_equal(back.measurements["probe"], campaign.measurements["probe"])


def test_the_robot_file_table_gives_the_nominal_probe_and_bed(tmp_path):
    (tmp_path / "r.toml").write_text(robot_toml(TABLE_1) + "[probe]\noffset = [0.025, 0.0, -0.01]\nbed = [0.1, 0.002, 0.0]\n")
    robot = load_robot(tmp_path / "r.toml")
    np.testing.assert_array_equal(geometry_vector(robot, LAYOUT)[LAYOUT.indices(OFFSET + BED)],
                                  [0.025, 0.0, -0.01, 0.1, 0.002, 0.0])
    (tmp_path / "again.toml").write_text(robot_toml(robot))
    assert load_robot(tmp_path / "again.toml").measured == robot.measured
    (tmp_path / "bad.toml").write_text(robot_toml(TABLE_1) + "[probe]\nbed = [0.1, 2.0, 0.0]\n")
    with pytest.raises(GcalInputError, match=r"\[probe\] 'bed' must be finite and within ±1"):
        load_robot(tmp_path / "bad.toml")


@functools.cache
def identifiability():
    campaign, R, t = simulate_campaign(TABLE_1, SPEC, 400, np.random.default_rng(0))
    problem = Problem(TABLE_1, campaign, LAYOUT)
    return identify_problem(problem, initial_state(problem, guess=(R, t)), method="probe")


def test_identify_leaves_the_frames_and_keeps_the_probe_and_the_bed_on_a_rotating_platform():
    """Heights with exact readings see the geometry as a ball bar does, blind to the frames' choice; a platform
    that rotates tells the probe's height on it from the bed's (on a delta's level effector they are one)."""
    ident = identifiability()
    assert ident.rank_gap_decades > 6
    assert set(ident.non_identifiable) == set(FRAME_NAMES)
    assert set(OFFSET + BED) <= set(ident.identifiable)


def test_with_realistic_noise_every_identifiable_parameter_is_within_4_sigma():
    rng = np.random.default_rng(11)
    ident = identifiability()
    truth = perturb_robot(TABLE_1, LAYOUT, ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, SPEC, 400, rng, noise=Noise())
    result = calibrate(Problem(TABLE_1, campaign, LAYOUT, Noise()), method="probe")
    assert result.converged and result.trusted, (result.message, result.fit)
    idx = LAYOUT.indices(ident.identifiable)
    z = (result.estimate[idx] - geometry_vector(truth, LAYOUT)[idx]) / result.std[idx]
    assert np.all(result.std[idx] > 0)
    assert np.abs(z).max() < 4, dict(zip(ident.identifiable, np.round(z, 2)))
    bed = LAYOUT.indices(("bed_tx", "bed_ty"))
    assert np.abs(result.estimate[bed] - geometry_vector(truth, LAYOUT)[bed]).max() > 0
