"""Locked passive joint factors, §4.4 (eqs. 18–22).

Within one lock set the locked joint keeps its orientation. Instead of the
paper's pairwise differences ``y^a − y^b`` (eqs. 21–22), every configuration
of the set is tied to one shared unknown per set, which is eliminated like a
pose: the same constraint with a sparse graph.

- U-joint ``i`` locked: the U-joint angles ``[θ1, θ2]`` of leg ``i`` (its
  direction in ``F_0``) equal a shared ``Vector2`` (2 equations).
- S-joint ``i`` locked: the leg-``i`` body orientation relative to ``F_E``,
  ``R_legᵀ·R_k`` with ``R_leg = R_0·Rx(θ1)·Ry(θ2)``, equals a shared ``Rot3``
  (3 equations, ``Log(R_setᵀ·R_legᵀ·R_k)``).
"""
import numpy as np

from gcal.factors import keys
from gcal.factors._custom import custom_factor, pose_arrays, wrap_angle
from gcal.factors.measurement import Block, Measurement, NoiseKey, diagonal
from gcal.factors.encoders import predict_ujoint_angles, ujoint_geometry_jacobian
from gcal.factors.rod_frame import joint_angles, rod_frame, scatter
from gcal.model.lie import base_frame, logmap, right_jacobian_inverse, rot_x, rot_y


def residual_locked_ujoint(world_R_ee, world_t_ee, g, layout, leg, set_theta):
    """Error ``(n, 2)`` = angles of U-joint ``leg`` (1-based) − ``set_theta`` ``(n, 2)``.

    Returns ``(e, H_pose (n, 2, 6), H_geom (n, 2, P), H_set (n, 2, 2))``.
    """
    if not layout.leg_type.fixed_base_joint:
        theta, H_pose, H_geom = joint_angles(world_R_ee, world_t_ee, g, layout, leg - 1)
        return wrap_angle(theta - set_theta), H_pose, H_geom, -np.broadcast_to(np.eye(2), (theta.shape[0], 2, 2))
    base = layout.base_points(g)
    R0, D = base_frame(base)
    H = []
    theta = predict_ujoint_angles(world_R_ee, world_t_ee, base[leg - 1], layout.platform_points(g)[leg - 1], R0, H)
    H_set = np.broadcast_to(-np.eye(2), (theta.shape[0], 2, 2)).copy()
    return wrap_angle(theta - set_theta), H[0], ujoint_geometry_jacobian(H, leg - 1, D, layout), H_set


def predict_sjoint_rotation(world_R_ee, world_t_ee, base_p_a, ee_p_b, base_R0, H=None):
    """Relative rotation ``R_legᵀ·R_k`` of one S-joint, ``(n, 3, 3)``.

    ``H`` receives the Jacobians of ``δ_leg`` (``R_leg·Exp(δ_leg)``):
    ``[d/dξ, d/dA, d/dB, d/dδ0]``, each ``(n, 3, ·)``.
    """
    H_theta = []
    theta = predict_ujoint_angles(world_R_ee, world_t_ee, base_p_a, ee_p_b, base_R0, H_theta)
    Rx, Ry = rot_x(theta[:, 0]), rot_y(theta[:, 1])
    R_leg = base_R0 @ Rx @ Ry
    if H is not None:
        M1 = np.stack([np.swapaxes(Ry, -1, -2)[:, :, 0], np.broadcast_to([0.0, 1.0, 0.0], theta.shape[:1] + (3,))],
                      axis=-1)                                   # [Ryᵀe_x, e_y], (n, 3, 2)
        M0 = np.swapaxes(Rx @ Ry, -1, -2)                          # (RxRy)ᵀ
        d_xi, d_a, d_b, d_delta0 = H_theta
        H[:] = [M1 @ d_xi, M1 @ d_a, M1 @ d_b, M0 + M1 @ d_delta0]
    return np.swapaxes(R_leg, -1, -2) @ world_R_ee


