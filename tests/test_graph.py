"""The batched linearization is the linearization of the reference CustomFactor graph."""
import numpy as np
import pytest

from gcal.io.campaign import Campaign
from gcal.estimation.frame import pose_from_spec
from gcal.estimation.graph import Problem, build_graph, gaussian_graph, initial_state, residual_blocks
from gcal.model.lie import Frames
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure, perturb_robot, sample_locked_sjoint, sample_locked_ujoint, sample_poses


@pytest.fixture(scope="module")
def every_kind_of_row():
    """A campaign with rows of every measurement type, measured on a robot that differs from nominal."""
    rng = np.random.default_rng(4)
    layout = Layout(measured=("gamma", "t1off2", "t2off5"))
    true = perturb_robot(TABLE_1, layout, layout.names, rng)
    R, t = sample_poses(true, 12, rng)
    parts = [measure(true, MethodSpec("pose"), R[:3], t[:3], rng, Noise()),
             measure(true, MethodSpec("position"), R[3:6], t[3:6], rng, Noise()),
             measure(true, MethodSpec("inclinometers"), R[6:9], t[6:9], rng, Noise()),
             measure(true, MethodSpec("encoders", encoders=((2, 1), (5, 2), (1, 1))), R[9:], t[9:], rng, Noise())]
    Ru, tu = sample_locked_ujoint(true, 3, 4, rng)
    Rs, ts = sample_locked_sjoint(true, 6, 4, rng)
    parts.append(measure(true, MethodSpec("locked", locked=("U3",)), Ru, tu, rng, Noise(), lock="U3", lock_set=0))
    parts.append(measure(true, MethodSpec("locked", locked=("S6",)), Rs, ts, rng, Noise(), lock="S6", lock_set=1))
    return Problem(TABLE_1, Campaign.concatenate(parts), layout, Noise())


def test_batched_linearization_equals_the_custom_factor_graph(every_kind_of_row):
    problem = every_kind_of_row
    state = initial_state(problem)        # nominal robot: every residual is non-zero
    values = state.values()
    reference = build_graph(problem).linearize(values)
    batched = gaussian_graph(problem, residual_blocks(problem, state), np.arange(problem.layout.size))
    L_ref, eta_ref = reference.hessian()
    L_bat, eta_bat = batched.hessian()
    assert L_ref.shape == L_bat.shape
    scale = np.abs(L_ref).max()
    assert np.abs(L_ref - L_bat).max() < 1e-9 * scale
    assert np.abs(eta_ref - eta_bat).max() < 1e-9 * np.abs(eta_ref).max()


def test_batched_cost_equals_the_graph_error(every_kind_of_row):
    from gcal.estimation.calibration import cost_and_weights
    problem = every_kind_of_row
    state = initial_state(problem)
    cost, _ = cost_and_weights(problem, residual_blocks(problem, state), None)
    assert cost == pytest.approx(build_graph(problem).error(state.values()), rel=1e-10)


@pytest.fixture(scope="module")
def measured_in_a_tracker_frame():
    """Pose and position rows measured in an instrument frame 2 m and 30° away, of a target off F_E,
    with leg, inclinometer and lock rows beside them; the frames' charts are away from 0."""
    rng = np.random.default_rng(6)
    layout = Layout(measured=("gamma",), frame=True, target=True)
    true = perturb_robot(TABLE_1, Layout(measured=("gamma",)), Layout(measured=("gamma",)).names, rng)
    frames = Frames(*pose_from_spec("2,0,0.5,5,-3,30"), *pose_from_spec("0.03,0.01,0.04,10,0,-20"))
    R, t = sample_poses(true, 9, rng)
    parts = [measure(true, MethodSpec("pose"), R[:3], t[:3], rng, Noise(), frames=frames),
             measure(true, MethodSpec("position"), R[3:6], t[3:6], rng, Noise(), frames=frames),
             measure(true, MethodSpec("inclinometers"), R[6:], t[6:], rng, Noise())]
    Ru, tu = sample_locked_ujoint(true, 2, 4, rng)
    parts.append(measure(true, MethodSpec("locked", locked=("U2",)), Ru, tu, rng, Noise(), lock="U2", lock_set=0))
    origin = Frames(*pose_from_spec("1.98,0.01,0.49,4,-2,31"), *pose_from_spec("0.02,0.01,0.05,8,1,-21"))
    problem = Problem(TABLE_1, Campaign.concatenate(parts), layout, Noise(), frame_origin=origin)
    state = initial_state(problem)
    state.g[layout.frame_slice] = rng.normal(scale=0.01, size=6)
    state.g[layout.target_slice] = rng.normal(scale=0.01, size=6)
    return problem, state


def test_in_a_tracker_frame_the_batched_linearization_equals_the_custom_factor_graph(measured_in_a_tracker_frame):
    problem, state = measured_in_a_tracker_frame
    reference = build_graph(problem).linearize(state.values())
    batched = gaussian_graph(problem, residual_blocks(problem, state), np.arange(problem.layout.size))
    L_ref, eta_ref = reference.hessian()
    L_bat, eta_bat = batched.hessian()
    assert L_ref.shape == L_bat.shape
    assert np.abs(L_ref - L_bat).max() < 1e-9 * np.abs(L_ref).max()
    assert np.abs(eta_ref - eta_bat).max() < 1e-9 * np.abs(eta_ref).max()


def test_in_a_tracker_frame_the_batched_cost_equals_the_graph_error(measured_in_a_tracker_frame):
    from gcal.estimation.calibration import cost_and_weights
    problem, state = measured_in_a_tracker_frame
    cost, _ = cost_and_weights(problem, residual_blocks(problem, state), None)
    assert cost == pytest.approx(build_graph(problem).error(state.values()), rel=1e-10)
