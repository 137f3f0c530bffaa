"""Instrument frame: the chart, rigid registration, and a calibration in a tracker's own frame."""
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from gcal.factors.registry import geometry_vector
from gcal.analysis.accuracy import accuracy, registered_accuracy
from gcal.estimation.calibration import calibrate
from gcal.io.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.estimation.frame import pose_from_spec, register_points, register_poses, registration
from gcal.estimation.graph import Problem
from gcal.model.lie import Frames, base_frame, chart, expmap, logmap, right_jacobian
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import frame_layout, identify_method
from gcal.model.parameters import BASE_FRAME_NAMES, Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure, perturb_robot, sample_poses, simulate_campaign
from tests.tolerances import ROUNDING

TRACKER = Frames(*pose_from_spec("2,0,0.5,0,0,30"))                 # 2 m and 30° from the base
TARGET = pose_from_spec("0.03,-0.02,0.05,10,-5,20", "--target-frame")   # a 6-DoF target a few cm off F_E


def rotation(seed, scale=1.0):
    return expmap(np.random.default_rng(seed).normal(scale=scale, size=3))


# --- the chart -------------------------------------------------------------------------------------

@pytest.mark.parametrize("w", [np.zeros(3), np.array([1e-7, -2e-7, 3e-8]), np.array([0.3, -0.2, 0.5]),
                               np.array([2.0, 1.0, -1.5])])
def test_right_jacobian_is_the_derivative_of_exp(w):
    # Exp(ω)ᵀ·Exp(ω + δ) = Exp(Jr(ω)·δ) to first order
    numerical = numericalDerivative11(lambda d: gtsam.Rot3.Logmap(gtsam.Rot3(expmap(w).T @ expmap(w + d))),
                                      np.zeros(3), 1e-6)
    np.testing.assert_allclose(right_jacobian(w), numerical, rtol=0, atol=1e-8)


def test_chart_jacobian_maps_to_the_body_perturbation():
    R0, t0 = rotation(1), np.array([2.0, -1.0, 0.5])
    delta = np.array([0.2, -0.4, 0.1, 0.03, 0.02, -0.05])
    R, t, C = chart(R0, t0, delta)

    def body(d):
        R1, t1, _ = chart(R0, t0, delta + d)
        return gtsam.Pose3.Logmap(gtsam.Pose3(gtsam.Rot3(R), t).between(gtsam.Pose3(gtsam.Rot3(R1), t1)))

    np.testing.assert_allclose(C, numericalDerivative11(body, np.zeros(6), 1e-6), rtol=0, atol=1e-8)
    np.testing.assert_allclose(R, R0 @ expmap(delta[:3]), atol=ROUNDING)
    np.testing.assert_allclose(t, t0 + R0 @ delta[3:], atol=ROUNDING)


def test_instrument_frame_spec_is_metres_then_degrees_z_y_x():
    R, t = pose_from_spec("1, 2, 3, 0, 0, 90")
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=ROUNDING)
    np.testing.assert_allclose(t, [1.0, 2.0, 3.0])
    R, _ = pose_from_spec("0,0,0,10,20,30")
    expected = (gtsam.Rot3.Rz(np.radians(30)) * gtsam.Rot3.Ry(np.radians(20)) * gtsam.Rot3.Rx(np.radians(10))).matrix()
    np.testing.assert_allclose(R, expected, atol=ROUNDING)
    for bad in ("1,2,3", "1,2,3,4,5,x", "1,2,3,4,5,nan", ""):
        with pytest.raises(GcalInputError, match="six numbers"):
            pose_from_spec(bad)


# --- registration ----------------------------------------------------------------------------------

def test_kabsch_recovers_a_rigid_transform_and_never_a_reflection():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(20, 3))
    R, t = rotation(2), np.array([1.0, -2.0, 3.0])
    R_est, t_est = register_points(p, p @ R.T + t)
    np.testing.assert_allclose(R_est, R, atol=1e-12)
    np.testing.assert_allclose(t_est, t, atol=1e-12)
    mirrored = p * [1.0, 1.0, -1.0]                     # the best orthogonal map is a reflection
    R_est, _ = register_points(p, mirrored)
    assert np.linalg.det(R_est) == pytest.approx(1.0)


