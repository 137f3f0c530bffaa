"""Platform position factor, §4.2 eq. 10, in the base frame and in an instrument's frame."""
import gtsam
import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.factors.position import (make_position_factor, make_position_in_frame_factor, predict_instrument_position,
                              predict_position, residual_position, residual_position_in_frame)
from gcal.factors import keys
from gcal.model.lie import Frames
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, unit_noise, values_from)
from tests.tolerances import ROUNDING

X = keys.pose(0)


def random_configuration(seed, angle=0.2):
    rng = np.random.default_rng(seed)
    pose = near_home_pose(rng, angle=angle)
    return pose, pose.translation() + rng.normal(scale=0.01, size=3)


# The position block is R itself, so a strongly turned platform is included too.
CONFIGURATIONS = [random_configuration(seed) for seed in range(5)] + [random_configuration(5, angle=1.5)]


def factor_and_values(pose, measured):
    return make_position_factor(X, measured, unit_noise(3)), {X: pose}


@pytest.mark.parametrize("pose, measured", CONFIGURATIONS)
def test_jacobians_match_numerical(pose, measured):
    assert_jacobians_match_numerical(*factor_and_values(pose, measured))


@pytest.mark.parametrize("pose, measured", CONFIGURATIONS)
def test_error_with_and_without_jacobians_agree(pose, measured):
    assert_linearization_consistent(*factor_and_values(pose, measured))
    R, t = pose.rotation().matrix()[None], pose.translation()[None]
    np.testing.assert_array_equal(predict_position(R, t), predict_position(R, t, H=[]))


@pytest.mark.parametrize("pose, measured", CONFIGURATIONS)
def test_error_is_position_of_ee_origin_minus_measured(pose, measured):
    factor, assignment = factor_and_values(pose, measured)
    origin = pose.transformFrom(np.zeros(3))
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), origin - measured, rtol=0, atol=ROUNDING)


def test_residual_is_vectorised_over_configurations():
    poses, measured = zip(*CONFIGURATIONS[:4])
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    e, H_pose = residual_position(R, t, np.stack(measured))
    assert (e.shape, H_pose.shape) == ((4, 3), (4, 3, 6))
    for k in range(4):
        e_k, H_k = residual_position(R[k:k + 1], t[k:k + 1], measured[k][None])
        np.testing.assert_allclose(e[k], e_k[0], rtol=0, atol=ROUNDING)
        np.testing.assert_allclose(H_pose[k], H_k[0], rtol=0, atol=ROUNDING)


# --- measured in an instrument frame ---------------------------------------------------------------

FRAME_LAYOUT = Layout(frame=True)
TARGET_LAYOUT = Layout(frame=True, target=True)   # a campaign whose full poses estimate a target frame
G = keys.GEOMETRY


def origins(rng):
    """Chart origins: the instrument 2 m and ~30° away from the base frame, a target a few cm off F_E."""
    R = gtsam.Rot3.Rz(np.radians(30)).compose(gtsam.Rot3.Expmap(rng.normal(scale=0.3, size=3)))
    return Frames(R.matrix(), np.array([2.0, -0.5, 0.3]) + rng.normal(scale=0.1, size=3),
                  gtsam.Rot3.Expmap(rng.normal(scale=0.5, size=3)).matrix(), rng.normal(scale=0.05, size=3))


def frame_configuration(seed, layout, chart_scale=0.05):
    """``(layout, pose, geometry, origin, measured)`` with charts away from 0 (their Jacobian is not the identity)."""
    rng = np.random.default_rng(100 + seed)
    pose = near_home_pose(rng)
    g = perturbed_geometry(rng, layout)
    g[42:] = rng.normal(scale=chart_scale, size=layout.size - 42)
    return layout, pose, g, origins(rng), rng.normal(scale=1.0, size=3)


