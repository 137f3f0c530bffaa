"""Inverse and direct kinematic models of a parallel robot whose legs close ``‖A_i(s_i) − T·B_i‖ = ℓ_i(s_i)``.

The leg type (:mod:`gcal.model.legs`) gives ``A_i``, ``ℓ_i`` and the closed-form reading; the direct
kinematics is one Gauss-Newton on the closures for every type. ``ups`` legs (the Stewart-Gough robot,
§2.1) keep their direct formulas: ``A_i`` fixed, ``ℓ_i = q_i + qoff_i``. Poses are batches of ``world_R_ee`` ``(n, 3, 3)`` and ``world_t_ee`` ``(n, 3)``
(``T_k = ^-1T_E``); a robot has ``L ≥ 6`` legs (``robot.n_legs``). Perturbations follow GTSAM's ``Pose3``: tangent
``ξ = [ω, v]``, ``T·Exp(ξ)``, so ``d(T·b)/dξ = [−R[b]×, R]``.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.model.lie import expmap, wrap_angle
from gcal.model.robot import Robot


def platform_points(world_R_ee, world_t_ee, ee_p_b):
    """World positions of the S-joint centres, ``(n, L, 3)``."""
    return np.swapaxes(world_R_ee @ np.asarray(ee_p_b).T, 1, 2) + world_t_ee[:, None, :]


def leg_lengths(world_R_ee, world_t_ee, robot: Robot):
    """Eq. 1, the IKM: ``l_i = ‖A_i − T·B_i‖``, shape ``(n, L)`` in metres (for ``ups`` legs the stroke)."""
    return np.linalg.norm(robot.base - platform_points(world_R_ee, world_t_ee, robot.platform), axis=-1)


def strokes(world_R_ee, world_t_ee, robot: Robot):
    """The actuated coordinates ``s_i = q_i + qoff_i`` at the poses, ``(n, L)``: NaN where a leg cannot close.

    The leg length of a ``ups`` leg (:func:`leg_lengths`), the carriage position of a ``pus``, the crank
    angle of a ``rus`` (the leg type's closed-form inverse kinematics and its branch).
    """
    if robot.architecture == "ups":
        return leg_lengths(world_R_ee, world_t_ee, robot)
    p = platform_points(world_R_ee, world_t_ee, robot.platform)
    return robot.leg_type.stroke(robot.base, robot.leg_parameters, p)


def readings(world_R_ee, world_t_ee, robot: Robot):
    """Actuator readings ``q_i = s_i − qoff_i``, shape ``(n, L)`` (angles wrapped to (−π, π])."""
    if robot.architecture == "ups":
        return leg_lengths(world_R_ee, world_t_ee, robot) - robot.offsets
    p = platform_points(world_R_ee, world_t_ee, robot.platform)
    return robot.leg_type.reading(robot.base, robot.leg_parameters, robot.offsets, p)


def closure_ends(q, robot: Robot):
    """The base-side points ``A_i(s)`` (``(L, 3)`` for ``ups``, else ``(n, L, 3)``) and rods ``ℓ_i(s)`` ``(n, L)``."""
    s = q + robot.offsets
    if robot.architecture == "ups":
        return robot.base, s
    legs = robot.leg_type
    return legs.base_points(robot.base, robot.leg_parameters, s), legs.rod(robot.leg_parameters, s)


def closure_miss(q, robot: Robot, world_R_ee, world_t_ee):
    """``(n,)``: the largest ``|‖A_i(s_i) − T·B_i‖ − ℓ_i(s_i)|`` of each configuration's readings at its pose, m."""
    A, ell = closure_ends(q, robot)
    return np.abs(np.linalg.norm(A - platform_points(world_R_ee, world_t_ee, robot.platform), axis=-1) - ell).max(axis=1)


def in_reach(s, robot: Robot, margin: float = 0.0):
    """``(n, L)``: by how much each actuated coordinate ``s`` lies outside ``robot.leg_length`` (> 0: out; NaN: no closure).

    Angles are taken within a turn of the range's middle.
    """
    lo, hi = robot.leg_length
    if robot.leg_type.angular:
        s = 0.5 * (lo + hi) + wrap_angle(s - 0.5 * (lo + hi))
    return np.maximum(lo - s, s - hi) - margin


def leg_jacobian(world_R_ee, world_t_ee, robot: Robot):
    """``dl/dξ`` ``(n, L, 6)`` with ``l_i = ‖A_i(s_i) − T·B_i‖``: for six ``ups`` legs the inverse of the kinematic
    Jacobian; for every type the closures' pose Jacobian (its conditioning is the platform's)."""
    p = platform_points(world_R_ee, world_t_ee, robot.platform)
    A = robot.base
    if robot.architecture != "ups":
        A = robot.leg_type.base_points(A, robot.leg_parameters, robot.leg_type.stroke(A, robot.leg_parameters, p))
    u = (A - p) / np.linalg.norm(A - p, axis=-1, keepdims=True)                     # (n, L, 3)
    uR = u @ world_R_ee                                                              # uᵀR
    d_omega = np.cross(uR, robot.platform)                                           # uᵀR[b]× = (Rᵀu × b)ᵀ
    return np.concatenate([d_omega, -uR], axis=-1)


def retract(world_R_ee, world_t_ee, xi):
    """``T·Exp(ξ)`` to first order in the translation: ``(R·Exp(ω), t + R·v)``."""
    return world_R_ee @ expmap(xi[:, :3]), world_t_ee + (world_R_ee @ xi[:, 3:, None])[..., 0]


_HOME = {}   # home poses already found, by geometry: the bisection costs 200 IKM calls


def home_pose(robot: Robot):
    """Platform centroid above the base centroid, level, with the mean leg mid-range (docs/model.md)."""
    key = (robot.base.tobytes(), robot.platform.tobytes(), tuple(robot.leg_length), robot.architecture,
           robot.leg_parameters.tobytes())
    if key not in _HOME:
        if len(_HOME) > 64:
            _HOME.clear()
        _HOME[key] = _find_home_pose(robot) if robot.architecture == "ups" else _find_home_closures(robot)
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


def _find_home_closures(robot: Robot, steps: int = 2000):
    """The home pose of a leg type other than ``ups``: the lowest height whose mean ``s_i`` is mid-range.

    The mean stroke need not grow with the height (a crank turns back), so the heights are scanned
    upwards and the first crossing of mid-range is bisected.
    """
    base_c, plat_c = robot.base.mean(axis=0), robot.platform.mean(axis=0)
    lo_s, hi_s = robot.leg_length
    lengths = [j for j, p in enumerate(robot.leg_type.extra) if p.unit == "m"]
    reach = (np.abs(robot.base - base_c).max() + np.abs(robot.platform - plat_c).max()
             + robot.leg_parameters[:, lengths].max(axis=0).sum())
    mid_s = 0.5 * (lo_s + hi_s)

    def excess(h):
        t = (base_c - plat_c)[None] + np.outer(np.atleast_1d(h), [0.0, 0.0, 1.0])
        s = strokes(np.repeat(np.eye(3)[None], len(t), axis=0), t, robot) - mid_s
        return (wrap_angle(s) if robot.leg_type.angular else s).mean(axis=1)

    h = np.linspace(0.0, 4.0 * reach, steps)
    f = excess(h)
    jump = np.abs(f[1:] - f[:-1]) < 1.0       # not the wrap of an angle across a half turn from mid-range
    cross = np.flatnonzero(np.isfinite(f[:-1]) & np.isfinite(f[1:]) & (np.sign(f[:-1]) != np.sign(f[1:])) & jump)
    if not cross.size:
        raise GcalInputError(f"robot {robot.name!r}: no height of the level platform above the base puts the "
                             f"legs' mean {robot.leg_type.coordinate} mid-range of {list(robot.leg_length)}")
    a, b = h[cross[0]], h[cross[0] + 1]
    fa = f[cross[0]]
    for _ in range(100):
        mid = 0.5 * (a + b)
        fm = excess(mid)[0]
        a, b, fa = (mid, b, fm) if np.sign(fm) == np.sign(fa) else (a, mid, fa)
    return np.eye(3), base_c - plat_c + np.array([0.0, 0.0, 0.5 * (a + b)])


def direct_kinematics(q, robot: Robot, world_R_ee=None, world_t_ee=None, tol=1e-13, max_iter=50):
    """DKM by Gauss-Newton on the ``L`` closures ``‖A_i − T·B_i‖ = ℓ_i``, vectorised over configurations.

    ``q``: ``(n, L)`` readings, which fix ``A_i(s_i)`` and ``ℓ_i(s_i)`` (:func:`closure_ends`). The start is the given pose or the home pose.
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
    redundant, shared = robot.n_legs > 6, from_home and robot.architecture == "ups"   # one first Jacobian
    A, target = closure_ends(q, robot)       # the closures' ends: fixed while the pose moves
    kernel = _LegKernel(robot, A)
    rows = np.arange(n)                      # the configurations still iterating, in R, t, target
    small_step = np.zeros(n, dtype=bool)     # L > 6: the least-squares step has vanished
    for iteration in range(max_iter + 1):    # the last pass only evaluates
        d, length = kernel.legs(R, t)
        e = length - target
        step = None
        if redundant:                        # the step also decides convergence
            step = kernel.step(iteration == 0 and shared, d, length, R, e)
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
            step, _ = None if step is None else step[go], kernel.keep(go)
        if step is None:
            step = kernel.step(iteration == 0 and shared, d, length, R, e)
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

    def __init__(self, robot: Robot, A):
        b = robot.platform                                             # (L, 3) ee_p_b
        L = len(b)
        M = np.zeros((3, 3, L, 3))                                     # p[l, i] = Σ_j R[i, j]·b[l, j]
        for i in range(3):
            M[i, :, :, i] = b.T
        self.M, self.robot, self.A = M.reshape(9, 3 * L), robot, A    # A: (L, 3), or (n, L, 3) per configuration

    def keep(self, rows):
        """Keep the configurations ``rows`` (a mask) of a per-configuration ``A``."""
        if self.A.ndim == 3:
            self.A = self.A[rows]

    def legs(self, R, t):
        """``d = A − T·B`` ``(n, L, 3)`` and the leg lengths ``‖d‖`` ``(n, L)`` (as :func:`leg_lengths`)."""
        n = len(R)
        d = self.A - ((R.reshape(n, 9) @ self.M).reshape(n, -1, 3) + t[:, None, :])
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
