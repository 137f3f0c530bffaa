"""Inverse and direct kinematic models of the Stewart-Gough robot (§2.1).

Poses are batches of ``world_R_ee`` ``(n, 3, 3)`` and ``world_t_ee`` ``(n, 3)``
(``T_k = ^-1T_E``); a robot has ``L ≥ 6`` legs (``robot.n_legs``). Perturbations follow GTSAM's ``Pose3``: tangent
``ξ = [ω, v]``, ``T·Exp(ξ)``, so ``d(T·b)/dξ = [−R[b]×, R]``.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.model.lie import expmap
from gcal.model.robot import Robot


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

    A configuration leaves the iteration once it has converged (its pose no
    longer moves), so the last iterations cost only what is left; from the
    home pose every configuration has the same first Jacobian, solved once.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    if n == 0:
        return np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool)
    from_home = world_R_ee is None
    if from_home:
        R0, t0 = home_pose(robot)
        world_R_ee = np.repeat(R0[None], n, axis=0)
        world_t_ee = np.repeat(t0[None], n, axis=0)
    R, t = np.array(world_R_ee, dtype=float), np.array(world_t_ee, dtype=float)
    out_R, out_t, converged = np.empty_like(R), np.empty_like(t), np.zeros(n, dtype=bool)
    redundant = robot.n_legs > 6
    kernel = _LegKernel(robot)
    target = q + robot.offsets
    rows = np.arange(n)                      # the configurations still iterating, in R, t, target
    small_step = np.zeros(n, dtype=bool)     # L > 6: the least-squares step has vanished
    for iteration in range(max_iter + 1):    # the last pass only evaluates
        d, length = kernel.legs(R, t)
        e = length - target
        step = None
        if redundant:                        # the step also decides convergence
            step = kernel.step(iteration == 0 and from_home, d, length, R, e)
        done = (_max_abs(e) < tol) | small_step
        if iteration == max_iter:
            done[:] = True
        if done.any():
            ok = _max_abs(e[done]) < max(tol, 1e-12)
            if redundant:
                ok |= _max_abs(step[done]) < max(tol, 1e-12)
            out_R[rows[done]], out_t[rows[done]], converged[rows[done]] = R[done], t[done], ok
            go = ~done
            if not go.any():
                break
            R, t, target, rows, small_step, d, length, e = (a[go] for a in (R, t, target, rows, small_step, d,
                                                                              length, e))
            step = None if step is None else step[go]
        if step is None:
            step = kernel.step(iteration == 0 and from_home, d, length, R, e)
        step = -step
        if redundant:
            small_step |= _max_abs(step) < tol
        # Limit the step so a far start cannot jump across a singularity.
        scale = np.minimum(1.0, 0.2 / np.maximum(_max_abs(step), 1e-300))
        R, t = retract(R, t, step * scale[:, None])
    return out_R, out_t, converged


def _max_abs(e):
    """``(n,)``: ``max |e|`` of each row of ``e`` ``(n, k)``, column by column (numpy's row reduction is slower)."""
    m = np.abs(e[:, 0])
    for j in range(1, e.shape[1]):
        np.maximum(m, np.abs(e[:, j]), out=m)
    return m


class _LegKernel:
    """The leg vectors and the Gauss-Newton step of :func:`direct_kinematics`, in few numpy passes.

    Equal to :func:`leg_lengths` and :func:`leg_jacobian` up to rounding. Those keep their own form: the
    rank gaps of the paper's table (dropped columns at rounding level) are reported with its rounding.
    """

    def __init__(self, robot: Robot):
        b = robot.platform                                             # (L, 3) ee_p_b
        L = len(b)
        M = np.zeros((3, 3, L, 3))                                     # p[l, i] = Σ_j R[i, j]·b[l, j]
        for i in range(3):
            M[i, :, :, i] = b.T
        self.M, self.robot = M.reshape(9, 3 * L), robot

    def legs(self, R, t):
        """``d = A − T·B`` ``(n, L, 3)`` and the leg lengths ``‖d‖`` ``(n, L)`` (as :func:`leg_lengths`)."""
        n = len(R)
        d = self.robot.base - ((R.reshape(n, 9) @ self.M).reshape(n, -1, 3) + t[:, None, :])
        return d, np.sqrt(np.einsum("nli,nli->nl", d, d))

    def step(self, at_home, d, length, R, e):
        """``(n, 6)``: the least-squares step of the leg residuals ``e`` (:func:`solve_legs`).

        ``at_home``: every pose is the home pose, whose Jacobian is computed once.
        """
        if at_home:                                                    # one Jacobian, n right-hand sides
            return solve_legs(self.jacobian(d[:1], length[:1], R[:1]), e.T[None])[0].T
        return _least_squares_step(self.jacobian(d, length, R), e)

    def jacobian(self, d, length, R):
        """``dl/dξ`` ``(n, L, 6)`` from :meth:`legs` (as :func:`leg_jacobian`)."""
        uR = (d / length[..., None]) @ R                               # uᵀR, u the unit leg vector
        b = self.robot.platform
        J = np.empty(d.shape[:2] + (6,))
        J[..., 0] = uR[..., 1] * b[:, 2] - uR[..., 2] * b[:, 1]        # uᵀR[b]× = (Rᵀu × b)ᵀ
        J[..., 1] = uR[..., 2] * b[:, 0] - uR[..., 0] * b[:, 2]
        J[..., 2] = uR[..., 0] * b[:, 1] - uR[..., 1] * b[:, 0]
        J[..., 3:] = -uR
        return J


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
