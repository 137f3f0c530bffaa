"""Full pose factor, §4.1: error [Log(R_mᵀ·R_k), t_k − t_m]."""
import gtsam
import numpy as np
import pytest

from factors.pose import make_pose_factor, predict_pose_error, residual_pose
from gcal import keys
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, unit_noise, values_from)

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
        np.testing.assert_allclose(e[k], e_k[0], rtol=0, atol=1e-15)
        np.testing.assert_allclose(H_pose[k], H_k[0], rtol=0, atol=1e-15)
