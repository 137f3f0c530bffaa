"""The Monte-Carlo check of the reported σ (gcal.planning.monte_carlo): exact χ² intervals, and the check per method.

Each paper method is run with few trials; the mean NEES must lie inside its
exact 99.9 % interval, and the same trials with the reported σ 15 % too small
or too large must fail the check, so the test has the power to see such an
error. Every method is checked at its default campaign size; for encoders 1.1
that is twice the paper's, where its σ are honest (at the paper's size the mean
NEES is about 9 % over b, see README). The single locked S-joint is nonlinear
at its default size (NEES in the thousands): the calibration must say so
(``fit.linear`` false), and it is not checked by Monte Carlo.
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


def test_the_mean_nees_interval_is_that_of_chi2_of_all_trials():
    lo, hi = mean_nees_interval(200, 30, 0.999)
    assert lo == pytest.approx(stats.chi2.ppf(0.0005, 6000) / 200) and hi == pytest.approx(stats.chi2.ppf(0.9995, 6000) / 200)
    assert lo < 30 < hi


@pytest.mark.parametrize("row", CHECKED, ids=[row.slug for row in CHECKED])
def test_mean_nees_is_inside_its_99_9_percent_interval_and_a_15_percent_error_in_sigma_is_seen(row):
    mc = montecarlo(TABLE_1, row.spec, TRIALS, seed=3)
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


@pytest.mark.slow
def test_encoders_1_1_is_honest_over_200_trials_at_its_default_size_and_not_at_the_papers():
    """The reason the default is twice the paper's size: 200 trials see the 9 % excess of the paper's size."""
    spec = next(r for r in PAPER_ROWS if r.spec.describe() == "encoders 1.1").spec
    assert spec.default_configurations() == 2 * spec.paper_configurations()
    default = montecarlo(TABLE_1, spec, 200, seed=0)
    assert default.honest, (default.mean_nees, default.nees_bounds_999)
    paper = montecarlo(TABLE_1, spec, 200, n_configs=spec.paper_configurations(), seed=0)
    assert paper.mean_nees > paper.nees_bounds_999[1], (paper.mean_nees, paper.nees_bounds_999)
