"""Locks and joint encoders on a U-joint the actuator moves: the hexaglide's carriages, the rotary hexapod's cranks.

The joint's centre ``A_i(q + qoff_i)`` and axes ``M_i(q)·R_0`` (docs/model.md) are checked against central
differences, the factors against their batched blocks and numerical derivatives, identify's rank against a
finite-difference rank of angles written here from the poses the direct kinematics gives (legs exact), and the
calibration's recovery of a perturbed robot.
"""
import gtsam
import numpy as np
import pytest

from gcal.analysis.paper import identify_method
from gcal.factors import keys
from gcal.factors.encoders import make_encoder_factor, residual_encoders
from gcal.factors.locked_joint import (make_locked_sjoint_factor, make_locked_ujoint_factor, residual_locked_sjoint,
                                       residual_locked_ujoint)
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.kinematics import direct_kinematics, readings
from gcal.model.lie import base_frame, logmap
from gcal.io.robot_file import load_robot
from gcal.planning.candidates import commanded_poses, sample_candidates
from gcal.planning.monte_carlo import montecarlo
from gcal.simulation.simulator import perturb_robot, sample_poses, simulate_campaign
from tests.factors.jacobians import assert_jacobians_match_numerical, unit_noise
from tests.tolerances import EPS, FEW_OPERATIONS, rounding
from tests.test_architectures import FILES, GAP, assert_exact, central_differences, assert_within_4_sigma, recovery

# The angles of a moving U-joint chain the leg type's inverse kinematics (a square root or an arccos whose
# rounding grows as 1/transmission), its implicit derivatives, the joint's centre and axes and the angles'
# own few dozen operations: 16 times a factor's count covers that chain.
CHAIN_OPERATIONS = 16 * FEW_OPERATIONS
CHAIN = rounding(1.0, CHAIN_OPERATIONS)
X, G, L = keys.pose(0), keys.GEOMETRY, keys.lock_set(0)
SPECS = {"locked U1": ("locked", "U1", None), "locked S4": ("locked", "S4", None), "encoders": ("encoders", None, None),
         "encoders 1.1,2.2,5.1": ("encoders", None, "1.1,2.2,5.1")}


def _spec(robot, name):
    method, locked, encoders = SPECS[name]
    return MethodSpec.from_options(method, locked=locked, encoders=encoders, architecture=robot.architecture)


def _poses(robot, n=4, seed=3):
    return sample_poses(robot, n, np.random.default_rng(seed))


@pytest.mark.parametrize("name", sorted(FILES))
def test_the_joint_axes_derivatives_match_central_differences(name):
    robot = load_robot(FILES[name])
    legs = robot.leg_type
    x = robot.leg_parameters + 0.01 * np.random.default_rng(1).normal(size=robot.leg_parameters.shape)
    q = np.random.default_rng(2).uniform(-1.0, 1.0, (5, 6))
    H = []
    M = legs.joint_axes(x, q, H)
    h = 1e-6          # truncation ~h²·(q³ terms of Exp, O(1)) = 1e-12, rounding ~EPS/h = 2e-10: both far below 1e-8
    Mp, Mm = legs.joint_axes(x, q + h), legs.joint_axes(x, q - h)
    num_q = (logmap(Mp @ np.swapaxes(M, -1, -2)) - logmap(Mm @ np.swapaxes(M, -1, -2))) / (2 * h)
    np.testing.assert_allclose(num_q, H[0], rtol=0, atol=1e-8)
    for j in range(x.shape[1]):
        d = np.zeros_like(x)
        d[:, j] = h
        Mp, Mm = legs.joint_axes(x + d, q), legs.joint_axes(x - d, q)
        num = (logmap(Mp @ np.swapaxes(M, -1, -2)) - logmap(Mm @ np.swapaxes(M, -1, -2))) / (2 * h)
        np.testing.assert_allclose(num, H[1][..., j], rtol=0, atol=1e-8)
    if name == "hexaglide":            # a carriage only translates: the axes stay R_0's
        assert np.all(M == np.eye(3)) and not np.any(H[0]) and not np.any(H[1])


def _factor_cases(name):
    robot = load_robot(FILES[name])
    layout = robot.layout()
    rng = np.random.default_rng(5)
    g = robot.vector(layout) + rng.normal(scale=2e-3, size=layout.size)
    R, t = _poses(robot)
    return robot, layout, g, R, t


