"""A campaign's σ columns: read and written, refused when wrong, and used as the weight of each reading."""
from dataclasses import replace

import numpy as np
import pytest

from gcal.estimation.calibration import cost_and_weights, calibrate
from gcal.io.campaign import Campaign, known_columns, read_campaign, write_campaign
from gcal.io.campaign_sigmas import sigma_columns
from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem, build_graph, gaussian_graph, initial_state, residual_blocks
from gcal.io.methods import MethodSpec
from gcal.planning.monte_carlo import montecarlo
from gcal.io.noise import Noise
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure, perturb_robot, sample_poses

SIX = 6.0    # the largest σ of a campaign over its smallest, as one tracker campaign's U(95)


def _spread_sigmas(campaign: Campaign, rng) -> dict:
    """A σ for every reading the campaign has, each between 1/6 and 1 of its type's default, NaN elsewhere."""
    noise, sigmas = Noise(), {}
    known = known_columns(campaign.n_legs)
    for name, reading in sigma_columns(campaign.n_legs).items():
        m = known[reading]
        if m.field is None:                                   # the leg readings, on every row
            present, default = np.ones(campaign.n, dtype=bool), noise.q
        else:
            j = m.csv_columns(campaign.n_legs).index(reading)
            present = np.isfinite(campaign.measurements[m.field][:, j])
            default = noise.orientation if name == "sigma_orientation" else getattr(noise, m.noise_key())
        if present.any():
            sigmas[name] = np.where(present, default * np.exp(rng.uniform(-np.log(SIX), 0.0, campaign.n)), np.nan)
    return sigmas


@pytest.fixture(scope="module")
def weighted_rows():
    """Rows of every measurement type with a σ for every reading, on a robot that differs from nominal."""
    rng = np.random.default_rng(23)
    layout = Layout(measured=("gamma",))
    true = perturb_robot(TABLE_1, layout, layout.names, rng)
    R, t = sample_poses(true, 12, rng)
    parts = [measure(true, MethodSpec("pose"), R[:3], t[:3], rng, Noise()),
             measure(true, MethodSpec("position"), R[3:6], t[3:6], rng, Noise()),
             measure(true, MethodSpec("inclinometers"), R[6:9], t[6:9], rng, Noise()),
             measure(true, MethodSpec("encoders", encoders=((2, 1), (5, 2))), R[9:], t[9:], rng, Noise())]
    campaign = Campaign.concatenate(parts)
    campaign = replace(campaign, sigmas=_spread_sigmas(campaign, rng))
    return Problem(TABLE_1, campaign, layout, Noise())


def test_every_kind_of_reading_has_a_sigma_column_and_the_fixture_uses_each(weighted_rows):
    names = set(sigma_columns(6))
    assert {"sigma_q1", "sigma_q6", "sigma_px", "sigma_pz", "sigma_orientation", "sigma_alpha2",
            "sigma_theta1_2", "sigma_theta2_5", "sigma_ballbar"} <= names
    assert {"sigma_q1", "sigma_px", "sigma_orientation", "sigma_alpha1", "sigma_theta1_2",
            "sigma_theta2_5"} <= set(weighted_rows.campaign.sigmas)


def test_with_sigma_columns_the_batched_linearization_equals_the_custom_factor_graph(weighted_rows):
    problem = weighted_rows
    state = initial_state(problem)
    reference = build_graph(problem).linearize(state.values())
    batched = gaussian_graph(problem, residual_blocks(problem, state), np.arange(problem.layout.size))
    L_ref, eta_ref = reference.hessian()
    L_bat, eta_bat = batched.hessian()
    assert np.abs(L_ref - L_bat).max() < 1e-9 * np.abs(L_ref).max()
    assert np.abs(eta_ref - eta_bat).max() < 1e-9 * np.abs(eta_ref).max()
    cost, _ = cost_and_weights(problem, residual_blocks(problem, state), None)
    assert cost == pytest.approx(build_graph(problem).error(state.values()), rel=1e-10)


def test_each_reading_is_whitened_by_its_own_sigma(weighted_rows):
    """The cost is ½ Σ (e/σ)² with σ from the columns where given: recomputed here from the raw errors."""
    problem = weighted_rows
    state = initial_state(problem)
    blocks = residual_blocks(problem, state)
    plain = Problem(problem.robot, replace(problem.campaign, sigmas={}), problem.layout, problem.noise)
    plain_blocks = residual_blocks(plain, state)
    c = problem.campaign
    by_kind = {b.kind: b for b in blocks}
    b = by_kind["position"]
    expected = b.error / np.c_[[c.sigmas[f"sigma_p{a}"][b.rows] for a in "xyz"]].T
    assert np.allclose(b.error / b.sigmas, expected, rtol=4 * np.finfo(float).eps)
    cost, _ = cost_and_weights(problem, blocks, None)
    plain_cost, _ = cost_and_weights(plain, plain_blocks, None)
    assert cost > plain_cost          # every σ given is below its type's default, so each weight is larger


