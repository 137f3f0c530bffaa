"""Locked passive joint factors, §4.4: a U-joint's angles or an S-joint's relative rotation shared by a lock set."""
import gtsam
import numpy as np
import pytest

from gcal.factors.locked_joint import (make_locked_sjoint_factor, make_locked_ujoint_factor, predict_sjoint_rotation,
                                  residual_locked_sjoint, residual_locked_ujoint)
from gcal.factors import keys
from gcal.model.parameters import Layout
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, pose_with_ujoint_angles,
                                     spec_base_frame, unit_noise, values_from)
from tests.tolerances import ROUNDING

LAYOUT = Layout()
X, G, L = keys.pose(0), keys.GEOMETRY, keys.lock_set(0)


def spec_leg_rotation(g, theta1, theta2):
    """``R_leg = R_0·Rx(θ1)·Ry(θ2)`` (docs/model.md)."""
    R0 = spec_base_frame(g[:18].reshape(6, 3))
    return R0 @ (gtsam.Rot3.Rx(theta1) * gtsam.Rot3.Ry(theta2)).matrix()


def configuration(seed, leg, theta2_deg=None):
    """A pose near home, or one with leg ``leg`` at θ2 = ``theta2_deg`` (near ±80°: 1/cos θ2 grows)."""
    rng = np.random.default_rng(seed)
    g = perturbed_geometry(rng, LAYOUT)
    if theta2_deg is None:
        return near_home_pose(rng), g, rng
    return pose_with_ujoint_angles(rng, g, leg, theta1=-0.4, theta2=np.radians(theta2_deg)), g, rng


# --- U-joint -------------------------------------------------------------------------------------------------------

def ujoint_case(seed, leg, theta2_deg=None):
    pose, g, rng = configuration(seed, leg, theta2_deg)
    return pose, g, leg, rng.normal(scale=0.1, size=2)


UJOINT = {
    **{f"leg{leg}-seed{seed}": ujoint_case(seed, leg) for seed in range(3) for leg in (3, 2, 6)},
    "leg3-theta2-80deg": ujoint_case(3, 3, 80),
    "leg1-theta2-minus-80deg": ujoint_case(4, 1, -80),
}


def ujoint_factor_and_values(pose, g, leg, set_theta):
    return make_locked_ujoint_factor(X, G, L, leg, LAYOUT, unit_noise(2)), {X: pose, G: g, L: set_theta}


@pytest.mark.parametrize("pose, g, leg, set_theta", UJOINT.values(), ids=UJOINT.keys())
def test_ujoint_jacobians_match_numerical(pose, g, leg, set_theta):
    assert_jacobians_match_numerical(*ujoint_factor_and_values(pose, g, leg, set_theta))


@pytest.mark.parametrize("pose, g, leg, set_theta", UJOINT.values(), ids=UJOINT.keys())
def test_ujoint_error_with_and_without_jacobians_agree(pose, g, leg, set_theta):
    assert_linearization_consistent(*ujoint_factor_and_values(pose, g, leg, set_theta))


@pytest.mark.parametrize("leg", range(1, 7))
def test_ujoint_error_is_angles_minus_shared_angles(leg):
    rng = np.random.default_rng(20 + leg)
    g = perturbed_geometry(rng, LAYOUT)
    theta = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-1.4, 1.4)])
    set_theta = theta + rng.normal(scale=0.1, size=2)
    factor, assignment = ujoint_factor_and_values(pose_with_ujoint_angles(rng, g, leg, *theta), g, leg, set_theta)
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), theta - set_theta, rtol=0, atol=1e-12)


# --- S-joint -------------------------------------------------------------------------------------------------------

def relative_rotation(pose, g, leg):
    """``R_legᵀ·R_k`` of S-joint ``leg`` from the U-joint angles of docs/model.md, written out here."""
    base = g[:18].reshape(6, 3)
    d = pose.transformFrom(g[LAYOUT.indices([f"xB{leg}", f"yB{leg}", f"zB{leg}"])]) - base[leg - 1]
    d0 = spec_base_frame(base).T @ d / np.linalg.norm(d)
    R_leg = spec_leg_rotation(g, np.arctan2(-d0[1], d0[2]), np.arcsin(d0[0]))
    return gtsam.Rot3(R_leg.T @ pose.rotation().matrix())


