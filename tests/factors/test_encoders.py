"""U-joint encoder factor, §4.5: θ1 = atan2(−d0_y, d0_z), θ2 = asin(d0_x)."""
import numpy as np
import pytest

from gcal.factors import keys
from gcal.factors.encoders import make_encoder_factor, predict_ujoint_angles, residual_encoders
from gcal.model.parameters import Layout
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, pose_with_ujoint_angles,
                                     spec_base_frame, unit_noise, values_from)
from tests.tolerances import ROUNDING

# Legs 1, 2, 6 define F_0; 3 and 4 do not. Three of the angles carry a zero offset.
LAYOUT = Layout(measured=("t1off2", "t2off3", "t2off6"))
ANGLES = ((2, 1), (3, 2), (1, 1), (6, 2), (4, 1), (4, 2), (2, 2))
X, G = keys.pose(0), keys.GEOMETRY


def random_configuration(seed):
    rng = np.random.default_rng(seed)
    return near_home_pose(rng), perturbed_geometry(rng, LAYOUT), rng.normal(scale=0.1, size=len(ANGLES))


def steep_configuration(seed, leg, theta2_deg):
    """Leg ``leg`` with θ2 near ±80°, where dθ2/dd0_x = 1/cos θ2 grows."""
    rng = np.random.default_rng(seed)
    g = perturbed_geometry(rng, LAYOUT)
    pose = pose_with_ujoint_angles(rng, g, leg, theta1=0.3, theta2=np.radians(theta2_deg))
    return pose, g, rng.normal(scale=0.1, size=len(ANGLES))


CONFIGURATIONS = {
    **{f"seed{seed}": random_configuration(seed) for seed in range(5)},
    "leg3-theta2-80deg": steep_configuration(5, 3, 80),
    "leg2-theta2-minus-80deg": steep_configuration(6, 2, -80),
    "leg4-theta2-85deg": steep_configuration(7, 4, 85),
}


def factor_and_values(pose, g, measured, angles=ANGLES, layout=LAYOUT):
    return make_encoder_factor(X, G, angles, measured, layout, unit_noise(len(angles))), {X: pose, G: g}


@pytest.mark.parametrize("pose, g, measured", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_jacobians_match_numerical(pose, g, measured):
    assert_jacobians_match_numerical(*factor_and_values(pose, g, measured))


@pytest.mark.parametrize("pose, g, measured", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_error_with_and_without_jacobians_agree(pose, g, measured):
    assert_linearization_consistent(*factor_and_values(pose, g, measured))
    base = g[:18].reshape(6, 3)
    args = (pose.rotation().matrix()[None], pose.translation()[None], base[2],
            g[LAYOUT.indices(["xB3", "yB3", "zB3"])], spec_base_frame(base))
    np.testing.assert_array_equal(predict_ujoint_angles(*args), predict_ujoint_angles(*args, H=[]))


@pytest.mark.parametrize("leg", range(1, 7))
def test_error_recovers_the_angles_a_pose_was_built_with(leg):
    rng = np.random.default_rng(10 + leg)
    g = perturbed_geometry(rng, LAYOUT)
    theta = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-1.4, 1.4)])
    pose = pose_with_ujoint_angles(rng, g, leg, *theta)
    measured = rng.normal(scale=0.1, size=2)
    factor, assignment = factor_and_values(pose, g, measured, angles=((leg, 1), (leg, 2)))
    offsets = [g[LAYOUT.index(name)] if name in LAYOUT.names else 0.0 for name in (f"t1off{leg}", f"t2off{leg}")]
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), theta + offsets - measured,
                               rtol=0, atol=1e-12)


def test_offset_columns_are_one_for_their_own_angle_only():
    pose, g, measured = CONFIGURATIONS["seed0"]
    factor, assignment = factor_and_values(pose, g, measured)
    A, _ = factor.linearize(values_from(assignment)).jacobian()
    offset_columns = A[:, 6 + 42:]
    expected = np.array([[float(f"t{j}off{leg}" == name) for name in LAYOUT.measured] for leg, j in ANGLES])
    np.testing.assert_array_equal(offset_columns, expected)


def test_residual_is_vectorised_over_configurations():
    poses, geometries, measured = zip(*CONFIGURATIONS.values())
    g = geometries[0]                          # one geometry for the whole batch
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    n, m = len(poses), len(ANGLES)
    e, H_pose, H_geom = residual_encoders(R, t, g, LAYOUT, ANGLES, np.stack(measured))
    assert (e.shape, H_pose.shape, H_geom.shape) == ((n, m), (n, m, 6), (n, m, LAYOUT.size))
    for k in range(n):
        single = residual_encoders(R[k:k + 1], t[k:k + 1], g, LAYOUT, ANGLES, measured[k][None])
        for batched, alone in zip((e, H_pose, H_geom), single):
            np.testing.assert_allclose(batched[k], alone[0], rtol=0, atol=ROUNDING)
