"""The Monte-Carlo check of the reported σ (gcal.planning.monte_carlo): exact χ² intervals, and the check per method.

Each paper method is run with few trials; the mean NEES must lie inside its
exact 99.9 % interval, and the same trials with the reported σ 15 % too small
or too large must fail the check, so the test has the power to see such an
error. Two methods are nonlinear at their default size: the single locked
S-joint (NEES in the thousands), where the calibration must say so
(``fit.linear`` false) and which is not checked by Monte Carlo, and encoders
1.1 (mean NEES about 8 % over b, see README), checked at twice its default size.
"""
import numpy as np
import pytest
from scipy import stats

from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem
from gcal.planning.monte_carlo import mean_nees_interval, montecarlo
from gcal.io.noise import Noise
from gcal.analysis.paper import PAPER_ROWS, identify_method
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign

CHECKED = [row for row in PAPER_ROWS if row.spec.describe() != "locked S4"]
TRIALS = 24
SIZE = {"encoders 1.1": 2}        # multiple of the default number of configurations


def test_the_mean_nees_interval_is_that_of_chi2_of_all_trials():
    lo, hi = mean_nees_interval(200, 30, 0.999)
    assert lo == pytest.approx(stats.chi2.ppf(0.0005, 6000) / 200) and hi == pytest.approx(stats.chi2.ppf(0.9995, 6000) / 200)
    assert lo < 30 < hi


@pytest.mark.parametrize("row", CHECKED, ids=[row.slug for row in CHECKED])
def test_mean_nees_is_inside_its_99_9_percent_interval_and_a_15_percent_error_in_sigma_is_seen(row):
    n = SIZE.get(row.spec.describe(), 1) * row.spec.default_configurations()
    mc = montecarlo(TABLE_1, row.spec, TRIALS, n_configs=n, seed=3)
    lo, hi = mc.nees_bounds_999
    assert mc.honest, (mc.mean_nees, lo, hi)
    for sigma_factor in (0.85, 1.15):               # σ reported 15 % too small, too large
        mean = float(np.mean(mc.nees / sigma_factor**2))
        assert not lo <= mean <= hi, (sigma_factor, mean, lo, hi)


def test_a_single_locked_s_joint_at_its_default_size_is_reported_as_not_linear():
    method = "locked S4"
    row = next(r for r in PAPER_ROWS if r.spec.describe() == method)
    spec = row.spec
    rng = np.random.default_rng(5)
    design = identify_method(TABLE_1, spec)
    truth = perturb_robot(TABLE_1, spec.layout(), design.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec, spec.default_configurations(), rng, noise=Noise())
    result = calibrate(Problem(TABLE_1, campaign, spec.layout(), Noise()), method=method, design=design)
    assert not result.fit.linear and "add configurations" in result.fit.advice