@pytest.mark.parametrize("leg", (1, 3, 6))
@pytest.mark.parametrize("name", sorted(FILES))
def test_the_factors_jacobians_match_numerical_derivatives(name, leg):
    _, layout, g, R, t = _factor_cases(name)
    pose = gtsam.Pose3(gtsam.Rot3(R[0]), t[0])
    angles = ((leg, 1), (leg, 2), (2, 1))
    assert_jacobians_match_numerical(make_encoder_factor(X, G, angles, [0.1, -0.2, 0.3], layout, unit_noise(3)),
                                     {X: pose, G: g})
    assert_jacobians_match_numerical(make_locked_ujoint_factor(X, G, L, leg, layout, unit_noise(2)),
                                     {X: pose, G: g, L: np.array([0.2, -0.1])})
    assert_jacobians_match_numerical(make_locked_sjoint_factor(X, G, L, leg, layout, unit_noise(3)),
                                     {X: pose, G: g, L: gtsam.Rot3.Expmap(np.array([0.1, 0.2, -0.3]))})


@pytest.mark.parametrize("name", sorted(FILES))
def test_the_custom_factors_equal_the_batched_blocks(name):
    _, layout, g, R, t = _factor_cases(name)
    angles, measured = ((1, 1), (4, 2), (4, 1)), np.array([[0.1, -0.2, 0.05]])
    e, Hp, Hg = residual_encoders(R, t, g, layout, angles, np.repeat(measured, len(R), axis=0))
    set_theta, set_R = np.array([0.2, -0.1]), gtsam.Rot3.Expmap(np.array([0.1, 0.2, -0.3]))
    eu, Hpu, Hgu, _ = residual_locked_ujoint(R, t, g, layout, 4, set_theta[None])
    es, Hps, Hgs, _ = residual_locked_sjoint(R, t, g, layout, 4, set_R.matrix()[None])
    for k in range(len(R)):
        values = gtsam.Values()
        values.insert(X, gtsam.Pose3(gtsam.Rot3(R[k]), t[k]))
        values.insert(G, g)
        values.insert(L, set_theta)
        values.insert(keys.lock_set(1), set_R)
        for factor, err, H_pose, H_geom in (
                (make_encoder_factor(X, G, angles, measured[0], layout, unit_noise(3)), e, Hp, Hg),
                (make_locked_ujoint_factor(X, G, L, 4, layout, unit_noise(2)), eu, Hpu, Hgu),
                (make_locked_sjoint_factor(X, G, keys.lock_set(1), 4, layout, unit_noise(3)), es, Hps, Hgs)):
            A, _ = factor.linearize(values).jacobian()
            np.testing.assert_allclose(factor.unwhitenedError(values), err[k], rtol=0, atol=CHAIN)
            np.testing.assert_allclose(A[:, :6], H_pose[k], rtol=0, atol=rounding(np.abs(H_pose[k]).max(), CHAIN_OPERATIONS))
            np.testing.assert_allclose(A[:, 6:6 + layout.size], H_geom[k], rtol=0,
                                       atol=rounding(np.abs(H_geom[k]).max(), CHAIN_OPERATIONS))


def _rod_frames(robot, R, t, leg):
    """The U-joint angles ``(n, 2)`` and the rod's orientation of leg ``leg`` (0-based), written from docs/model.md."""
    legs, i = robot.leg_type, leg
    A0, x = robot.base[i:i + 1], robot.leg_parameters[i:i + 1]
    p = R @ robot.platform[i] + t
    s = legs.stroke(A0, x, p[:, None])[:, 0]
    centre = robot.base[i] + legs.attachment(x, s[:, None])[:, 0]
    frame = legs.joint_axes(x, (s - robot.offsets[i])[:, None])[:, 0] @ base_frame(robot.base)[0]
    d = p - centre
    d0 = np.einsum("nji,nj->ni", frame, d / np.linalg.norm(d, axis=1, keepdims=True))
    theta1, theta2 = np.arctan2(-d0[:, 1], d0[:, 2]), np.arcsin(d0[:, 0])
    c1, s1, c2, s2 = np.cos(theta1), np.sin(theta1), np.cos(theta2), np.sin(theta2)
    one, zero = np.ones_like(c1), np.zeros_like(c1)
    Rx = np.stack([one, zero, zero, zero, c1, -s1, zero, s1, c1], axis=1).reshape(-1, 3, 3)
    Ry = np.stack([c2, zero, s2, zero, one, zero, -s2, zero, c2], axis=1).reshape(-1, 3, 3)
    return np.stack([theta1, theta2], axis=1), frame @ Rx @ Ry


def _measured(robot, spec, campaign, R, t):
    """What the method sees with the legs exact: encoder angles, or each lock set's change from its first row."""
    if spec.method == "encoders":
        return np.concatenate([_rod_frames(robot, R, t, leg - 1)[0][:, j - 1] for leg, j in spec.encoders])
    out = []
    for kind, leg, rows in campaign.lock_sets().values():
        theta, R_leg = _rod_frames(robot, R[rows], t[rows], leg - 1)
        if kind == "U":
            out.append((theta[1:] - theta[0]).ravel())
        else:
            rel = np.swapaxes(R_leg, 1, 2) @ R[rows]
            out.append(logmap(rel[0].T @ rel[1:]).ravel())
    return np.concatenate(out)


