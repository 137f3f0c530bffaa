"""The rod's frame at a base-side U-joint that the actuator moves (a carriage's or a crank's, :mod:`gcal.model.legs`).

Leg ``i``'s reading at pose ``T_k`` is the one its closure gives, ``q = s − qoff`` with ``s`` the
type's inverse kinematics at ``p = T_k·B_i`` (the reading the pose implies, so a lock or an angle
depends on the pose and the geometry only, and a leg reading's noise is not counted twice). At that
reading the leg type declares the U-joint's centre ``C = A_i(q + qoff)`` and its axes ``M(x, q)·R_0``
(:meth:`gcal.model.legs.leg_type.LegType.joint_axes`). The rod's direction in the joint's frame is

    d0 = (M·R_0)ᵀ·(p − C)/‖p − C‖,      θ1 = atan2(−d0_y, d0_z),   θ2 = asin(d0_x),

so ``d0 = Rx(θ1)·Ry(θ2)·e_z`` as on a fixed U-joint, and the rod's orientation is
``R_leg = M·R_0·Rx(θ1)·Ry(θ2)``. Jacobians are taken by the local variables
``z = [ξ (6), A0_i (3), B_i (3), qoff_i (1), x_i (k), δ0 (3)]`` (``δ0`` the body perturbation of
``R_0``), then scattered into the geometry's columns (:func:`scatter`).
"""
import numpy as np

from gcal.factors._custom import geometry_columns
from gcal.model.lie import base_frame, normalize, rot_x, rot_y, skew


def _outer(a, b):
    return a[..., :, None] * b[..., None, :]


def rod_frame(world_R_ee, world_t_ee, g, layout, leg, jacobians=True, orientation=False):
    """The angles ``θ`` ``(n, 2)`` of leg ``leg``'s (0-based) U-joint at poses ``(n, 3, 3)``, ``(n, 3)``.

    Returns ``(θ, J_θ (n, 2, Z), R_leg (n, 3, 3), J_δ (n, 3, Z))``: ``J_θ`` and, with ``orientation``,
    ``R_leg`` and the Jacobian of its body perturbation ``R_leg·Exp(δ)`` (else None), by ``z`` above.
    """
    legs = layout.leg_type
    R0, _ = base_frame(layout.base_points(g))
    A0, x = layout.base_points(g)[leg:leg + 1], layout.leg_parameters(g)[leg:leg + 1]
    qoff, b = layout.offsets(g)[leg:leg + 1], layout.platform_points(g)[leg]
    p = world_R_ee @ b + world_t_ee
    Hq, Hf, Hm = [], [], []
    q = legs.reading(A0, x, qoff, p[:, None], Hq)
    centre = A0 + legs.attachment(x, q + qoff, Hf)
    M = legs.joint_axes(x, q, Hm)[:, 0]
    d, J_d = normalize(p - centre[:, 0])
    P = np.swapaxes(M @ R0, -1, -2)                      # (M·R_0)ᵀ
    d0 = np.einsum("nij,nj->ni", P, d)
    theta = np.stack([np.arctan2(-d0[:, 1], d0[:, 2]), np.arcsin(np.clip(d0[:, 0], -1.0, 1.0))], axis=-1)
    if not jacobians:
        return theta, None, (M @ R0 @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1])) if orientation else None, None
    (a_p, a_A, a_x), (f_s, f_x), (w_q, w_x) = ([h[:, 0] for h in H] for H in (Hq, Hf, Hm))
    n, k = theta.shape[0], x.shape[1]
    d_theta_d0 = np.zeros((n, 2, 3))
    r2 = d0[:, 1] ** 2 + d0[:, 2] ** 2
    d_theta_d0[:, 0, 1] = -d0[:, 2] / r2
    d_theta_d0[:, 0, 2] = d0[:, 1] / r2
    d_theta_d0[:, 1, 0] = 1.0 / np.sqrt(np.maximum(1.0 - d0[:, 0] ** 2, 1e-300))
    G, Om = P @ J_d, P @ skew(d)                         # d0 by p − C; by a base-frame rotation of the axes
    dp = _pose_point(world_R_ee, b)
    ds = np.concatenate([np.einsum("ni,nij->nj", a_p, dp), a_A, np.einsum("ni,nij->nj", a_p, world_R_ee),
                         np.zeros((n, 1)), a_x, np.zeros((n, 3))], axis=-1)   # ds/dz (n, Z): s ignores qoff
    dq = ds.copy()
    dq[:, 12] = -1.0                                      # q = s − qoff
    d_direct = np.concatenate([G @ dp, -G, G @ world_R_ee, np.zeros((n, 3, 1)), -G @ f_x + Om @ w_x, skew(d0)],
                              axis=-1)
    c_s = -np.einsum("nij,nj->ni", G, f_s)               # d0 by s, through the centre C(s)
    c_q = np.einsum("nij,nj->ni", Om, w_q)               # d0 by q, through the axes M(q)
    d_d0 = d_direct + _outer(c_s, ds) + _outer(c_q, dq)
    J_theta = d_theta_d0 @ d_d0
    if not orientation:
        return theta, J_theta, None, None
    Rx, Ry = rot_x(theta[:, 0]), rot_y(theta[:, 1])
    R_leg = M @ R0 @ Rx @ Ry
    M1 = np.stack([np.swapaxes(Ry, -1, -2)[:, :, 0], np.broadcast_to([0.0, 1.0, 0.0], (n, 3))], axis=-1)
    R_legT = np.swapaxes(R_leg, -1, -2)
    J_delta = M1 @ J_theta + _outer(np.einsum("nij,nj->ni", R_legT, w_q), dq)
    J_delta[:, :, 13:13 + k] += R_legT @ w_x
    J_delta[:, :, -3:] += np.swapaxes(Rx @ Ry, -1, -2)
    return theta, J_theta, R_leg, J_delta