@pytest.mark.parametrize("points, words", [
    (np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0]), "one line"),
    (np.outer(np.linspace(0, 0.3, 50), [1.0, 0.0, 0.0]) + np.random.default_rng(0).normal(scale=1e-5, size=(50, 3)),
     "one line"),                                              # a line measured with a tracker's noise
    (np.array([[0.0, 0, 0], [1, 0, 0]] * 5), "2 distinct"),
    (np.zeros((6, 3)), "1 distinct"),
])
def test_degenerate_positions_are_refused(points, words):
    with pytest.raises(GcalInputError, match=words):
        register_points(points, points + 1.0)


def test_pose_registration_recovers_the_instrument_and_the_target_frames():
    R, t = sample_poses(TABLE_1, 30, np.random.default_rng(3))
    (R_I, t_I), (R_T, t_T) = (TRACKER.instrument_R_base, TRACKER.instrument_t_base), TARGET
    measured_R = R_I @ R @ R_T
    measured_t = (R @ t_T + t) @ R_I.T + t_I
    (R_X, t_X), (R_Y, t_Y) = register_poses(R, t, measured_R, measured_t)
    for est, true in ((R_X, R_I), (t_X, t_I), (R_Y, R_T), (t_Y, t_T)):
        np.testing.assert_allclose(est, true, atol=1e-10)
    yaw = expmap(np.outer(np.linspace(0.0, 0.3, 30), [0.0, 0.0, 1.0]))
    with pytest.raises(GcalInputError, match="one axis"):
        register_poses(yaw, t, yaw, t)


# --- identifiability -------------------------------------------------------------------------------

def test_an_estimated_instrument_frame_absorbs_the_base_frame_coordinates():
    ident = identify_method(TABLE_1, MethodSpec("position"), frame=True)
    assert (ident.rank, len(ident.priority_order)) == (39, 48)
    assert set(ident.non_identifiable) == set(BASE_FRAME_NAMES) | {"yB2", "zB2", "zB6"}
    assert ident.rank_gap_decades > 8


def test_a_target_frame_also_absorbs_the_platform_frame_coordinates():
    ident = identify_method(TABLE_1, MethodSpec("pose"), frame=True)
    assert (ident.rank, len(ident.priority_order)) == (42, 54)
    assert set(ident.non_identifiable) == set(BASE_FRAME_NAMES) | {"xB1", "yB1", "zB1", "yB2", "zB2", "zB6"}
    assert ident.rank_gap_decades > 8


def test_methods_without_positions_have_no_instrument_frame():
    with pytest.raises(GcalInputError, match="positions or poses"):
        frame_layout(MethodSpec("inclinometers"))


# --- accuracy after registration -------------------------------------------------------------------

def test_registered_nominal_accuracy_does_not_depend_on_where_the_tracker_stands():
    rng = np.random.default_rng(5)
    truth = perturb_robot(TABLE_1, Layout(), Layout().names, rng)
    R, t = sample_poses(truth, 60, rng)
    in_base = measure(truth, MethodSpec("position"), R, t)
    in_tracker = measure(truth, MethodSpec("position"), R, t, frames=TRACKER)
    train, held = np.arange(40), np.arange(40, 60)
    a = registered_accuracy(TABLE_1, in_base.subset(train), in_base.subset(held))
    b = registered_accuracy(TABLE_1, in_tracker.subset(train), in_tracker.subset(held))
    np.testing.assert_allclose(a.position_errors, b.position_errors, rtol=0, atol=1e-9)
    assert b.registered and 1e-4 < b.position.rms < 1e-2           # the geometry's millimetres, not metres
    assert accuracy(TABLE_1, in_tracker.subset(held)).position.rms > 1.0
    exact = accuracy(truth, in_tracker.subset(held), TRACKER)
    assert exact.position.max < 1e-9


# --- calibration in a tracker's frame --------------------------------------------------------------

def body_error(estimated, R_true, t_true):
    """``ε`` with ``estimated·Exp(ε) = true`` (first order in the translation), ``[ω, v]``."""
    Re, te = estimated.rotation, estimated.translation
    return np.r_[logmap(Re.T @ R_true), Re.T @ (t_true - te)]


