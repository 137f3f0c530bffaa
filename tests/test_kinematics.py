"""Inverse and direct kinematics, the base frame F_0 and the home pose."""
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from gcal.errors import GcalInputError
from gcal.kinematics import direct_kinematics, home_pose, leg_jacobian, leg_lengths, readings
from gcal.lie import base_frame
from gcal.robot import TABLE_1
from tests.factors.jacobians import near_home_pose


def pose_arrays(poses):
    return np.stack([p.rotation().matrix() for p in poses]), np.stack([p.translation() for p in poses])


def test_direct_kinematics_inverts_readings():
    rng = np.random.default_rng(0)
    poses = [near_home_pose(rng, angle=0.15, offset=0.05) for _ in range(8)]
    R, t = pose_arrays(poses)
    R_found, t_found, converged = direct_kinematics(readings(R, t, TABLE_1), TABLE_1)
    assert converged.shape == (8,) and converged.all()
    np.testing.assert_allclose(R_found, R, rtol=0, atol=1e-10)
    np.testing.assert_allclose(t_found, t, rtol=0, atol=1e-10)


def test_readings_are_leg_lengths_minus_offsets():
    rng = np.random.default_rng(1)
    pose = near_home_pose(rng)
    R, t = pose_arrays([pose])
    lengths = [np.linalg.norm(TABLE_1.base[i] - pose.transformFrom(TABLE_1.platform[i])) for i in range(6)]
    np.testing.assert_allclose(leg_lengths(R, t, TABLE_1)[0], lengths, rtol=0, atol=1e-15)
    np.testing.assert_allclose(readings(R, t, TABLE_1)[0], np.array(lengths) - TABLE_1.offsets, rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(5))
def test_leg_jacobian_is_derivative_under_right_retraction(seed):
    pose = near_home_pose(np.random.default_rng(seed))

    def lengths_at(xi):
        return leg_lengths(*pose_arrays([pose.retract(xi)]), TABLE_1)[0]

    numerical = numericalDerivative11(lengths_at, np.zeros(6), 1e-6)
    np.testing.assert_allclose(leg_jacobian(*pose_arrays([pose]), TABLE_1)[0], numerical, rtol=0, atol=1e-8)


def random_base(seed):
    return TABLE_1.base + np.random.default_rng(seed).normal(scale=0.05, size=(6, 3))


@pytest.mark.parametrize("seed", range(5))
def test_base_frame_follows_a1_a2_a6(seed):
    base = random_base(seed)
    R0, _ = base_frame(base)
    np.testing.assert_allclose(R0.T @ R0, np.eye(3), rtol=0, atol=1e-15)
    assert np.linalg.det(R0) == pytest.approx(1.0, abs=1e-15)
    a2, a6 = R0.T @ (base[1] - base[0]), R0.T @ (base[5] - base[0])   # in F_0, origin A1
    np.testing.assert_allclose(a2[1:], 0.0, rtol=0, atol=1e-15)
    assert a2[0] > 0
    assert a6[2] == pytest.approx(0.0, abs=1e-15)
    assert a6[1] > 0


@pytest.mark.parametrize("seed", range(5))
def test_base_frame_jacobian_matches_numerical(seed):
    base = random_base(seed)
    R0, D = base_frame(base)
    frame_rows = [0, 1, 5]

    def delta(dA):
        moved = base.copy()
        moved[frame_rows] += dA.reshape(3, 3)
        return gtsam.Rot3.Logmap(gtsam.Rot3(R0.T @ base_frame(moved)[0]))

    assert D.shape == (3, 9)
    np.testing.assert_allclose(D, numericalDerivative11(delta, np.zeros(9), 1e-6), rtol=0, atol=1e-8)


def test_base_frame_ignores_the_other_base_points():
    base = random_base(6)
    moved = base.copy()
    moved[[2, 3, 4]] += 0.1
    np.testing.assert_array_equal(base_frame(moved)[0], base_frame(base)[0])


def test_home_pose_is_level_centred_and_mid_range():
    R, t = home_pose(TABLE_1)
    np.testing.assert_array_equal(R, np.eye(3))
    platform_centroid = t + TABLE_1.platform.mean(axis=0)
    np.testing.assert_allclose(platform_centroid[:2], TABLE_1.base.mean(axis=0)[:2], rtol=0, atol=1e-15)
    assert platform_centroid[2] > TABLE_1.base.mean(axis=0)[2]
    mean_leg = leg_lengths(R[None], t[None], TABLE_1).mean()
    assert mean_leg == pytest.approx(0.5 * sum(TABLE_1.leg_length), abs=1e-9)


def test_home_pose_rejects_legs_too_long_for_their_range():
    short = replace(TABLE_1, leg_length=(0.01, 0.02))     # mid-range below the in-plane distances
    with pytest.raises(GcalInputError, match="paper-table-1"):
        home_pose(short)
