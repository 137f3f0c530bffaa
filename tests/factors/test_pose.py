"""Full pose factor, §4.1: error [Log(R_mᵀ·R_k), t_k − t_m], in the base frame and in an instrument's frame."""
import gtsam
import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.factors.pose import (make_pose_factor, make_pose_in_frame_factor, predict_instrument_pose_error,
                          predict_pose_error, residual_pose, residual_pose_in_frame)
from gcal.factors import keys
from gcal.model.lie import Frames
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, unit_noise, values_from)
from tests.tolerances import ROUNDING

X = keys.pose(0)


def configuration(seed, rotation_error):
    """A pose near home and a measurement off by ``rotation_error`` rad about a random axis."""
    rng = np.random.default_rng(seed)
    pose = near_home_pose(rng)
    axis = rng.normal(size=3)
    offset = gtsam.Pose3(gtsam.Rot3.Expmap(rotation_error * axis / np.linalg.norm(axis)),
                         rng.normal(scale=0.01, size=3))
    return pose, pose.compose(offset)


CONFIGURATIONS = {
    **{f"seed{seed}": configuration(seed, 0.05) for seed in range(4)},
    "exact": configuration(4, 0.0),            # Log at the identity
    "tiny": configuration(5, 1e-7),            # small-angle branches of Log and Jr⁻¹
    "near-pi": configuration(6, 3.0),          # Jr⁻¹ far from the identity
}


def factor_and_values(pose, measured):
    return make_pose_factor(X, measured, unit_noise(6)), {X: pose}