def residual_locked_sjoint(world_R_ee, world_t_ee, g, layout, leg, set_R):
    """Error ``(n, 3)`` = ``Log(R_setᵀ·R_legᵀ·R_k)`` for S-joint ``leg`` (1-based).

    ``set_R`` ``(n, 3, 3)``. Returns ``(e, H_pose (n, 3, 6), H_geom (n, 3, P), H_set (n, 3, 3))``.
    """
    if not layout.leg_type.fixed_base_joint:
        return _moving_sjoint(world_R_ee, world_t_ee, g, layout, leg, set_R)
    base = layout.base_points(g)
    R0, D = base_frame(base)
    H = []
    R_rel = predict_sjoint_rotation(world_R_ee, world_t_ee, base[leg - 1], layout.platform_points(g)[leg - 1], R0, H)
    E = np.swapaxes(set_R, -1, -2) @ R_rel
    e = logmap(E)
    Jinv = right_jacobian_inverse(e)
    R_relT = np.swapaxes(R_rel, -1, -2)
    # Body perturbation of E: φ = ω_k − R_relᵀ·δ_leg − Eᵀ·ω_set.
    H_pose = -R_relT @ H[0]
    H_pose[:, :, :3] += np.eye(3)
    H_leg = [None, -R_relT @ H[1], -R_relT @ H[2], -R_relT @ H[3]]
    H_geom = ujoint_geometry_jacobian(H_leg, leg - 1, D, layout)
    return e, Jinv @ H_pose, Jinv @ H_geom, -Jinv @ np.swapaxes(E, -1, -2)


def _moving_sjoint(world_R_ee, world_t_ee, g, layout, leg, set_R):
    """:func:`residual_locked_sjoint` for a leg whose U-joint the actuator moves (:mod:`gcal.factors.rod_frame`)."""
    _, _, R_leg, J_delta = rod_frame(world_R_ee, world_t_ee, g, layout, leg - 1, orientation=True)
    R_rel = np.swapaxes(R_leg, -1, -2) @ world_R_ee
    E = np.swapaxes(set_R, -1, -2) @ R_rel
    e = logmap(E)
    Jinv = right_jacobian_inverse(e)
    H_pose, H_geom = scatter(-np.swapaxes(R_rel, -1, -2) @ J_delta, leg - 1, layout, g)
    H_pose[:, :, :3] += np.eye(3)
    return e, Jinv @ H_pose, Jinv @ H_geom, -Jinv @ np.swapaxes(E, -1, -2)


def make_locked_ujoint_factor(pose_key, geometry_key, set_key, leg, layout, noise_model):
    """Factor on (``Pose3``, geometry, shared ``Vector2`` of the lock set)."""
    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        set_theta = np.asarray(values.atVector(set_key))[None]
        e, *H = residual_locked_ujoint(R, t, values.atVector(geometry_key), layout, leg, set_theta)
        return e, H

    return custom_factor(noise_model, (pose_key, geometry_key, set_key), evaluate)


def make_locked_sjoint_factor(pose_key, geometry_key, set_key, leg, layout, noise_model):
    """Factor on (``Pose3``, geometry, shared ``Rot3`` of the lock set)."""
    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        set_R = values.atRot3(set_key).matrix()[None]
        e, *H = residual_locked_sjoint(R, t, values.atVector(geometry_key), layout, leg, set_R)
        return e, H

    return custom_factor(noise_model, (pose_key, geometry_key, set_key), evaluate)


def lock_dimension(joint: str) -> int:
    """Equations per configuration of a locked ``"U"`` (2) or ``"S"`` (3) joint."""
    return 2 if joint == "U" else 3