def numerical_rank(robot, spec, seed=7):
    """Rank of the finite-difference Jacobian of :func:`_measured`, the poses solved by the direct kinematics."""
    layout = spec.layout()
    campaign, R0, t0 = simulate_campaign(robot, spec, spec.default_configurations(), np.random.default_rng(seed))
    g0 = robot.vector(layout)

    def measure(g):
        moved = robot.with_vector(layout, g)
        R, t, ok = direct_kinematics(campaign.q, moved, R0, t0)
        assert ok.all()
        return _measured(moved, spec, campaign, R, t)

    s = np.linalg.svd(central_differences(measure, g0), compute_uv=False)
    return int(np.sum(s > GAP * s[0])), s


@pytest.mark.parametrize("method", sorted(SPECS))
@pytest.mark.parametrize("name", sorted(FILES))
def test_identify_agrees_with_a_numerical_rank_of_the_closures(name, method):
    robot = load_robot(FILES[name])
    spec = _spec(robot, method)
    rank, s = numerical_rank(robot, spec)
    assert s[rank - 1] / s[0] > 10 * GAP and (rank == len(s) or s[rank] / s[0] < 0.1 * GAP), s / s[0]   # a clear gap
    assert identify_method(robot, spec).rank == rank


# Three encoders: with the one default angle, a 2 mm start on the rotary hexapod leaves Levenberg-Marquardt
# crawling along a curved valley (from 0.2 mm it converges in a few steps).
RECOVERY = [(name, method) for name in sorted(FILES) for method in ("encoders 1.1,2.2,5.1", "locked U1")]


@pytest.mark.parametrize("name,method", RECOVERY)
def test_every_identifiable_parameter_is_recovered_within_4_sigma(name, method):
    assert_within_4_sigma(*recovery(name, _spec(load_robot(FILES[name]), method), Noise(), seed=11, size=2))


@pytest.mark.parametrize("name,method", RECOVERY)
def test_a_noise_free_campaign_is_recovered_exactly(name, method):
    assert_exact(*recovery(name, _spec(load_robot(FILES[name]), method), None, seed=12, size=2))


@pytest.mark.slow
def test_three_encoders_on_the_rotary_hexapod_are_honest_over_200_trials():
    """Three angles: with the one default angle a few trials' fits do not converge from their 1 mm start
    (Levenberg-Marquardt's damping stays near 10⁶, the quadratic model poor), and their NEES dominates the mean."""
    robot = load_robot(FILES["rotary"])
    mc = montecarlo(robot, _spec(robot, "encoders 1.1,2.2,5.1"), 200, seed=1)
    print(f"rotary hexapod, encoders 1.1,2.2,5.1: mean NEES {mc.mean_nees:.2f} in {mc.nees_bounds_999}")
    assert mc.honest, (mc.mean_nees, mc.nees_bounds_999)


@pytest.mark.parametrize("lock", ("U1", "S4"))
@pytest.mark.parametrize("name", sorted(FILES))
def test_a_planned_lock_set_carried_out_on_the_true_robot_keeps_its_joint_locked(name, lock):
    robot = load_robot(FILES[name])
    spec = _spec(robot, f"locked {lock}")
    rng = np.random.default_rng(4)
    candidates = sample_candidates(robot, spec, 40, rng)
    (kind, leg, rows), = candidates.lock_sets().values()
    q = readings(candidates.world_R_ee, candidates.world_t_ee, robot)
    R, t = commanded_poses(robot, robot, candidates, q)            # on the nominal robot: the targets themselves
    np.testing.assert_allclose(t, candidates.world_t_ee, rtol=0, atol=CHAIN)
    np.testing.assert_allclose(R, candidates.world_R_ee, rtol=0, atol=CHAIN)
    truth = perturb_robot(robot, spec.layout(), identify_method(robot, spec).identifiable, rng,
                          length_sigma=1e-4, angle_sigma=1e-4)
    R, t = commanded_poses(truth, robot, candidates, q)
    theta, R_leg = _rod_frames(truth, R[rows], t[rows], leg - 1)
    rel = np.swapaxes(R_leg, 1, 2) @ R[rows]                       # R_legᵀ·R_k
    moved = (theta - theta[0]) if kind == "U" else logmap(rel[0].T @ rel)
    assert np.abs(moved).max() < CHAIN and np.abs(t - candidates.world_t_ee).max() > 1e-5
    np.testing.assert_allclose(readings(R, t, truth)[rows, leg - 1], q[rows, leg - 1], rtol=0, atol=CHAIN)