def test_one_sigma_column_equal_to_the_noise_changes_nothing():
    rng = np.random.default_rng(5)
    true = perturb_robot(TABLE_1, MethodSpec("position").layout(), MethodSpec("position").layout().names, rng)
    R, t = sample_poses(true, 60, rng)
    campaign = measure(true, MethodSpec("position"), R, t, rng, Noise())
    layout = MethodSpec("position").layout()
    same = replace(campaign, sigmas={f"sigma_p{a}": np.full(campaign.n, Noise().position) for a in "xyz"})
    a = calibrate(Problem(TABLE_1, campaign, layout, Noise()), method="position")
    b = calibrate(Problem(TABLE_1, same, layout, Noise()), method="position")
    assert a.iterations == b.iterations
    scale = np.abs(a.estimate).max()
    assert np.abs(a.estimate - b.estimate).max() <= 1e3 * np.finfo(float).eps * scale   # the same arithmetic, reordered
    assert np.allclose(a.std, b.std, rtol=1e-9, equal_nan=True)


def test_sigma_columns_are_written_and_read_back(tmp_path, weighted_rows):
    c = weighted_rows.campaign
    write_campaign(c, tmp_path / "c.csv")
    back = read_campaign(tmp_path / "c.csv")
    assert set(back.sigmas) == set(c.sigmas)
    for name in c.sigmas:
        assert np.array_equal(back.sigmas[name], c.sigmas[name], equal_nan=True)
    assert not any(k.startswith("sigma_") for k in back.extra)
    rows = back.subset([0, 4])
    assert rows.sigmas["sigma_px"][1] == c.sigmas["sigma_px"][4]


def _csv(tmp_path, header, row):
    path = tmp_path / "c.csv"
    path.write_text(",".join(header) + "\n" + ",".join(row) + "\n" + ",".join(row) + "\n")
    return path


Q = ["q1", "q2", "q3", "q4", "q5", "q6"]
LEGS = ["0.1"] * 6


@pytest.mark.parametrize("header, row, words", [
    (Q + ["px", "py", "pz", "sigma_px"], LEGS + ["1", "2", "3", "-1e-6"], ("row 1", "sigma_px", "at least")),
    (Q + ["px", "py", "pz", "sigma_px"], LEGS + ["1", "2", "3", "0"], ("row 1", "sigma_px", "at least")),
    (Q + ["px", "py", "pz", "sigma_px"], LEGS + ["1", "2", "3", "0.5"], ("row 1", "sigma_px",)),
    (Q + ["px", "py", "pz", "sigma_px"], LEGS + ["1", "2", "3", "nan"], ("row 1", "sigma_px", "finite")),
    (Q + ["px", "py", "pz", "sigma_px"], LEGS + ["1", "2", "3", "abc"], ("row 1", "sigma_px", "not a number")),
    (Q + ["px", "py", "pz", "sigma_px"], LEGS + ["", "", "", "1e-6"], ("row 1", "sigma_px", "'px'", "empty")),
    (Q + ["sigma_alpha1"], LEGS + ["1e-6"], ("row 1", "sigma_alpha1", "'alpha1'")),
    (Q + ["px", "py", "pz", "sigma_orientation"], LEGS + ["1", "2", "3", "1e-6"], ("sigma_orientation", "'qw'")),
    (Q + ["sigma_q7"], LEGS + ["1e-6"], ("sigma_q7", "σ of no reading")),
    (Q + ["Sigma_px"], LEGS + ["1e-6"], ("Sigma_px", "σ of no reading")),
    (Q + ["sigma_lock"], LEGS + ["1e-6"], ("sigma_lock", "σ of no reading")),
])
def test_a_bad_sigma_column_is_one_line_naming_row_and_column(tmp_path, header, row, words):
    with pytest.raises(GcalInputError) as exc:
        read_campaign(_csv(tmp_path, header, row))
    message = str(exc.value)
    assert "\n" not in message and "c.csv" in message
    for w in words:
        assert w in message, (w, message)


