"""Inverse and direct kinematic models of the Stewart-Gough robot (§2.1).

Poses are batches of ``world_R_ee`` ``(n, 3, 3)`` and ``world_t_ee`` ``(n, 3)``
(``T_k = ^-1T_E``). Perturbations follow GTSAM's ``Pose3``: tangent
``ξ = [ω, v]``, ``T·Exp(ξ)``, so ``d(T·b)/dξ = [−R[b]×, R]``.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.lie import expmap
from gcal.robot import Robot


def platform_points(world_R_ee, world_t_ee, ee_p_b):
    """World positions of the S-joint centres, ``(n, 6, 3)``."""
    return np.swapaxes(world_R_ee @ np.asarray(ee_p_b).T, 1, 2) + world_t_ee[:, None, :]


def leg_lengths(world_R_ee, world_t_ee, robot: Robot):
    """Eq. 1, the IKM: ``l_i = ‖A_i − T·B_i‖``, shape ``(n, 6)`` in metres."""
    return np.linalg.norm(robot.base - platform_points(world_R_ee, world_t_ee, robot.platform), axis=-1)


def readings(world_R_ee, world_t_ee, robot: Robot):
    """Prismatic sensor readings ``q_i = l_i − qoff_i``, shape ``(n, 6)``."""
    return leg_lengths(world_R_ee, world_t_ee, robot) - robot.offsets


def leg_jacobian(world_R_ee, world_t_ee, robot: Robot):
    """``dl/dξ``, shape ``(n, 6, 6)``: the inverse of the (inverse) kinematic Jacobian."""
    p = platform_points(world_R_ee, world_t_ee, robot.platform)
    u = (robot.base - p) / np.linalg.norm(robot.base - p, axis=-1, keepdims=True)   # (n, 6, 3)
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
    """DKM by Newton's method on the leg equations, vectorised over configurations.

    ``q``: ``(n, 6)`` readings. The start is the given pose or the home pose.
    Returns ``(world_R_ee, world_t_ee, converged)`` with ``converged`` an
    ``(n,)`` bool array (max leg residual below ``tol`` metres).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    if world_R_ee is None:
        R0, t0 = home_pose(robot)
        world_R_ee = np.repeat(R0[None], n, axis=0)
        world_t_ee = np.repeat(t0[None], n, axis=0)
    R, t = np.array(world_R_ee, dtype=float), np.array(world_t_ee, dtype=float)
    target = q + robot.offsets
    for _ in range(max_iter):
        e = leg_lengths(R, t, robot) - target
        done = np.abs(e).max(axis=1) < tol
        if done.all():
            break
        J = leg_jacobian(R, t, robot)
        try:
            step = -np.linalg.solve(J, e[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = -np.einsum("nij,nj->ni", np.linalg.pinv(J), e)
        step[done] = 0.0
        # Limit the step so a far start cannot jump across a singularity.
        scale = np.minimum(1.0, 0.2 / np.maximum(np.abs(step).max(axis=1), 1e-300))
        R, t = retract(R, t, step * scale[:, None])
    e = leg_lengths(R, t, robot) - target
    return R, t, np.abs(e).max(axis=1) < max(tol, 1e-12)