def calibrated_in_tracker(spec, seed, truth_names, frames, n_configs=None):
    rng = np.random.default_rng(seed)
    truth = perturb_robot(TABLE_1, spec.layout(), truth_names, rng)
    n = n_configs or spec.default_configurations()
    campaign, _, _ = simulate_campaign(truth, spec, n, rng, noise=Noise(), frames=frames)
    problem = Problem(TABLE_1, campaign, frame_layout(spec), Noise())
    return calibrate(problem, method=spec.describe()), truth


def test_a_position_campaign_in_a_tracker_frame_is_calibrated_in_the_robots_own_frame():
    spec = MethodSpec("position")
    ident = identify_method(TABLE_1, spec, frame=True)
    geometry = [n for n in ident.identifiable if n in Layout().names]
    result, truth = calibrated_in_tracker(spec, 11, geometry, TRACKER)
    assert result.converged, result.message
    assert set(result.identifiability.non_identifiable) == set(ident.non_identifiable)
    eps = body_error(result.measurement_frame, TRACKER.instrument_R_base, TRACKER.instrument_t_base)
    assert np.all(np.abs(eps) < 4 * result.measurement_frame.std), eps / result.measurement_frame.std
    assert np.all(result.measurement_frame.std < [1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3])
    # the robot: every identifiable parameter within 4σ of the truth, the held ones at nominal = truth
    layout = Layout()
    est, true, nominal = geometry_vector(result.robot, layout), geometry_vector(truth, layout), geometry_vector(TABLE_1, layout)
    idx = layout.indices(geometry)
    std = result.std[:layout.size]
    assert np.all(np.abs(est[idx] - true[idx]) < 4 * std[idx])
    held = layout.indices([n for n in layout.names if n not in geometry])
    np.testing.assert_array_equal(est[held], nominal[held])


def test_a_robot_whose_base_frame_differs_from_the_drawing_comes_out_in_the_drawings_frame():
    """The truth's A1, A2, A6 are off too: the calibrated robot is the truth moved into the frame
    the nominal file defines (Table 1: A1 at the origin, A2 on x, A6 in the xy plane), and the
    estimated frame is the tracker's seen from that frame."""
    spec = MethodSpec("position")
    base_identifiable = identify_method(TABLE_1, spec).identifiable       # includes xA1 yA1 zA1 yA2 zA2 zA6
    result, truth = calibrated_in_tracker(spec, 12, base_identifiable, TRACKER, n_configs=150)
    assert result.converged, result.message
    R0, _ = base_frame(truth.base)
    A1 = truth.base[0]
    drawing_T_truth = (R0.T, -R0.T @ A1)                 # the truth's F_0 is the drawing's base frame
    expected_base = (truth.base - A1) @ R0
    np.testing.assert_allclose(expected_base[[0, 0, 0, 1, 1, 5], [0, 1, 2, 1, 2, 2]], 0.0, atol=ROUNDING)
    layout = Layout()
    expected = geometry_vector(replace(truth, base=expected_base), layout)
    free = np.flatnonzero(result.identifiable[:layout.size])
    z = (geometry_vector(result.robot, layout) - expected)[free] / result.std[free]
    assert np.abs(z).max() < 4, dict(zip(np.array(layout.names)[free], np.round(z, 2)))
    R_true = TRACKER.instrument_R_base @ drawing_T_truth[0].T            # instrument_T_truth · truth_T_drawing
    t_true = TRACKER.instrument_t_base - R_true @ drawing_T_truth[1]
    eps = body_error(result.measurement_frame, R_true, t_true)
    assert np.all(np.abs(eps) < 4 * result.measurement_frame.std), eps / result.measurement_frame.std


def test_a_pose_campaign_with_a_target_frame_recovers_both_frames():
    spec = MethodSpec("pose")
    ident = identify_method(TABLE_1, spec, frame=True)
    geometry = [n for n in ident.identifiable if n in Layout().names]
    frames = Frames(TRACKER.instrument_R_base, TRACKER.instrument_t_base, *TARGET)
    result, truth = calibrated_in_tracker(spec, 13, geometry, frames)
    assert result.converged, result.message
    for estimated, (R, t) in ((result.measurement_frame, (frames.instrument_R_base, frames.instrument_t_base)),
                              (result.target_frame, TARGET)):
        eps = body_error(estimated, R, t)
        assert np.all(np.abs(eps) < 4 * estimated.std), eps / estimated.std
    layout = Layout()
    idx = layout.indices(geometry)
    z = (geometry_vector(result.robot, layout) - geometry_vector(truth, layout))[idx] / result.std[idx]
    assert np.abs(z).max() < 4
    held = [n for n in layout.names if n not in geometry]
    assert set(held) == set(BASE_FRAME_NAMES) | {"xB1", "yB1", "zB1", "yB2", "zB2", "zB6"}
    np.testing.assert_array_equal(geometry_vector(result.robot, layout)[layout.indices(held)],
                                  geometry_vector(TABLE_1, layout)[layout.indices(held)])


