"""Inverse and direct kinematics, the base frame F_0 and the home pose."""
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from gcal.errors import GcalInputError
from gcal.model.kinematics import (direct_kinematics, home_pose, leg_jacobian, leg_lengths, readings, retract,
                             solve_legs)
from gcal.model.lie import base_frame
from gcal.model.robot import TABLE_1
from tests.factors.jacobians import near_home_pose
from tests.tolerances import ROUNDING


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
    np.testing.assert_allclose(leg_lengths(R, t, TABLE_1)[0], lengths, rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(readings(R, t, TABLE_1)[0], np.array(lengths) - TABLE_1.offsets, rtol=0, atol=ROUNDING)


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
    np.testing.assert_allclose(R0.T @ R0, np.eye(3), rtol=0, atol=ROUNDING)
    assert np.linalg.det(R0) == pytest.approx(1.0, abs=ROUNDING)
    a2, a6 = R0.T @ (base[1] - base[0]), R0.T @ (base[5] - base[0])   # in F_0, origin A1
    np.testing.assert_allclose(a2[1:], 0.0, rtol=0, atol=ROUNDING)
    assert a2[0] > 0
    assert a6[2] == pytest.approx(0.0, abs=ROUNDING)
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
    np.testing.assert_allclose(platform_centroid[:2], TABLE_1.base.mean(axis=0)[:2], rtol=0, atol=ROUNDING)
    assert platform_centroid[2] > TABLE_1.base.mean(axis=0)[2]
    mean_leg = leg_lengths(R[None], t[None], TABLE_1).mean()
    assert mean_leg == pytest.approx(0.5 * sum(TABLE_1.leg_length), abs=1e-9)


def test_home_pose_rejects_legs_too_long_for_their_range():
    short = replace(TABLE_1, leg_length=(0.01, 0.02))     # mid-range below the in-plane distances
    with pytest.raises(GcalInputError, match="paper-table-1"):
        home_pose(short)


# --- the batched DKM against the plain iteration, one configuration at a time -------------------------

def reference_dkm(q, robot, R, t, tol=1e-13, max_iter=50):
    """The DKM's Newton iteration written plainly for one configuration: ``(R, t, converged, iterations)``."""
    R, t, target = R[None], t[None], (q + robot.offsets)[None]
    iterations = 0
    for _ in range(max_iter):
        e = leg_lengths(R, t, robot) - target
        if np.abs(e).max() < tol:
            break
        step = -solve_legs(leg_jacobian(R, t, robot), e[..., None])[..., 0]
        R, t = retract(R, t, step * min(1.0, 0.2 / np.abs(step).max()))
        iterations += 1
    converged = np.abs(leg_lengths(R, t, robot) - target).max() < max(tol, 1e-12)
    return R[0], t[0], bool(converged), iterations


def assert_as_reference(q, robot, R_start=None, t_start=None, max_iter=50, atol=1e-12, wanders=False):
    """The batched DKM gives the reference's outcome and pose for each configuration.

    ``wanders``: the configurations that do not converge have no pose to compare (fifty steps that never
    settle amplify rounding, ~1e-2 m apart at the end); only their outcome is compared.
    """
    n = len(q)
    if R_start is None:
        R_start, t_start = (np.repeat(a[None], n, axis=0) for a in home_pose(robot))
        R, t, ok = direct_kinematics(q, robot, max_iter=max_iter)
    else:
        R, t, ok = direct_kinematics(q, robot, R_start, t_start, max_iter=max_iter)
    iterations = []
    for k in range(n):
        R_k, t_k, ok_k, it = reference_dkm(q[k], robot, R_start[k], t_start[k], max_iter=max_iter)
        assert ok[k] == ok_k, f"configuration {k}"
        if ok_k or not wanders:
            np.testing.assert_allclose(R[k], R_k, rtol=0, atol=atol, err_msg=f"configuration {k}")
            np.testing.assert_allclose(t[k], t_k, rtol=0, atol=atol, err_msg=f"configuration {k}")
        iterations.append(it)
    return R, t, ok, np.array(iterations)


def test_dkm_of_far_poses_takes_many_limited_steps_and_finds_the_pose():
    rng = np.random.default_rng(7)
    poses = [near_home_pose(rng, angle=0.35, offset=0.12) for _ in range(12)]
    R_true, t_true = pose_arrays(poses)
    R, t, ok, iterations = assert_as_reference(readings(R_true, t_true, TABLE_1), TABLE_1)
    assert ok.all() and iterations.max() >= 8 and iterations.min() <= 6    # some need twice the usual count
    np.testing.assert_allclose(t, t_true, rtol=0, atol=1e-10)


def test_dkm_stopped_early_leaves_each_configuration_where_the_iteration_was():
    rng = np.random.default_rng(8)
    R_true, t_true = pose_arrays([near_home_pose(rng, angle=0.3, offset=0.1) for _ in range(10)])
    _, _, ok, iterations = assert_as_reference(readings(R_true, t_true, TABLE_1), TABLE_1, max_iter=5)
    assert ok.any() and not ok.all()                     # some converge within five steps, the others stop there
    assert (iterations[~ok] == 5).all()


def test_dkm_reports_unreachable_readings_and_still_solves_the_others():
    rng = np.random.default_rng(9)
    R_true, t_true = pose_arrays([near_home_pose(rng) for _ in range(6)])
    q = readings(R_true, t_true, TABLE_1)
    q[2] = -TABLE_1.offsets                              # every leg of length zero: no pose has them
    q[4, 0] += 0.5                                       # one leg half a metre longer than the pose allows
    _, t, ok, _ = assert_as_reference(q, TABLE_1, wanders=True)
    np.testing.assert_array_equal(ok, [True, True, False, True, False, True])
    np.testing.assert_allclose(t[ok], t_true[ok], rtol=0, atol=1e-10)


def test_dkm_from_a_singular_start_falls_back_to_the_pseudo_inverse_as_before():
    rng = np.random.default_rng(10)
    R_true, t_true = pose_arrays([near_home_pose(rng) for _ in range(4)])
    q = readings(R_true, t_true, TABLE_1)
    R0, t0 = (np.repeat(a[None], 4, axis=0) for a in home_pose(TABLE_1))
    flat = t0.copy()
    flat[:2, 2] = 0.0                                    # platform in the base plane: J has zero columns
    assert np.linalg.matrix_rank(leg_jacobian(R0[:1], flat[:1], TABLE_1)[0]) < 6
    _, _, ok, _ = assert_as_reference(q, TABLE_1, R0, flat)
    assert not ok.all() and ok[2:].all()                # not every start in the plane finds its way out


def test_dkm_of_no_configuration_is_empty():
    R, t, ok = direct_kinematics(np.zeros((0, 6)), TABLE_1)
    assert R.shape == (0, 3, 3) and t.shape == (0, 3) and ok.shape == (0,)


@pytest.mark.parametrize("scale", [1.0, 1e-3, 1e-11, 0.0])
def test_retract_with_rodrigues_written_out_is_gtsams_rotation_and_the_rotated_translation(scale):
    rng = np.random.default_rng(11)
    R, t = pose_arrays([near_home_pose(rng) for _ in range(20)])
    xi = rng.normal(scale=scale, size=(20, 6))
    reference = (np.stack([R[k] @ gtsam.Rot3.Expmap(xi[k, :3]).matrix() for k in range(20)]),
                 t + np.einsum("nij,nj->ni", R, xi[:, 3:]))
    for ours, theirs in zip(retract(R, t, xi), reference):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=ROUNDING)
