"""Least squares on Klipper's reduced model, checked on Klipper's own test printer and on simulated printers."""
import numpy as np
import pytest

from benchmarks.klipper_descent import compare, coordinate_descent, default_points, disc_points
from gcal.estimation.klipper_fit import Observations, fit_reduced, klipper_weights, residuals
from gcal.model.klipper_delta import BASIC, EXTENDED, analyze_distances, analyze_stable_pairs
from tests.klipper_printer import ANALYZE, HEIGHTS, NOMINAL, SAVED, SAVED_DECIMALS, STABLE

EPS = np.finfo(float).eps


def _analyze_observations(converted_at=NOMINAL):
    """The heights and the DELTA_ANALYZE distances, converted to stable positions at ``converted_at``, as Klipper."""
    d = analyze_distances(ANALYZE["center_dists"], ANALYZE["center_pillar_widths"], ANALYZE["outer_dists"],
                          ANALYZE["outer_pillar_widths"], ANALYZE["scale"])
    hs, ds = klipper_weights(len(HEIGHTS), len(d))
    return Observations(heights=HEIGHTS, height_stable=STABLE, distances=d,
                        distance_stable=analyze_stable_pairs(converted_at, ANALYZE["scale"]),
                        height_sigma=hs, distance_sigma=ds)


def _cost(model, obs, names):
    r = residuals(model, obs, names, jacobian=False)
    return float(r @ r)


def test_klippers_search_on_its_test_data_gives_its_saved_values():
    """The data, the conversion and the weighting are Klipper's: its search from the nominal printer lands on
    the SAVE_CONFIG values to their six decimals."""
    obs = _analyze_observations()
    found, _, _, _ = coordinate_descent(NOMINAL, EXTENDED, lambda m: _cost(m, obs, EXTENDED))
    assert np.max(np.abs(found.vector(EXTENDED) - SAVED.vector(EXTENDED))) <= SAVED_DECIMALS + 1e-7


def test_extended_fit_on_the_test_printer():
    """The 9-parameter least squares reproduces the saved radius, angles and endstops within 1e-4; its arms
    lie within 2σ of the saved ones, at a lower cost: the search stops short along the weak arm direction."""
    obs = _analyze_observations()
    fit = fit_reduced(NOMINAL, obs, EXTENDED)
    assert fit.converged
    gap = fit.model.vector(EXTENDED) - SAVED.vector(EXTENDED)
    assert np.max(np.abs(gap[:6])) <= 1e-4
    assert np.all(np.abs(gap) <= 2 * fit.std)
    assert fit.cost < _cost(SAVED, obs, EXTENDED)


def test_basic_fit_on_heights_alone_stays_at_the_nominal_printer():
    fit = fit_reduced(NOMINAL, Observations(heights=HEIGHTS, height_stable=STABLE), BASIC)
    assert fit.converged and fit.dof == 1
    assert np.max(np.abs(fit.model.vector(BASIC) - NOMINAL.vector(BASIC))) <= 2e-4


def test_residual_jacobian_against_central_differences():
    obs = _analyze_observations()
    pts = np.column_stack([default_points(50.0), np.full(7, 2.0)])
    obs = Observations(**{**obs.__dict__, "points": pts, "point_stable": SAVED.stable_position(pts)})
    x = SAVED.vector(EXTENDED)
    _, jac = residuals(SAVED, obs, EXTENDED)
    h = 1e-5
    for k in range(len(x)):
        e = h * np.eye(len(x))[k]
        num = (residuals(SAVED.with_vector(EXTENDED, x + e), obs, EXTENDED, False)
               - residuals(SAVED.with_vector(EXTENDED, x - e), obs, EXTENDED, False)) / (2 * h)
        assert np.max(np.abs(jac[:, k] - num)) <= 1e-7 + 400 * 8 * EPS / h / min(obs.height_sigma, 1.0)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_basic_fit_recovers_a_simulated_printer_within_4_sigma(seed):
    """Heights at 37 points with 20 µm noise, stated: every parameter within 4σ of the truth, χ² plausible."""
    from benchmarks.klipper_descent import simulated_case
    nominal, truth, _, _ = simulated_case(seed)
    truth = truth.with_vector(("arm_a", "arm_b", "arm_c"), nominal.arms)   # what the 6 parameters can express
    rng = np.random.default_rng(seed)
    xy = np.vstack([default_points(50.0), disc_points(50.0, 30, rng)])
    stable = truth.stable_position(np.column_stack([xy, np.zeros(len(xy))]))
    obs = Observations(heights=rng.normal(0.0, 0.02, len(xy)), height_stable=stable, height_sigma=0.02)
    fit = fit_reduced(nominal, obs, BASIC, noise_known=True)
    assert fit.converged
    assert np.all(np.abs(fit.model.vector(BASIC) - truth.vector(BASIC)) <= 4 * fit.std)
    assert 0.3 < fit.noise_scale < 2.0


def test_least_squares_is_not_worse_than_the_search():
    c = compare(seed=2)
    assert c["lsq_status"] == "converged"
    assert c["lsq_sse"] <= c["descent_sse"] * (1 + 1e-12)


def test_too_few_equations_is_refused():
    with pytest.raises(ValueError, match="cannot determine"):
        fit_reduced(NOMINAL, Observations(heights=HEIGHTS[:5], height_stable=STABLE[:5]), BASIC)


def test_nees_of_the_basic_fit_over_200_trials():
    """σ from the covariance is honest: the mean NEES of 200 simulated 37-point fits is inside its 99.9 % interval."""
    from benchmarks.klipper_descent import simulated_case
    from gcal.estimation.chi2 import quantile
    nominal, truth, _, _ = simulated_case(21)
    truth = truth.with_vector(("arm_a", "arm_b", "arm_c"), nominal.arms)
    rng = np.random.default_rng(21)
    xy = np.vstack([default_points(50.0), disc_points(50.0, 30, rng)])
    stable = truth.stable_position(np.column_stack([xy, np.zeros(len(xy))]))
    trials, k, nees = 200, len(BASIC), []
    for _ in range(trials):
        obs = Observations(heights=rng.normal(0.0, 0.02, len(xy)), height_stable=stable, height_sigma=0.02)
        fit = fit_reduced(nominal, obs, BASIC, noise_known=True)
        e = fit.model.vector(BASIC) - truth.vector(BASIC)
        nees.append(e @ np.linalg.solve(fit.covariance, e))
    low, high = quantile(0.0005, trials * k) / trials, quantile(0.9995, trials * k) / trials
    assert low <= np.mean(nees) <= high, (np.mean(nees), low, high)


def test_noise_interval_covers_the_true_noise_as_stated():
    from gcal.estimation.klipper_fit import dof_for_noise_within, noise_interval
    rng = np.random.default_rng(4)
    for dof in (1, 3, 10):
        low, high = noise_interval(dof)
        ratio = np.sqrt(dof / rng.chisquare(dof, 200_000))          # σ/σ̂ for unit σ
        covered = np.mean((ratio >= low) & (ratio <= high))
        assert abs(covered - 0.95) <= 4 * np.sqrt(0.95 * 0.05 / 200_000)
    need = dof_for_noise_within(0.2)
    for dof, inside in ((need - 1, False), (need, True)):
        low, high = noise_interval(dof)
        assert (low >= 0.8 and high <= 1.2) == inside
