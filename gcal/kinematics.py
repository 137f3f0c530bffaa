"""Inverse and direct kinematic models of the Stewart-Gough robot (§2.1).

Poses are batches of ``world_R_ee`` ``(n, 3, 3)`` and ``world_t_ee`` ``(n, 3)``
(``T_k = ^-1T_E``); a robot has ``L ≥ 6`` legs (``robot.n_legs``). Perturbations follow GTSAM's ``Pose3``: tangent
``ξ = [ω, v]``, ``T·Exp(ξ)``, so ``d(T·b)/dξ = [−R[b]×, R]``.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.lie import expmap
from gcal.robot import Robot


def platform_points(world_R_ee, world_t_ee, ee_p_b):
    """World positions of the S-joint centres, ``(n, L, 3)``."""
    return np.swapaxes(world_R_ee @ np.asarray(ee_p_b).T, 1, 2) + world_t_ee[:, None, :]


def leg_lengths(world_R_ee, world_t_ee, robot: Robot):
    """Eq. 1, the IKM: ``l_i = ‖A_i − T·B_i‖``, shape ``(n, L)`` in metres."""
    return np.linalg.norm(robot.base - platform_points(world_R_ee, world_t_ee, robot.platform), axis=-1)


def readings(world_R_ee, world_t_ee, robot: Robot):
    """Prismatic sensor readings ``q_i = l_i − qoff_i``, shape ``(n, L)``."""
    return leg_lengths(world_R_ee, world_t_ee, robot) - robot.offsets


def leg_jacobian(world_R_ee, world_t_ee, robot: Robot):
    """``dl/dξ``, shape ``(n, L, 6)``: for six legs the inverse of the (inverse) kinematic Jacobian."""
    p = platform_points(world_R_ee, world_t_ee, robot.platform)
    u = (robot.base - p) / np.linalg.norm(robot.base - p, axis=-1, keepdims=True)   # (n, L, 3)
    uR = u @ world_R_ee                                                              # uᵀR
    d_omega = np.cross(uR, robot.platform)                                           # uᵀR[b]× = (Rᵀu × b)ᵀ
    return np.concatenate([d_omega, -uR], axis=-1)


def retract(world_R_ee, world_t_ee, xi):
    """``T·Exp(ξ)`` to first order in the translation: ``(R·Exp(ω), t + R·v)``."""
    return world_R_ee @ expmap(xi[:, :3]), world_t_ee + (world_R_ee @ xi[:, 3:, None])[..., 0]


_HOME = {}   # home poses already found, by geometry: the bisection costs 200 IKM calls


def home_pose(robot: Robot):
    """Platform centroid above the base centroid, level, with the mean leg mid-range (docs/model.md)."""
    key = (robot.base.tobytes(), robot.platform.tobytes(), tuple(robot.leg_length))
    if key not in _HOME:
        if len(_HOME) > 64:
            _HOME.clear()
        _HOME[key] = _find_home_pose(robot)
    R, t = _HOME[key]
    return R.copy(), t.copy()


def _find_home_pose(robot: Robot):
    base_c = robot.base.mean(axis=0)
    plat_c = robot.platform.mean(axis=0)
    target = 0.5 * (robot.leg_length[0] + robot.leg_length[1])

    def mean_leg(h):
        t = base_c - plat_c + np.array([0.0, 0.0, h])
        return leg_lengths(np.eye(3)[None], t[None], robot).mean()

    lo, hi = 0.0, 10.0 * robot.leg_length[1]
    if mean_leg(lo) > target:
        raise GcalInputError(f"robot {robot.name!r}: legs are longer than mid-range even with the platform in the base plane")
    for _ in range(200):   # bisection: mean leg length grows with height
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mean_leg(mid) < target else (lo, mid)
    return np.eye(3), base_c - plat_c + np.array([0.0, 0.0, 0.5 * (lo + hi)])


def direct_kinematics(q, robot: Robot, world_R_ee=None, world_t_ee=None, tol=1e-13, max_iter=50):
    """DKM by Gauss-Newton on the ``L`` leg equations, vectorised over configurations.

    ``q``: ``(n, L)`` readings. The start is the given pose or the home pose.
    With six legs each step solves the square system (Newton's method); with
    more, the least-squares step, and the pose found minimises the sum of
    squared leg residuals, which noisy redundant readings leave non-zero.
    Returns ``(world_R_ee, world_t_ee, converged)`` with ``converged`` an
    ``(n,)`` bool array: the max leg residual below ``tol`` metres, or with
    ``L > 6`` the last step below ``tol`` (m and rad).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    if world_R_ee is None:
        R0, t0 = home_pose(robot)
        world_R_ee = np.repeat(R0[None], n, axis=0)
        world_t_ee = np.repeat(t0[None], n, axis=0)
    R, t = np.array(world_R_ee, dtype=float), np.array(world_t_ee, dtype=float)
    target = q + robot.offsets
    small_step = np.zeros(n, dtype=bool)      # L > 6: the least-squares step has vanished
    for _ in range(max_iter):
        e = leg_lengths(R, t, robot) - target
        done = (np.abs(e).max(axis=1) < tol) | small_step
        if done.all():
            break
        step = -_least_squares_step(leg_jacobian(R, t, robot), e)
        step[done] = 0.0
        if robot.n_legs > 6:
            small_step |= np.abs(step).max(axis=1) < tol
        # Limit the step so a far start cannot jump across a singularity.
        scale = np.minimum(1.0, 0.2 / np.maximum(np.abs(step).max(axis=1), 1e-300))
        R, t = retract(R, t, step * scale[:, None])
    e = leg_lengths(R, t, robot) - target
    converged = np.abs(e).max(axis=1) < max(tol, 1e-12)
    if robot.n_legs > 6:
        step = _least_squares_step(leg_jacobian(R, t, robot), e)
        converged |= np.abs(step).max(axis=1) < max(tol, 1e-12)
    return R, t, converged


def solve_legs(J, B):
    """``X`` ``(n, 6, k)`` with ``J·X = B`` per configuration; ``J`` ``(n, L, 6)``, ``B`` ``(n, L, k)``.

    Six legs: the square solve. More: the least-squares solution (by QR),
    the pose change that best fits ``L`` leg changes. A singular ``J``
    falls back to the pseudo-inverse (the minimum-norm solution).
    """
    try:
        if J.shape[1] == 6:
            return np.linalg.solve(J, B)
        Q, R = np.linalg.qr(J)                                   # (n, L, 6), (n, 6, 6)
        return np.linalg.solve(R, np.swapaxes(Q, 1, 2) @ B)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(J) @ B


def _least_squares_step(J, e):
    """``(n, 6)``: :func:`solve_legs` of one right-hand side ``e`` ``(n, L)``."""
    return solve_legs(J, e[..., None])[..., 0]
