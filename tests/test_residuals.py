"""Residuals by measurement type: standardised by their leverage, they have unit spread when the noise is right."""
import numpy as np
import pytest

from gcal.report import plots
from gcal.estimation.residuals import leverages, residual_samples
from tests.conftest import consistent_fit, small_calibration


def test_leverages_sum_to_the_number_of_unknowns():
    """The trace of the hat matrix is its rank: 6 per pose, the free geometry and the lock set variables."""
    for args, lock_dims in ((("position",), 0), (("locked", ("U1", "S4"), 80), 2 + 3)):
        result, problem = consistent_fit(*args)
        z = plots.standardised_residuals(result, problem.noise)
        total = sum(float(h.sum()) for _, _, h in z.values())
        assert total == pytest.approx(6 * problem.campaign.n + result.rank + lock_dims, abs=1e-6)
        assert all(((h > -1e-12) & (h < 1 + 1e-12)).all() for _, _, h in z.values())


@pytest.mark.parametrize("args", [("position",), ("pose",), ("locked", ("U1", "S4"), 80)])
def test_standardised_residuals_of_a_consistent_fit_have_unit_spread(args):
    result, problem = consistent_fit(*args)
    z = plots.standardised_residuals(result, problem.noise)
    raw = plots.residual_samples(result)
    sigma = {"q": problem.noise.q, "position": problem.noise.position, "orientation": problem.noise.orientation,
             "lock": problem.noise.lock}
    for kind, (values, _, _) in z.items():
        spread = float(np.nanstd(values))
        assert 0.88 < spread < 1.12, f"{kind}: standardised spread {spread:.3f}"
    # The raw whitened leg residuals are far narrower (the poses absorb their noise): the test above would fail on them.
    raw_q = float(np.std(raw["q"][0] / sigma["q"]))
    assert raw_q < 0.7, raw_q


def test_standardised_residuals_see_a_wrong_noise_model():
    result, problem = consistent_fit("position", stated=0.5)      # the calibration is told half the real noise
    z = plots.standardised_residuals(result, problem.noise)
    assert all(1.8 < np.nanstd(v) < 2.3 for v, _, _ in z.values())


@pytest.mark.parametrize("args", [("position",), ("locked", ("U1", "S4"), 70)])
def test_leverages_are_the_diagonal_of_the_hat_matrix(args):
    """One array per block, shaped as its residuals; each leverage in [0, 1]; and their sum is the trace of the
    hat matrix, the number of unknowns (6 per pose, the free parameters, the lock set variables)."""
    result, problem = consistent_fit(*args)
    h = leverages(result, problem.noise)
    assert [x.shape for x in h] == [b.error.shape for b in result.blocks]
    values = np.concatenate([x.ravel() for x in h])
    eps = 1e3 * np.finfo(float).eps                       # a few hundred roundings of unit-scale sums
    assert values.min() >= -eps and values.max() <= 1 + eps
    locks = {b.lock: b.H_lock.shape[2] for b in result.blocks if b.kind == "lock"}
    unknowns = 6 * problem.campaign.n + int(np.sum(result.identifiable)) + sum(locks.values())
    assert values.sum() == pytest.approx(unknowns, rel=1e-9)


def test_raw_samples_split_full_poses_and_flag_the_down_weighted_configurations():
    result, *_ = small_calibration()
    samples = residual_samples(result)
    assert set(samples) == {b.kind for b in result.blocks}
    down = {k for k, _, _ in result.downweighted}
    for kind, (values, configs, flagged) in samples.items():
        assert values.shape == configs.shape == flagged.shape
        assert set(configs[flagged]) <= down
    assert flagged.any() or not down
    pose_result, _ = consistent_fit("pose")
    assert {"orientation", "position"} <= set(residual_samples(pose_result))