class LockedJoint(Measurement):
    """Lock sets: the columns ``lock`` (``U3``, ``S5``) and ``lock_set`` (an integer), read by the campaign itself.

    A set of ``m`` configurations adds ``d·m`` residuals and one shared
    unknown of dimension ``d`` (2 for a U-joint, 3 for an S-joint).
    """

    def row_mask(self, campaign):
        return campaign.lock_set >= 0

    def sigma_columns(self, n_legs):
        return ()               # a lock is no reading: its σ is --noise lock

    def equations_per_configuration(self, spec):
        return sum(lock_dimension(label[0]) for label in spec.locked) / len(spec.locked)

    def equations(self, campaign):
        eq = np.zeros(campaign.n, dtype=int)
        for joint, _, rows in campaign.lock_sets().values():
            eq[rows[1:]] = lock_dimension(joint)     # the first row of a set fixes its shared unknown
        return eq

    def describe(self, campaign):
        rows = np.flatnonzero(self.row_mask(campaign))
        return "locked " + ",".join(sorted({campaign.lock[k] for k in rows})) if rows.size else None

    def blocks(self, problem, state):
        R, t, g, lay, out = state.world_R_ee, state.world_t_ee, state.g, problem.layout, []
        for s, (joint, leg, rows) in problem.lock_sets.items():
            if joint == "U":
                e, Hp, Hg, Hl = residual_locked_ujoint(R[rows], t[rows], g, lay, leg, state.lock_theta[s][None])
            else:
                e, Hp, Hg, Hl = residual_locked_sjoint(R[rows], t[rows], g, lay, leg, state.lock_R[s][None])
            out.append(Block(self.name, rows, e, Hp, Hg, problem.noise.lock, s, Hl))
        return out

    def factors(self, problem):
        out = []
        for s, (joint, leg, rows) in problem.lock_sets.items():
            make = make_locked_ujoint_factor if joint == "U" else make_locked_sjoint_factor
            model = diagonal(np.full(lock_dimension(joint), problem.noise.lock))
            out += [make(keys.pose(k), keys.GEOMETRY, keys.lock_set(s), leg, problem.layout, model) for k in rows]
        return out

    def initial_values(self, lock_sets, world_R_ee, world_t_ee, robot):
        """``({set: θ (2,)}, {set: R (3, 3)})``: each set's shared unknown from the poses of its rows on ``robot``."""
        if not robot.leg_type.fixed_base_joint:
            return _moving_initial_values(lock_sets, world_R_ee, world_t_ee, robot)
        R0, _ = base_frame(robot.base)
        theta, rot = {}, {}
        for s, (joint, leg, rows) in lock_sets.items():
            args = (world_R_ee[rows], world_t_ee[rows], robot.base[leg - 1], robot.platform[leg - 1], R0)
            if joint == "U":
                theta[s] = predict_ujoint_angles(*args).mean(axis=0)
            else:
                rot[s] = predict_sjoint_rotation(*args)[0]
        return theta, rot


def _moving_initial_values(lock_sets, world_R_ee, world_t_ee, robot):
    """:meth:`LockedJoint.initial_values` for legs whose U-joint the actuator moves."""
    layout = robot.layout()
    g, theta, rot = robot.vector(layout), {}, {}
    for s, (joint, leg, rows) in lock_sets.items():
        angles, _, R_leg, _ = rod_frame(world_R_ee[rows], world_t_ee[rows], g, layout, leg - 1, jacobians=False,
                                        orientation=joint == "S")
        if joint == "U":
            theta[s] = angles.mean(axis=0)
        else:
            rot[s] = (np.swapaxes(R_leg, -1, -2) @ world_R_ee[rows])[0]
    return theta, rot


MEASUREMENT = LockedJoint(
    name="lock", field=None, columns=("lock", "lock_set"), units="", bound=2**31 - 1,
    noise=(NoiseKey("lock", 1e-6, "rad", "play of a locked passive joint"),), methods=(("locked", "4.4"),),
    label="locked joints", display_units="µrad", display_scale=1e6, column_rank=4)
