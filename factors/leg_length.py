"""Leg-length factor, eq. 1: ``‖A_i − T_k·B_i‖ − qoff_i − q_i = 0`` for the ``L ≥ 6`` legs.

It ties each unknown platform pose ``T_k`` to the geometry; with six exact
readings it plays the part of the paper's numerical direct kinematic model
(with more, the readings over-determine the pose).
The geometry rows are the paper's eq. 8.
"""
import numpy as np

from gcal.factors._custom import custom_factor, geometry_columns, pose_arrays


def predict_leg_readings(world_R_ee, world_t_ee, base_p_a, ee_p_b, offset, H=None):
    """Predicted readings ``q_i = ‖A_i − R·B_i − t‖ − qoff_i``, shape ``(n, L)``.

    ``world_R_ee`` ``(n, 3, 3)``, ``world_t_ee`` ``(n, 3)``, ``base_p_a`` and
    ``ee_p_b`` ``(L, 3)``, ``offset`` ``(L,)``. If ``H`` is a list it receives
    ``[dq/dξ (n, L, 6), dq_i/dA_i (n, L, 3), dq_i/dB_i (n, L, 3)]``;
    ``dq_i/dqoff_i = −1``.
    """
    p = np.swapaxes(world_R_ee @ np.asarray(ee_p_b).T, 1, 2) + world_t_ee[:, None, :]
    v = base_p_a - p
    length = np.sqrt(np.einsum("nli,nli->nl", v, v))
    if H is not None:
        u = v / length[..., None]
        uR = u @ world_R_ee
        d_xi = np.concatenate([np.cross(uR, ee_p_b), -uR], axis=-1)       # uᵀR[b]× = (Rᵀu × b)ᵀ
        H[:] = [d_xi, u, -uR]
    return length - offset


def residual_leg_readings(world_R_ee, world_t_ee, g, layout, q):
    """Error ``(n, L)`` = predicted − measured readings, with ``H_pose`` and ``H_geom`` (eq. 8)."""
    H = []
    e = predict_leg_readings(world_R_ee, world_t_ee, layout.base_points(g), layout.platform_points(g),
                             layout.offsets(g), H) - q
    d_xi, d_a, d_b = H
    H_geom = geometry_columns(layout.n_legs, e.shape[0], layout.size)
    for i in range(layout.n_legs):
        H_geom[:, i, layout.base_slice(i)] = d_a[:, i]
        H_geom[:, i, layout.platform_slice(i)] = d_b[:, i]
        H_geom[:, i, layout.offset_index(i)] = -1.0
    return e, d_xi, H_geom


def make_leg_length_factor(pose_key, geometry_key, q, layout, noise_model):
    """Factor on (``Pose3``, geometry ``Vector``) for one configuration's readings ``q`` ``(L,)``."""
    q = np.asarray(q, dtype=float)[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose, H_geom = residual_leg_readings(R, t, values.atVector(geometry_key), layout, q)
        return e, (H_pose, H_geom)

    return custom_factor(noise_model, (pose_key, geometry_key), evaluate)
