"""Leg-length factor (eq. 1) and its geometry rows (eq. 8)."""
import gtsam
import numpy as np
import pytest

from gcal.factors import keys
from gcal.factors.leg_length import make_leg_length_factor, predict_leg_readings, residual_leg_readings
from gcal.model.kinematics import home_pose, leg_jacobian
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, unit_noise, values_from)
from tests.tolerances import ROUNDING

# Method columns are present so the test sees that the leg equations leave them at zero.
LAYOUT = Layout(measured=("gamma", "t1off2"))
X, G = keys.pose(0), keys.GEOMETRY


def random_configuration(seed):
    rng = np.random.default_rng(seed)
    return near_home_pose(rng), perturbed_geometry(rng, LAYOUT), 0.18 + rng.normal(scale=0.01, size=6)


def near_singular_configuration():
    """Platform turned ~90° about its z axis at the home position: a singularity of Table 1."""
    rng = np.random.default_rng(100)
    R, t = home_pose(TABLE_1)
    pose = gtsam.Pose3(gtsam.Rot3(R) * gtsam.Rot3.Rz(np.pi / 2 - 1e-3), t)
    return pose, perturbed_geometry(rng, LAYOUT, scale=1e-5), 0.18 + rng.normal(scale=0.01, size=6)


CONFIGURATIONS = [random_configuration(seed) for seed in range(5)] + [near_singular_configuration()]
IDS = [f"seed{seed}" for seed in range(5)] + ["near-singular"]


def columns(letter, i):
    """Storage indices of A_i (``letter="A"``) or B_i, found by parameter name."""
    return LAYOUT.indices([f"{c}{letter}{i}" for c in "xyz"])


def factor_and_values(pose, g, q):
    return make_leg_length_factor(X, G, q, LAYOUT, unit_noise(6)), {X: pose, G: g}


def test_near_singular_configuration_has_ill_conditioned_leg_jacobian():
    pose, g, _ = near_singular_configuration()
    robot = TABLE_1.with_vector(LAYOUT, g)
    J = leg_jacobian(pose.rotation().matrix()[None], pose.translation()[None], robot)[0]
    assert np.linalg.cond(J) > 1e4


@pytest.mark.parametrize("pose, g, q", CONFIGURATIONS, ids=IDS)
def test_jacobians_match_numerical(pose, g, q):
    assert_jacobians_match_numerical(*factor_and_values(pose, g, q))


@pytest.mark.parametrize("pose, g, q", CONFIGURATIONS, ids=IDS)
def test_error_with_and_without_jacobians_agree(pose, g, q):
    assert_linearization_consistent(*factor_and_values(pose, g, q))
    R, t = pose.rotation().matrix()[None], pose.translation()[None]
    base, platform, offsets = g[:18].reshape(6, 3), g[18:36].reshape(6, 3), g[36:42]
    np.testing.assert_array_equal(predict_leg_readings(R, t, base, platform, offsets),
                                  predict_leg_readings(R, t, base, platform, offsets, H=[]))


@pytest.mark.parametrize("pose, g, q", CONFIGURATIONS, ids=IDS)
def test_error_is_eq_1(pose, g, q):
    factor, assignment = factor_and_values(pose, g, q)
    expected = [np.linalg.norm(g[columns("A", i)] - pose.transformFrom(g[columns("B", i)]))
                - g[LAYOUT.index(f"qoff{i}")] - q[i - 1] for i in range(1, 7)]
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), expected, rtol=0, atol=ROUNDING)


def paper_eq8(pose, g):
    """Eq. 8, row i = (1/L_i)[(A_i − R·B_i − P)ᵀ, −(A_i − R·B_i − P)ᵀ·R, −L_i], zero elsewhere."""
    R, P = pose.rotation().matrix(), pose.translation()
    W = np.zeros((6, LAYOUT.size))
    for i in range(1, 7):
        v = g[columns("A", i)] - R @ g[columns("B", i)] - P
        L = np.linalg.norm(v)
        W[i - 1, columns("A", i)] = v / L
        W[i - 1, columns("B", i)] = -v @ R / L
        W[i - 1, LAYOUT.index(f"qoff{i}")] = -1.0
    return W


@pytest.mark.parametrize("pose, g, q", CONFIGURATIONS, ids=IDS)
def test_geometry_jacobian_is_eq_8(pose, g, q):
    factor, assignment = factor_and_values(pose, g, q)
    A, _ = factor.linearize(values_from(assignment)).jacobian()
    np.testing.assert_allclose(A[:, 6:], paper_eq8(pose, g), rtol=0, atol=ROUNDING)


def test_residual_is_vectorised_over_configurations():
    poses, geometries, q = zip(*CONFIGURATIONS[:4])
    g = geometries[0]                          # one geometry for the whole batch
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    e, H_pose, H_geom = residual_leg_readings(R, t, g, LAYOUT, np.stack(q))
    assert (e.shape, H_pose.shape, H_geom.shape) == ((4, 6), (4, 6, 6), (4, 6, LAYOUT.size))
    for k in range(4):
        single = residual_leg_readings(R[k:k + 1], t[k:k + 1], g, LAYOUT, q[k][None])
        for batched, alone in zip((e, H_pose, H_geom), single):
            np.testing.assert_allclose(batched[k], alone[0], rtol=0, atol=ROUNDING)