def test_the_registration_of_a_collinear_campaign_is_refused():
    spec = MethodSpec("position")
    R, t = sample_poses(TABLE_1, 1, np.random.default_rng(0))
    line = t + np.outer(np.linspace(-0.05, 0.05, 60), [1.0, 0.0, 0.0])
    campaign = measure(TABLE_1, spec, np.repeat(R, 60, axis=0), line, frames=TRACKER)
    with pytest.raises(GcalInputError, match="one line"):
        registration(TABLE_1, campaign)
    with pytest.raises(GcalInputError, match="one line"):
        calibrate(Problem(TABLE_1, campaign, frame_layout(spec)), method="position")


def test_the_frames_sigma_is_honest_over_40_campaigns():
    """Mean of z² = (error/σ)² over the six frame components of 40 calibrations: 1 if σ is right."""
    spec = MethodSpec("position")
    ident = identify_method(TABLE_1, spec, frame=True)
    geometry = [n for n in ident.identifiable if n in Layout().names]
    z = []
    for trial in range(40):
        result, _ = calibrated_in_tracker(spec, 1000 + trial, geometry, TRACKER)
        eps = body_error(result.measurement_frame, TRACKER.instrument_R_base, TRACKER.instrument_t_base)
        z.append(eps / result.measurement_frame.std)
    mean_z2 = float(np.mean(np.square(z)))
    assert 0.75 < mean_z2 < 1.3, mean_z2


def test_a_few_target_poses_with_many_target_positions_in_a_tracker_frame():
    """Mixed rows: the positions are of the same target as the poses (its origin)."""
    rng = np.random.default_rng(14)
    absorbed = set(BASE_FRAME_NAMES) | {"xB1", "yB1", "zB1", "yB2", "zB2", "zB6"}
    layout = Layout()
    truth = perturb_robot(TABLE_1, layout, [n for n in layout.names if n not in absorbed], rng)
    frames = Frames(TRACKER.instrument_R_base, TRACKER.instrument_t_base, *TARGET)
    R, t = sample_poses(truth, 105, rng)
    campaign = Campaign.concatenate([measure(truth, MethodSpec("pose"), R[:5], t[:5], rng, Noise(), frames=frames),
                                     measure(truth, MethodSpec("position"), R[5:], t[5:], rng, Noise(),
                                             frames=frames)])
    result = calibrate(Problem(TABLE_1, campaign, Layout(frame=True, target=True)), method="pose+position")
    assert result.converged and result.rank == 42
    assert set(result.identifiability.non_identifiable) == absorbed
    for estimated, (R_true, t_true) in ((result.measurement_frame, (frames.instrument_R_base,
                                                                   frames.instrument_t_base)),
                                        (result.target_frame, TARGET)):
        eps = body_error(estimated, R_true, t_true)
        assert np.all(np.abs(eps) < 4 * estimated.std), eps / estimated.std
    free = np.flatnonzero(result.identifiable[:42])
    z = (geometry_vector(result.robot, layout) - geometry_vector(truth, layout))[free] / result.std[free]
    assert np.abs(z).max() < 4


def test_the_frames_are_method_parameters_in_storage_and_priority_order():
    layout = Layout(measured=("gamma",), frame=True, target=True)
    assert layout.names[42:] == ("gamma", "frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y", "frame_z",
                                 "target_rx", "target_ry", "target_rz", "target_x", "target_y", "target_z")
    assert layout.priority_order()[6:19] == layout.names[42:]
    assert layout.names[layout.frame_slice][0] == "frame_rx" and layout.names[layout.target_slice][-1] == "target_z"
    assert np.all(geometry_vector(TABLE_1, layout)[43:] == 0)            # the charts start at their origin
    with pytest.raises(GcalInputError, match="target frame"):
        Layout(target=True)
