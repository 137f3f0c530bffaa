"""Two-inclinometer factor, §4.3: α_j = asin(z_-1 · R_k·u_j)."""
import gtsam
import numpy as np
import pytest

from gcal.factors import keys
from gcal.factors.inclinometers import make_inclinometer_factor, predict_inclinations, residual_inclinations
from gcal.model.parameters import Layout
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, unit_noise, values_from)
from tests.tolerances import ROUNDING

LAYOUT = Layout(measured=("gamma",))
X, G = keys.pose(0), keys.GEOMETRY
GAMMA_NOMINAL = np.pi / 2


def configuration(seed, tilt=None):
    """A pose near home, optionally tilted by ``tilt`` (a ``Rot3``) first."""
    rng = np.random.default_rng(seed)
    pose = near_home_pose(rng, angle=0.02 if tilt else 0.2)
    if tilt:
        pose = gtsam.Pose3(tilt * pose.rotation(), pose.translation())
    return pose, perturbed_geometry(rng, LAYOUT), rng.normal(scale=0.1, size=2)


CONFIGURATIONS = {
    **{f"seed{seed}": configuration(seed) for seed in range(5)},
    "alpha1-near-80deg": configuration(5, gtsam.Rot3.Ry(np.radians(-80))),   # x_E tilted up by 80°
    "alpha1-near-minus-80deg": configuration(6, gtsam.Rot3.Ry(np.radians(80))),
    "alpha2-near-80deg": configuration(7, gtsam.Rot3.Rx(np.radians(80))),    # y_E tilted up by 80°
}


def factor_and_values(pose, g, alpha, layout=LAYOUT):
    return make_inclinometer_factor(X, G, alpha, layout, GAMMA_NOMINAL, unit_noise(2)), {X: pose, G: g}


def spec_angles(pose, gamma):
    R = pose.rotation().matrix()
    u = [np.array([1.0, 0.0, 0.0]), np.array([np.cos(gamma), np.sin(gamma), 0.0])]
    return np.array([np.arcsin(np.array([0.0, 0.0, 1.0]) @ R @ u_j) for u_j in u])


def test_tilted_configurations_reach_80_degrees():
    for name in ("alpha1-near-80deg", "alpha1-near-minus-80deg", "alpha2-near-80deg"):
        pose, g, _ = CONFIGURATIONS[name]
        assert np.degrees(np.abs(spec_angles(pose, g[LAYOUT.index("gamma")])).max()) > 75, name


@pytest.mark.parametrize("pose, g, alpha", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_jacobians_match_numerical(pose, g, alpha):
    assert_jacobians_match_numerical(*factor_and_values(pose, g, alpha))


@pytest.mark.parametrize("pose, g, alpha", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_error_with_and_without_jacobians_agree(pose, g, alpha):
    assert_linearization_consistent(*factor_and_values(pose, g, alpha))
    R, gamma = pose.rotation().matrix()[None], g[LAYOUT.index("gamma")]
    np.testing.assert_array_equal(predict_inclinations(R, gamma), predict_inclinations(R, gamma, H=[]))


@pytest.mark.parametrize("pose, g, alpha", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_error_uses_gamma_of_the_geometry(pose, g, alpha):
    factor, assignment = factor_and_values(pose, g, alpha)
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)),
                               spec_angles(pose, g[LAYOUT.index("gamma")]) - alpha, rtol=0, atol=ROUNDING)


def test_without_gamma_parameter_the_nominal_is_used_and_geometry_has_no_effect():
    pose, g, alpha = CONFIGURATIONS["seed0"]
    layout = Layout()
    factor, assignment = factor_and_values(pose, g[:layout.size], alpha, layout)
    values = values_from(assignment)
    np.testing.assert_allclose(factor.unwhitenedError(values), spec_angles(pose, GAMMA_NOMINAL) - alpha,
                               rtol=0, atol=ROUNDING)
    A, _ = factor.linearize(values).jacobian()
    np.testing.assert_array_equal(A[:, 6:], 0.0)
    assert_jacobians_match_numerical(factor, assignment)


def test_residual_is_vectorised_over_configurations():
    poses, geometries, alpha = zip(*CONFIGURATIONS.values())
    g = geometries[0]                          # one geometry for the whole batch
    R = np.stack([p.rotation().matrix() for p in poses])
    n = len(poses)
    e, H_pose, H_geom = residual_inclinations(R, g, LAYOUT, GAMMA_NOMINAL, np.stack(alpha))
    assert (e.shape, H_pose.shape, H_geom.shape) == ((n, 2), (n, 2, 6), (n, 2, LAYOUT.size))
    for k in range(n):
        single = residual_inclinations(R[k:k + 1], g, LAYOUT, GAMMA_NOMINAL, alpha[k][None])
        for batched, alone in zip((e, H_pose, H_geom), single):
            np.testing.assert_allclose(batched[k], alone[0], rtol=0, atol=ROUNDING)
