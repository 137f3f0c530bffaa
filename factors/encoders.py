"""U-joint encoder factor, §4.5: absolute angles ``θ1, θ2`` of chosen U-joints.

Spec §3: ``d = (T_k·B_i − A_i)/l_i``, ``d0 = R_0ᵀ d``,
``θ1 = atan2(−d0_y, d0_z)``, ``θ2 = asin(d0_x)``, so ``d0 = Rx(θ1)·Ry(θ2)·e_z``.
``R_0`` is built from ``A1, A2, An`` (``n`` legs), so those parameters enter every angle.
"""
import numpy as np

from gcal.factors._custom import custom_factor, geometry_columns, pose_arrays, wrap_angle
from gcal.lie import base_frame, normalize, skew


def predict_ujoint_angles(world_R_ee, world_t_ee, base_p_a, ee_p_b, base_R0, H=None):
    """``(n, 2)`` angles ``[θ1, θ2]`` of one U-joint.

    ``base_p_a``, ``ee_p_b``: ``(3,)`` centres of that leg; ``base_R0`` ``(3, 3)``.
    ``H`` receives ``[dθ/dξ (n, 2, 6), dθ/dA (n, 2, 3), dθ/dB (n, 2, 3),
    dθ/dδ0 (n, 2, 3)]`` with ``δ0`` the body perturbation ``R_0·Exp(δ0)``.
    """
    p = world_R_ee @ ee_p_b + world_t_ee
    d, J_d = normalize(p - base_p_a)
    d0 = d @ base_R0                                   # R_0ᵀ d, (n, 3)
    theta = np.stack([np.arctan2(-d0[:, 1], d0[:, 2]), np.arcsin(np.clip(d0[:, 0], -1.0, 1.0))], axis=-1)
    if H is not None:
        n = d0.shape[0]
        d_theta_d0 = np.zeros((n, 2, 3))
        r2 = d0[:, 1] ** 2 + d0[:, 2] ** 2
        d_theta_d0[:, 0, 1] = -d0[:, 2] / r2
        d_theta_d0[:, 0, 2] = d0[:, 1] / r2
        d_theta_d0[:, 1, 0] = 1.0 / np.sqrt(np.maximum(1.0 - d0[:, 0] ** 2, 1e-300))
        d_theta_dp = d_theta_d0 @ base_R0.T @ J_d      # (n, 2, 3)
        d_p_dxi = np.concatenate([-world_R_ee @ skew(ee_p_b), world_R_ee], axis=-1)
        H[:] = [d_theta_dp @ d_p_dxi, -d_theta_dp, d_theta_dp @ world_R_ee, d_theta_d0 @ skew(d0)]
    return theta


def ujoint_geometry_jacobian(H, leg, frame_D, layout):
    """Scatter the ``A``, ``B`` and ``δ0`` Jacobians of one leg's angles into ``(n, m, P)``."""
    _, d_a, d_b, d_delta0 = H
    H_geom = geometry_columns(d_a.shape[1], d_a.shape[0], layout.size)
    H_geom[:, :, layout.base_slice(leg)] += d_a
    H_geom[:, :, layout.platform_slice(leg)] += d_b
    d_frame = d_delta0 @ frame_D                       # (n, m, 9) over A1, A2, An
    for j, frame_leg in enumerate(layout.frame_legs):
        H_geom[:, :, layout.base_slice(frame_leg)] += d_frame[:, :, 3 * j:3 * j + 3]
    return H_geom


def residual_encoders(world_R_ee, world_t_ee, g, layout, angles, measured):
    """Error ``(n, m)`` = predicted + zero offset − measured, for ``angles`` = [(leg, j), …] (1-based).

    Returns ``(e, H_pose (n, m, 6), H_geom (n, m, P))``.
    """
    base, platform = layout.base_points(g), layout.platform_points(g)
    R0, D = base_frame(base)
    n = world_R_ee.shape[0]
    e = np.empty((n, len(angles)))
    H_pose = np.empty((n, len(angles), 6))
    H_geom = geometry_columns(len(angles), n, layout.size)
    cache = {}
    for row, (leg, j) in enumerate(angles):
        if leg not in cache:
            H = []
            theta = predict_ujoint_angles(world_R_ee, world_t_ee, base[leg - 1], platform[leg - 1], R0, H)
            cache[leg] = theta, H, ujoint_geometry_jacobian(H, leg - 1, D, layout)
        theta, H, Hg = cache[leg]
        e[:, row] = theta[:, j - 1] - measured[:, row]
        H_pose[:, row] = H[0][:, j - 1]
        H_geom[:, row] = Hg[:, j - 1]
        k = layout.encoder_offset_index(leg, j)
        if k is not None:
            e[:, row] += g[k]
            H_geom[:, row, k] = 1.0
    return wrap_angle(e), H_pose, H_geom


def make_encoder_factor(pose_key, geometry_key, angles, measured, layout, noise_model):
    """Factor on (``Pose3``, geometry): the measured angles ``measured`` ``(m,)`` of ``angles``."""
    angles = tuple((int(leg), int(j)) for leg, j in angles)
    meas = np.asarray(measured, dtype=float)[None]

    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose, H_geom = residual_encoders(R, t, values.atVector(geometry_key), layout, angles, meas)
        return e, (H_pose, H_geom)

    return custom_factor(noise_model, (pose_key, geometry_key), evaluate)