def _pose_point(world_R_ee, b):
    """``dp/dξ`` ``(n, 3, 6)`` of ``p = R·b + t``: ``[−R[b]×, R]``."""
    return np.concatenate([-world_R_ee @ skew(b), world_R_ee], axis=-1)


def scatter(J, leg, layout, g):
    """``(H_pose (n, m, 6), H_geom (n, m, P))`` of a Jacobian ``J`` ``(n, m, Z)`` by ``z`` of leg ``leg`` (0-based)."""
    n, m, _ = J.shape
    k = len(layout.leg_type.extra)
    H_geom = geometry_columns(m, n, layout.size)
    H_geom[:, :, layout.base_slice(leg)] += J[:, :, 6:9]
    H_geom[:, :, layout.platform_slice(leg)] += J[:, :, 9:12]
    H_geom[:, :, layout.offset_index(leg)] += J[:, :, 12]
    for j in range(k):
        H_geom[:, :, layout.leg_parameter_index(j, leg)] += J[:, :, 13 + j]
    _, D = base_frame(layout.base_points(g))
    d_frame = J[:, :, -3:] @ D
    for j, frame_leg in enumerate(layout.frame_legs):
        H_geom[:, :, layout.base_slice(frame_leg)] += d_frame[:, :, 3 * j:3 * j + 3]
    return J[:, :, :6].copy(), H_geom


def joint_angles(world_R_ee, world_t_ee, g, layout, leg, jacobians=True):
    """``(θ (n, 2), H_pose (n, 2, 6), H_geom (n, 2, P))`` of leg ``leg``'s (0-based) moving U-joint."""
    theta, J, _, _ = rod_frame(world_R_ee, world_t_ee, g, layout, leg, jacobians)
    return (theta, *scatter(J, leg, layout, g)) if jacobians else (theta, None, None)


def robot_rod_frame(robot, world_R_ee, world_t_ee, leg):
    """``(θ (n, 2), R_leg (n, 3, 3))`` of leg ``leg``'s (0-based) base-side U-joint on ``robot``, any leg type."""
    layout = robot.layout()
    theta, _, R_leg, _ = rod_frame(world_R_ee, world_t_ee, robot.vector(layout), layout, leg, jacobians=False,
                                   orientation=True)
    return theta, R_leg


def lay_rod(robot, leg, s, theta):
    """``(T·B (n, 3), R_leg (n, 3, 3))``: leg ``leg`` (0-based) at actuated coordinates ``s`` ``(n,)`` with U-joint
    angles ``θ`` ``(n, 2)``: ``A(s) + ℓ(s)·M(s − qoff)·R_0·Rx(θ1)·Ry(θ2)·e_z``."""
    legs, i = robot.leg_type, leg
    A0, x, s = robot.base[i:i + 1], robot.leg_parameters[i:i + 1], np.asarray(s, dtype=float)[:, None]
    R_leg = legs.joint_axes(x, s - robot.offsets[i])[:, 0] @ base_frame(robot.base)[0] @ rot_x(theta[:, 0]) \
        @ rot_y(theta[:, 1])
    return (A0 + legs.attachment(x, s))[:, 0] + legs.rod(x, s) * R_leg[:, :, 2], R_leg
