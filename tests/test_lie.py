"""SO(3) helpers against GTSAM's Rot3 and numerical derivatives."""
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from gcal.model.lie import (expmap, logmap, matrix_to_quaternion, normalize, quaternion_to_matrix, right_jacobian_inverse,
                      rot_x, rot_y, skew)
from tests.tolerances import ROUNDING

# Rotation angles across the small-angle branches (1e-10, 1e-6, 1e-5) up to near π.
ANGLES = (0.0, 1e-12, 1e-7, 3e-6, 2e-5, 0.1, 1.0, 2.5, 3.1)


def rotation_vector(rng, angle):
    axis = rng.normal(size=3)
    return angle * axis / np.linalg.norm(axis)


@pytest.mark.parametrize("angle", ANGLES)
def test_expmap_matches_gtsam(angle):
    w = rotation_vector(np.random.default_rng(0), angle)
    np.testing.assert_allclose(expmap(w), gtsam.Rot3.Expmap(w).matrix(), rtol=0, atol=ROUNDING)


@pytest.mark.parametrize("angle", ANGLES)
def test_logmap_inverts_expmap(angle):
    w = rotation_vector(np.random.default_rng(1), angle)
    np.testing.assert_allclose(logmap(expmap(w)), w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(logmap(gtsam.Rot3.Expmap(w).matrix()), gtsam.Rot3.Logmap(gtsam.Rot3.Expmap(w)),
                               rtol=0, atol=1e-12)


def test_expmap_and_logmap_keep_batch_shape():
    rng = np.random.default_rng(2)
    w = rng.uniform(-1.5, 1.5, size=(4, 5, 3))
    R = expmap(w)
    assert R.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(logmap(R), w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("angle", ANGLES)
def test_right_jacobian_inverse_is_derivative_of_log_exp(angle):
    w = rotation_vector(np.random.default_rng(3), angle)

    def log_of_exp_w_exp(d):
        return gtsam.Rot3.Logmap(gtsam.Rot3.Expmap(w) * gtsam.Rot3.Expmap(d))

    numerical = numericalDerivative11(log_of_exp_w_exp, np.zeros(3), 1e-6)
    np.testing.assert_allclose(right_jacobian_inverse(w), numerical, rtol=0, atol=1e-8)


def test_normalize_jacobian_matches_numerical():
    rng = np.random.default_rng(4)
    for v in rng.normal(size=(5, 3)) * rng.uniform(0.1, 3.0, size=(5, 1)):
        n, J = normalize(v)
        np.testing.assert_allclose(n, v / np.linalg.norm(v), rtol=0, atol=ROUNDING)
        numerical = numericalDerivative11(lambda x: x / np.linalg.norm(x), v, 1e-6)
        np.testing.assert_allclose(J, numerical, rtol=0, atol=1e-8)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(5)
    w, x = rng.normal(size=(2, 4, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew(w), x), np.cross(w, x), rtol=0, atol=ROUNDING)


@pytest.mark.parametrize("angle", (-2.0, -0.3, 0.0, 1.2))
def test_rot_x_and_rot_y_match_gtsam(angle):
    np.testing.assert_allclose(rot_x(angle), gtsam.Rot3.Rx(angle).matrix(), rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(rot_y(angle), gtsam.Rot3.Ry(angle).matrix(), rtol=0, atol=ROUNDING)


def test_matrix_to_quaternion_inverts_quaternion_to_matrix_with_w_nonnegative():
    rng = np.random.default_rng(11)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:4] = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-1, 0, 0, 0]]     # rotations by π, and −identity
    back = matrix_to_quaternion(quaternion_to_matrix(q))
    assert np.all(back[:, 0] >= 0) and np.allclose(np.linalg.norm(back, axis=1), 1.0)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)   # q or −q: one rotation
    for R, b in zip(quaternion_to_matrix(q[4:10]), back[4:10]):
        g = gtsam.Rot3(R).toQuaternion()
        np.testing.assert_allclose(np.sign(g.w() or 1.0) * np.array([g.w(), g.x(), g.y(), g.z()]), b, atol=1e-12)