def sjoint_case(seed, leg, theta2_deg=None, set_offset=0.3):
    """The shared rotation is the true relative rotation turned by ~``set_offset`` rad."""
    pose, g, rng = configuration(seed, leg, theta2_deg)
    axis = rng.normal(size=3)
    turn = gtsam.Rot3.Expmap(set_offset * axis / np.linalg.norm(axis))
    return pose, g, leg, relative_rotation(pose, g, leg) * turn


SJOINT = {
    **{f"leg{leg}-seed{seed}": sjoint_case(seed, leg) for seed in range(3) for leg in (5, 1, 2)},
    "leg5-theta2-80deg": sjoint_case(3, 5, 80),
    "leg6-theta2-minus-80deg": sjoint_case(4, 6, -80),
    "leg4-zero-error": sjoint_case(5, 4, set_offset=0.0),   # Log and Jr⁻¹ at the identity
    "leg4-large-error": sjoint_case(6, 4, set_offset=2.5),
}


def sjoint_factor_and_values(pose, g, leg, set_R):
    return make_locked_sjoint_factor(X, G, L, leg, LAYOUT, unit_noise(3)), {X: pose, G: g, L: set_R}


@pytest.mark.parametrize("pose, g, leg, set_R", SJOINT.values(), ids=SJOINT.keys())
def test_sjoint_jacobians_match_numerical(pose, g, leg, set_R):
    assert_jacobians_match_numerical(*sjoint_factor_and_values(pose, g, leg, set_R))


@pytest.mark.parametrize("pose, g, leg, set_R", SJOINT.values(), ids=SJOINT.keys())
def test_sjoint_error_with_and_without_jacobians_agree(pose, g, leg, set_R):
    assert_linearization_consistent(*sjoint_factor_and_values(pose, g, leg, set_R))
    base = g[:18].reshape(6, 3)
    args = (pose.rotation().matrix()[None], pose.translation()[None], base[leg - 1],
            g[LAYOUT.indices([f"xB{leg}", f"yB{leg}", f"zB{leg}"])], spec_base_frame(base))
    np.testing.assert_array_equal(predict_sjoint_rotation(*args), predict_sjoint_rotation(*args, H=[]))


@pytest.mark.parametrize("leg", range(1, 7))
def test_sjoint_error_is_log_of_set_rotation_to_relative_rotation(leg):
    rng = np.random.default_rng(30 + leg)
    g = perturbed_geometry(rng, LAYOUT)
    theta = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-1.4, 1.4)])
    pose = pose_with_ujoint_angles(rng, g, leg, *theta)
    relative = spec_leg_rotation(g, *theta).T @ pose.rotation().matrix()
    phi = rng.normal(scale=0.3, size=3)
    set_R = gtsam.Rot3(relative) * gtsam.Rot3.Expmap(phi)       # Log(set_Rᵀ·R_rel) = −φ
    factor, assignment = sjoint_factor_and_values(pose, g, leg, set_R)
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), -phi, rtol=0, atol=1e-12)


# --- both ----------------------------------------------------------------------------------------------------------

def test_residuals_are_vectorised_over_configurations():
    cases = list(SJOINT.values())[:3]          # leg 5, three seeds
    poses, g, leg = [c[0] for c in cases], cases[0][1], cases[0][2]
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    set_theta = np.random.default_rng(40).normal(scale=0.1, size=(3, 2))
    set_R = np.stack([c[3].matrix() for c in cases])
    for residual, shared, m in ((residual_locked_ujoint, set_theta, 2), (residual_locked_sjoint, set_R, 3)):
        batch = residual(R, t, g, LAYOUT, leg, shared)
        expected_shapes = [(3, m), (3, m, 6), (3, m, LAYOUT.size), (3, m, m)]
        assert [a.shape for a in batch] == expected_shapes, residual.__name__
        for k in range(3):
            single = residual(R[k:k + 1], t[k:k + 1], g, LAYOUT, leg, shared[k:k + 1])
            for batched, alone in zip(batch, single):
                np.testing.assert_allclose(batched[k], alone[0], rtol=0, atol=ROUNDING)