FRAME_CONFIGURATIONS = ([frame_configuration(seed, FRAME_LAYOUT) for seed in range(3)]
                        + [frame_configuration(seed, TARGET_LAYOUT) for seed in range(3, 6)]
                        + [frame_configuration(6, TARGET_LAYOUT, chart_scale=0.0),
                           frame_configuration(7, TARGET_LAYOUT, chart_scale=1.0)])
FRAME_IDS = ["frame0", "frame1", "frame2", "target3", "target4", "target5", "chart-at-origin", "large-chart"]
frame_cases = pytest.mark.parametrize("layout, pose, g, origin, measured", FRAME_CONFIGURATIONS, ids=FRAME_IDS)


def frame_factor_and_values(layout, pose, g, origin, measured):
    return (make_position_in_frame_factor(X, G, measured, layout, origin, unit_noise(3)), {X: pose, G: g})


@frame_cases
def test_in_frame_jacobians_match_numerical(layout, pose, g, origin, measured):
    assert_jacobians_match_numerical(*frame_factor_and_values(layout, pose, g, origin, measured))


@frame_cases
def test_in_frame_error_with_and_without_jacobians_agree(layout, pose, g, origin, measured):
    assert_linearization_consistent(*frame_factor_and_values(layout, pose, g, origin, measured))
    R, t = pose.rotation().matrix()[None], pose.translation()[None]
    args = (origin.instrument_R_base, origin.instrument_t_base, R, t, origin.ee_R_target, origin.ee_t_target)
    np.testing.assert_array_equal(predict_instrument_position(*args), predict_instrument_position(*args, H=[]))


@frame_cases
def test_in_frame_error_is_the_target_origin_seen_from_the_instrument(layout, pose, g, origin, measured):
    factor, assignment = frame_factor_and_values(layout, pose, g, origin, measured)

    def at(R0, t0, delta):    # T0·(Exp(ω), v), composed with GTSAM's own Pose3
        return gtsam.Pose3(gtsam.Rot3(R0), t0).compose(gtsam.Pose3(gtsam.Rot3.Expmap(delta[:3]), delta[3:]))
    instrument = at(origin.instrument_R_base, origin.instrument_t_base, g[layout.frame_slice])
    target = (at(origin.ee_R_target, origin.ee_t_target, g[layout.target_slice]) if layout.target
              else gtsam.Pose3(gtsam.Rot3(origin.ee_R_target), origin.ee_t_target))
    expected = instrument.compose(pose).compose(target).translation() - measured
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), expected, rtol=0, atol=1e-12)


def test_in_frame_geometry_columns_are_only_the_frames():
    layout, pose, g, origin, measured = FRAME_CONFIGURATIONS[3]
    R, t = pose.rotation().matrix()[None], pose.translation()[None]
    _, _, H_geom = residual_position_in_frame(R, t, g, layout, origin, measured[None])
    assert np.all(H_geom[..., :42] == 0) and np.linalg.matrix_rank(H_geom[0]) == 3
    assert np.all(H_geom[..., layout.target_slice][..., :3] == 0)   # the target's rotation does not move its origin


def test_in_frame_residual_is_vectorised_and_the_identity_frame_is_the_base_frame_factor():
    poses = [c[0] for c in CONFIGURATIONS[:4]]
    measured = np.stack([c[1] for c in CONFIGURATIONS[:4]])
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    g = geometry_vector(TABLE_1, FRAME_LAYOUT)                       # chart at 0 around the identity: F_-1 itself
    e, H_pose, H_geom = residual_position_in_frame(R, t, g, FRAME_LAYOUT, None, measured)
    e0, H0 = residual_position(R, t, measured)
    np.testing.assert_allclose(e, e0, rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(H_pose, H0, rtol=0, atol=ROUNDING)
    assert H_geom.shape == (4, 3, FRAME_LAYOUT.size)
    for k in range(4):
        e_k, H_k, Hg_k = residual_position_in_frame(R[k:k + 1], t[k:k + 1], g, FRAME_LAYOUT, None, measured[k][None])
        np.testing.assert_array_equal(e[k], e_k[0])
        np.testing.assert_array_equal(H_geom[k], Hg_k[0])