# --- the σ of each reading is what makes NEES honest ----------------------------------------------

def _six_fold(n: int) -> dict:
    """Per-point σ (the same on x, y, z) from 2 to 12 µm, log-uniform: a factor of 6 between points."""
    sigma = np.exp(np.random.default_rng(23).uniform(np.log(2e-6), np.log(12e-6), n))
    assert sigma.max() / sigma.min() > 5.5
    return {f"sigma_p{a}": sigma for a in "xyz"}


@pytest.mark.slow      # about 10 s: three Monte-Carlo runs of 60 trials
def test_nees_is_honest_with_the_sigma_of_each_point_and_not_with_one_sigma_for_all():
    """Mean NEES of 60 trials against its 99.9 % interval χ²(60·b)/60, b = 39 (position method).

    The readings carry the noise of their own σ in every run. Weighted by those σ,
    the mean NEES must fall inside; with the σ columns dropped the fit weighs
    every point by ``--noise position`` (its default 10 µm, above most points'
    σ), and the reported covariance no longer matches the spread: outside.
    The interval is exact (χ² quantiles), so the test fails if the weighting is wrong.
    """
    n, trials = 100, 60
    sigmas = _six_fold(n)
    spec = MethodSpec("position")
    weighted = montecarlo(TABLE_1, spec, trials, n_configs=n, seed=3, sigmas=sigmas)
    dropped = montecarlo(TABLE_1, spec, trials, n_configs=n, seed=3, sigmas=sigmas, weighted=False)
    lo, hi = weighted.nees_bounds_999
    assert lo <= weighted.mean_nees <= hi, (weighted.mean_nees, lo, hi)
    assert not lo <= dropped.mean_nees <= hi, (dropped.mean_nees, lo, hi)
    # The same estimates with the weights are also closer to the truth: the spread shrinks.
    assert np.mean(weighted.rms_error**2) < np.mean(dropped.rms_error**2)


def test_sigma_columns_that_understate_the_noise_are_named_by_the_advice():
    from gcal.api import calibrate as calibrate_campaign
    from gcal.tracker_samples import simulate_tracker_campaign
    campaign, _ = simulate_tracker_campaign(TABLE_1, 80, seed=4)
    understated = replace(campaign, sigmas={k: v / 6 for k, v in campaign.sigmas.items()})
    fit = calibrate_campaign(understated).result.fit
    assert not fit.consistent and fit.noise_scale > 2
    assert "σ columns (sigma_px, sigma_py, sigma_pz) are" in fit.advice and "too small" in fit.advice
    assert calibrate_campaign(campaign).result.fit.consistent


def test_the_reports_noise_floor_is_that_of_the_points_own_sigma():
    from gcal.io.campaign_sigmas import rms_position_sigma
    c = Campaign(q=np.zeros((4, 6)), position=np.ones((4, 3)),
                 sigmas={"sigma_px": [1e-6, 2e-6, np.nan, 3e-6], "sigma_py": [1e-6] * 4, "sigma_pz": [1e-6] * 4})
    expected = np.sqrt(np.mean(np.r_[[1e-6, 2e-6, 1e-5, 3e-6], [1e-6] * 8] ** 2))
    assert rms_position_sigma(c, 1e-5) == pytest.approx(expected, rel=4 * np.finfo(float).eps)
    assert rms_position_sigma(replace(c, sigmas={}), 1e-5) == 1e-5


def test_the_report_states_the_sigma_columns_and_their_floor():
    from gcal.report import plots
    from gcal.api import calibrate as calibrate_campaign
    from gcal.io.campaign_sigmas import rms_position_sigma
    from gcal.report.calibration_report import _sigmas_html, verdict_html
    from gcal.tracker_samples import simulate_tracker_campaign
    campaign, _ = simulate_tracker_campaign(TABLE_1, 80, seed=4)
    run = calibrate_campaign(campaign, holdout=0.2)
    z = plots.standardised_residuals(run.result, run.problem.noise)
    text = verdict_html(run.result, run.problem, run.after, z)
    floor = np.sqrt(3) * rms_position_sigma(run.problem.campaign, run.problem.noise.position)
    assert f"noise floor of {1e6 * floor:.3g} µm" in text and "points’ own σ" in text
    assert floor < np.sqrt(3) * run.problem.noise.position       # the points' σ are below the default 10 µm
    assert "<code>sigma_px</code> on 64 rows" in _sigmas_html(run.problem.campaign)
    assert _sigmas_html(replace(campaign, sigmas={})) == ""