@pytest.mark.parametrize("pose, measured", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_jacobians_match_numerical(pose, measured):
    assert_jacobians_match_numerical(*factor_and_values(pose, measured))


@pytest.mark.parametrize("pose, measured", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_error_with_and_without_jacobians_agree(pose, measured):
    assert_linearization_consistent(*factor_and_values(pose, measured))
    args = (pose.rotation().matrix()[None], pose.translation()[None],
            measured.rotation().matrix()[None], measured.translation()[None])
    np.testing.assert_array_equal(predict_pose_error(*args), predict_pose_error(*args, H=[]))


@pytest.mark.parametrize("pose, measured", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_error_is_rotation_log_then_translation(pose, measured):
    factor, assignment = factor_and_values(pose, measured)
    expected = np.concatenate([gtsam.Rot3.Logmap(measured.rotation().between(pose.rotation())),
                               pose.translation() - measured.translation()])
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), expected, rtol=0, atol=1e-12)


def test_residual_is_vectorised_over_configurations():
    poses, measured = zip(*CONFIGURATIONS.values())
    def arrays(ps):
        return np.stack([p.rotation().matrix() for p in ps]), np.stack([p.translation() for p in ps])
    e, H_pose = residual_pose(*arrays(poses), *arrays(measured))
    n = len(poses)
    assert (e.shape, H_pose.shape) == ((n, 6), (n, 6, 6))
    for k in range(n):
        e_k, H_k = residual_pose(*arrays(poses[k:k + 1]), *arrays(measured[k:k + 1]))
        np.testing.assert_allclose(e[k], e_k[0], rtol=0, atol=ROUNDING)
        np.testing.assert_allclose(H_pose[k], H_k[0], rtol=0, atol=ROUNDING)


# --- a target frame measured in an instrument frame -------------------------------------------------

FRAME_LAYOUT = Layout(frame=True, target=True)
G = keys.GEOMETRY


def frame_configuration(seed, chart_scale=0.05, rotation_error=0.05):
    """``(pose, geometry, origin, measured)``: instrument 2 m and ~30° away, target a few cm off ``F_E``."""
    rng = np.random.default_rng(200 + seed)
    pose = near_home_pose(rng)
    g = perturbed_geometry(rng, FRAME_LAYOUT)
    g[FRAME_LAYOUT.frame_slice] = rng.normal(scale=chart_scale, size=6)
    g[FRAME_LAYOUT.target_slice] = rng.normal(scale=chart_scale, size=6)
    R_I = gtsam.Rot3.Rz(np.radians(30)).compose(gtsam.Rot3.Expmap(rng.normal(scale=0.3, size=3)))
    R_T = gtsam.Rot3.Expmap(rng.normal(scale=0.5, size=3))
    origin = Frames(R_I.matrix(), np.array([2.0, 0.4, -0.3]), R_T.matrix(), rng.normal(scale=0.05, size=3))
    axis = rng.normal(size=3)
    measured = predicted_target_pose(pose, g, origin).compose(
        gtsam.Pose3(gtsam.Rot3.Expmap(rotation_error * axis / np.linalg.norm(axis)), rng.normal(scale=0.01, size=3)))
    return pose, g, origin, measured


def predicted_target_pose(pose, g, origin):
    """``instrument_T_base · T_k · ee_T_target`` composed with GTSAM's ``Pose3``, each chart ``T0·(Exp(ω), v)``."""
    def at(R0, t0, delta):
        return gtsam.Pose3(gtsam.Rot3(R0), t0).compose(gtsam.Pose3(gtsam.Rot3.Expmap(delta[:3]), delta[3:]))
    instrument = at(origin.instrument_R_base, origin.instrument_t_base, g[FRAME_LAYOUT.frame_slice])
    target = at(origin.ee_R_target, origin.ee_t_target, g[FRAME_LAYOUT.target_slice])
    return instrument.compose(pose).compose(target)


FRAME_CONFIGURATIONS = {
    **{f"seed{seed}": frame_configuration(seed) for seed in range(4)},
    "chart-at-origin": frame_configuration(4, chart_scale=0.0),
    "large-chart": frame_configuration(5, chart_scale=1.0),
    "exact": frame_configuration(6, rotation_error=0.0),
    "near-pi": frame_configuration(7, rotation_error=3.0),
}


def frame_factor_and_values(pose, g, origin, measured):
    return make_pose_in_frame_factor(X, G, measured, FRAME_LAYOUT, origin, unit_noise(6)), {X: pose, G: g}


@pytest.mark.parametrize("pose, g, origin, measured", FRAME_CONFIGURATIONS.values(), ids=FRAME_CONFIGURATIONS.keys())
def test_in_frame_jacobians_match_numerical(pose, g, origin, measured):
    assert_jacobians_match_numerical(*frame_factor_and_values(pose, g, origin, measured))


@pytest.mark.parametrize("pose, g, origin, measured", FRAME_CONFIGURATIONS.values(), ids=FRAME_CONFIGURATIONS.keys())
def test_in_frame_error_with_and_without_jacobians_agree(pose, g, origin, measured):
    assert_linearization_consistent(*frame_factor_and_values(pose, g, origin, measured))
    args = (origin.instrument_R_base, origin.instrument_t_base, pose.rotation().matrix()[None],
            pose.translation()[None], origin.ee_R_target, origin.ee_t_target,
            measured.rotation().matrix()[None], measured.translation()[None])
    np.testing.assert_array_equal(predict_instrument_pose_error(*args), predict_instrument_pose_error(*args, H=[]))


@pytest.mark.parametrize("pose, g, origin, measured", FRAME_CONFIGURATIONS.values(), ids=FRAME_CONFIGURATIONS.keys())
def test_in_frame_error_is_that_of_the_target_pose_seen_from_the_instrument(pose, g, origin, measured):
    factor, assignment = frame_factor_and_values(pose, g, origin, measured)
    M = predicted_target_pose(pose, g, origin)
    expected = np.concatenate([gtsam.Rot3.Logmap(measured.rotation().between(M.rotation())),
                               M.translation() - measured.translation()])
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), expected, rtol=0, atol=1e-12)


def test_in_frame_residual_is_vectorised_and_identity_frames_give_the_base_frame_factor():
    poses, measured = zip(*list(CONFIGURATIONS.values())[:4])

    def arrays(ps):
        return np.stack([p.rotation().matrix() for p in ps]), np.stack([p.translation() for p in ps])
    g = geometry_vector(TABLE_1, FRAME_LAYOUT)                      # both charts at 0 around the identity
    e, H_pose, H_geom = residual_pose_in_frame(*arrays(poses), g, FRAME_LAYOUT, None, *arrays(measured))
    e0, H0 = residual_pose(*arrays(poses), *arrays(measured))
    np.testing.assert_allclose(e, e0, rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(H_pose, H0, rtol=0, atol=ROUNDING)
    assert H_geom.shape == (4, 6, FRAME_LAYOUT.size) and np.all(H_geom[..., :42] == 0)
    for k in range(4):
        e_k, _, Hg_k = residual_pose_in_frame(*arrays(poses[k:k + 1]), g, FRAME_LAYOUT, None,
                                              *arrays(measured[k:k + 1]))
        np.testing.assert_allclose(e[k], e_k[0], rtol=0, atol=ROUNDING)
        np.testing.assert_allclose(H_geom[k], Hg_k[0], rtol=0, atol=ROUNDING)
