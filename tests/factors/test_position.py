"""Platform position factor, §4.2 eq. 10."""
import numpy as np
import pytest

from factors.position import make_position_factor, predict_position, residual_position
from gcal import keys
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, unit_noise, values_from)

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
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), origin - measured, rtol=0, atol=1e-15)


def test_residual_is_vectorised_over_configurations():
    poses, measured = zip(*CONFIGURATIONS[:4])
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    e, H_pose = residual_position(R, t, np.stack(measured))
    assert (e.shape, H_pose.shape) == ((4, 3), (4, 3, 6))
    for k in range(4):
        e_k, H_k = residual_position(R[k:k + 1], t[k:k + 1], measured[k][None])
        np.testing.assert_array_equal(e[k], e_k[0])
        np.testing.assert_array_equal(H_pose[k], H_k[0])
