"""The information of a candidate configuration: the planner's prediction is what calibrate reports."""
import numpy as np
import pytest

from gcal.planning import plan as P
from gcal.estimation.calibration import calibrate
from gcal.analysis.design import frame_layout, identify_method
from gcal.estimation.graph import Problem
from gcal.model.lie import Frames, expmap
from gcal.io.noise import Noise
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES
from gcal.planning.information import CRITERIA, indices_of, parameter_scale
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure
from tests.conftest import PLAN_SPECS as SPECS


@pytest.mark.parametrize("method", ["position", "encoders", "locked", "pose", "inclinometers"])
def test_predicted_std_equals_what_calibrate_reports_at_those_configurations(method):
    spec = SPECS[method]
    noise = Noise(q=3e-6, position=2e-5, angle=1e-5, lock=2e-6)
    n = 30 if method != "encoders" else 48
    plan = P.make_plan(TABLE_1, spec, n, pool_size=400, noise=noise, seed=2, compare=False)
    locks = {"lock": plan.lock, "lock_set": plan.lock_set} if method == "locked" else {}
    campaign = measure(TABLE_1, spec, plan.world_R_ee, plan.world_t_ee, **locks)     # noise-free, nominal robot
    result = calibrate(Problem(TABLE_1, campaign, spec.layout(), noise), method=spec.describe())
    free = [result.names.index(n) for n in plan.names]
    assert np.all(result.identifiable[free]) and result.rank == len(plan.names)
    np.testing.assert_allclose(plan.std, result.std[free], rtol=1e-6)


# An instrument 2 m away, turned 30° about a tilted axis: a frame far from the planner's identity origin.
FAR = Frames(expmap(np.radians(30.0) * np.array([1.0, 2.0, 2.0]) / 3.0), np.array([2.0, 0.0, 0.0]))


@pytest.mark.parametrize("method, rank, size", [("position", 39, 48), ("pose", 42, 54)])
def test_frame_estimate_predicts_what_calibrate_frame_estimate_reports(method, rank, size):
    spec = SPECS[method]
    noise = Noise(q=3e-6, position=2e-5, orientation=1e-5)
    plan = P.make_plan(TABLE_1, spec, 30, pool_size=400, noise=noise, seed=2, compare=False, frame="estimate")
    layout = frame_layout(spec)
    assert plan.frame == "estimate" and plan.to_json()["frame"] == "estimate"
    assert layout.size == size and len(plan.names) == rank
    frames = INSTRUMENT_FRAME_NAMES + (TARGET_FRAME_NAMES if method == "pose" else ())
    assert set(frames) <= set(plan.names)                          # the frame charts are planned for
    base = P.make_plan(TABLE_1, spec, 30, pool_size=400, noise=noise, seed=2, compare=False)
    assert set(base.names) - set(plan.names)                      # the base coordinates the frame absorbs
    campaign = measure(TABLE_1, spec, plan.world_R_ee, plan.world_t_ee, frames=FAR)   # noise-free, nominal robot
    result = calibrate(Problem(TABLE_1, campaign, layout, noise), method=spec.describe())
    free = [result.names.index(n) for n in plan.names]
    assert np.all(result.identifiable[free]) and result.rank == rank
    np.testing.assert_allclose(plan.std, result.std[free], rtol=1e-6)


@pytest.mark.parametrize("method", ["position", "pose"])
def test_frame_estimate_prediction_does_not_depend_on_where_the_instrument_stands(method):
    spec = SPECS[method]
    candidates = P.sample_candidates(TABLE_1, spec, 120, np.random.default_rng(4))
    names = identify_method(TABLE_1, spec, frame=True).identifiable
    rows = np.arange(0, 120, 3)
    cov = [P.geometry_covariance(P.candidate_information(TABLE_1, spec, candidates, names, Noise(), frame=True,
                                                         frame_origin=origin), rows)
           for origin in (None, FAR)]
    np.testing.assert_allclose(np.sqrt(np.diag(cov[1])), np.sqrt(np.diag(cov[0])), rtol=1e-6)
    assert cov[0].shape == (len(names),) * 2


def test_indices_of_a_known_covariance():
    """Σ = diag(1, 4): singular values of J are 1 and ½ (σ_i = 1/√μ_i)."""
    cov = np.diag([1.0, 4.0])
    idx = indices_of(cov, np.eye(2))
    assert set(idx) == set(CRITERIA)
    assert idx["d"] == pytest.approx(0.5) and idx["a"] == pytest.approx(2.5) and idx["max-std"] == pytest.approx(2.0)
    assert idx["e"] == pytest.approx(0.5) and idx["o2"] == pytest.approx(0.5) and idx["o4"] == pytest.approx(0.25)
    assert idx["o5"] == pytest.approx(1 / 3) and idx["i"] == pytest.approx(5.0)
    assert all(np.isnan(v) for v in indices_of(np.diag([1.0, 0.0])).values())


def test_parameters_count_in_units_of_their_prior_error():
    assert list(parameter_scale(["xA1", "gamma", "qoff2", "frame_rx"], "ups")) == [1e-3, 1e-3, 1e-3, 1e-3]
