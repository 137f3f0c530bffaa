"""Small vectorised SO(3) and SE(3) helpers (numpy), shared by the factors and kinematics.

All functions accept a leading batch shape: vectors are ``(..., 3)``,
rotations ``(..., 3, 3)``. Perturbations are on the right, ``R·Exp(ω)``, the
convention of GTSAM's ``Rot3``/``Pose3`` retraction (tangent order ``[ω, v]``).
"""
from dataclasses import dataclass, field

import numpy as np

_SMALL = 1e-10


def skew(w):
    """``(..., 3) -> (..., 3, 3)`` with ``skew(w) @ x == cross(w, x)``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def expmap(w):
    """Rodrigues' formula, ``(..., 3) -> (..., 3, 3)``: ``Exp(ω) = (1 − bθ²)·I + a·[ω]× + b·ωωᵀ``.

    Written out entry by entry (no skew matrices, no batched products): the
    LM's retraction and the DKM's Newton steps call it for every pose.
    """
    w = np.asarray(w, dtype=float)
    theta2 = np.einsum("...i,...i->...", w, w)
    theta = np.sqrt(theta2)
    small = theta < _SMALL
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    w0, w1, w2 = w[..., 0], w[..., 1], w[..., 2]
    c, bw0, bw1 = 1.0 - b * theta2, b * w0, b * w1
    E = np.empty(w.shape[:-1] + (3, 3))
    E[..., 0, 0], E[..., 1, 1], E[..., 2, 2] = c + bw0 * w0, c + bw1 * w1, c + b * w2 * w2
    E[..., 0, 1], E[..., 1, 0] = bw0 * w1 - a * w2, bw0 * w1 + a * w2
    E[..., 0, 2], E[..., 2, 0] = bw0 * w2 + a * w1, bw0 * w2 - a * w1
    E[..., 1, 2], E[..., 2, 1] = bw1 * w2 - a * w0, bw1 * w2 + a * w0
    return E


def logmap(R):
    """Inverse of :func:`expmap` for rotation angles below π, ``(..., 3, 3) -> (..., 3)``."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    small = theta < 1e-6
    sin = np.sin(np.where(small, 1.0, theta))
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * sin))
    return scale[..., None] * vee


def right_jacobian(w):
    """``Jr(ω)`` of SO(3): ``Exp(ω + δ) ≈ Exp(ω)·Exp(Jr(ω)·δ)``, ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = theta < 1e-5
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) - a * K + b * (K @ K)


def right_jacobian_inverse(w):
    """``Jr⁻¹(ω)``: ``Log(Exp(ω)·Exp(δ)) ≈ ω + Jr⁻¹(ω)·δ``, shape ``(..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = theta < 1e-5
    safe = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + theta**2 / 720.0,
                 1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    return np.eye(3) + 0.5 * K + c * (K @ K)


def wrap_angle(a):
    """Angles to ``(−π, π]``."""
    w = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return np.where(w <= -np.pi, w + 2.0 * np.pi, w)   # a just above π: the mod rounds to 2π, giving −π


def rot_x(angle):
    """Rotations about x, ``(...) -> (..., 3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    out[..., 0, 0] = 1.0
    out[..., 1, 1] = c
    out[..., 1, 2] = -s
    out[..., 2, 1] = s
    out[..., 2, 2] = c
    return out


def rot_y(angle):
    """Rotations about y, ``(...) -> (..., 3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    out[..., 1, 1] = 1.0
    out[..., 0, 0] = c
    out[..., 0, 2] = s
    out[..., 2, 0] = -s
    out[..., 2, 2] = c
    return out


def normalize(v):
    """Unit vector and its Jacobian ``d(v/|v|)/dv = (I − n nᵀ)/|v|``."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    n = v / norm
    J = (np.eye(3) - n[..., :, None] * n[..., None, :]) / norm[..., None]
    return n, J


def quaternion_to_matrix(wxyz: np.ndarray) -> np.ndarray:
    """``(n, 4)`` unit quaternions (w, x, y, z) → ``(n, 3, 3)``."""
    w, x, y, z = np.moveaxis(np.asarray(wxyz, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quaternion(world_R_ee: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` rotations → ``(n, 4)`` unit quaternions ``(w, x, y, z)``, ``w ≥ 0`` (``q``, ``−q``: one rotation).

    Vectorised Shepperd's method: each rotation uses the largest of
    ``1 + trace``, ``1 + 2R_xx − trace``, … so that the square root never
    loses precision (the same quaternion as ``gtsam.Rot3.toQuaternion``).
    """
    R = np.asarray(world_R_ee, dtype=float)
    d = np.stack([R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2], R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=-1)
    case = np.argmax(d * np.array([1.0, 2.0, 2.0, 2.0]) - np.array([0.0, 1.0, 1.0, 1.0]) * d[:, :1], axis=1)
    out = np.empty((R.shape[0], 4))
    m = lambda i, j: R[:, i, j]
    cases = [
        lambda: (1 + d[:, 0], m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)),
        lambda: (m(2, 1) - m(1, 2), 1 + 2 * m(0, 0) - d[:, 0], m(0, 1) + m(1, 0), m(0, 2) + m(2, 0)),
        lambda: (m(0, 2) - m(2, 0), m(0, 1) + m(1, 0), 1 + 2 * m(1, 1) - d[:, 0], m(1, 2) + m(2, 1)),
        lambda: (m(1, 0) - m(0, 1), m(0, 2) + m(2, 0), m(1, 2) + m(2, 1), 1 + 2 * m(2, 2) - d[:, 0]),
    ]
    for c, terms in enumerate(cases):
        rows = case == c
        if rows.any():
            q = np.stack(terms(), axis=-1)[rows]
            out[rows] = q / (2.0 * np.sqrt(q[:, c:c + 1]))
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out * np.where(out[:, :1] < 0, -1.0, 1.0)


def base_frame(base_p_a):
    """``R_0`` of docs/model.md (frames) from ``A1, A2, An`` (the last row) and the Jacobian of its body perturbation.

    Returns ``(R0, D)``: ``R0`` ``(3, 3)``; ``D`` ``(3, 9)`` maps
    ``[dA1, dA2, dAn]`` to ``δ`` with ``R0(A + dA) ≈ R0·Exp(δ)``.
    """
    A1, A2, A6 = base_p_a[0], base_p_a[1], base_p_a[-1]
    x, Jx = normalize(A2 - A1)
    a6 = A6 - A1
    z, Jz = normalize(np.cross(x, a6))
    y = np.cross(z, x)
    I, O = np.eye(3), np.zeros((3, 3))
    dx = np.hstack([-Jx, Jx, O])
    dw = -skew(a6) @ dx + skew(x) @ np.hstack([-I, O, I])
    dz = Jz @ dw
    dy = -skew(x) @ dz + skew(z) @ dx
    D = np.vstack([z @ dy, x @ dz, y @ dx])
    return np.column_stack([x, y, z]), D


def identity():
    """``(R (3, 3), t (3,))`` of the identity transform."""
    return np.eye(3), np.zeros(3)


@dataclass(frozen=True)
class Frames:
    """The instrument frame and the target frame: ``instrument_T_base`` and ``ee_T_target``.

    Used for the chart origins of a problem (the frames at ``δ = 0``) and for
    the true frames of a simulation. ``instrument_R_base``,
    ``instrument_t_base``: a point ``p`` of ``F_-1`` is measured as ``R·p + t``.
    ``ee_R_target``, ``ee_t_target``: the measured target frame in ``F_E``
    (identity when the measured pose is that of ``F_E`` itself). Metres.
    """

    instrument_R_base: np.ndarray = field(default_factory=lambda: np.eye(3))   # (3, 3)
    instrument_t_base: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) m
    ee_R_target: np.ndarray = field(default_factory=lambda: np.eye(3))         # (3, 3)
    ee_t_target: np.ndarray = field(default_factory=lambda: np.zeros(3))        # (3,) m


def chart(R0, t0, delta):
    """``T(δ) = (R0·Exp(ω), t0 + R0·v)`` and its Jacobian.

    Returns ``(R (3, 3), t (3,), C (6, 6))`` with ``C`` mapping ``dδ`` to the
    body perturbation of ``T(δ)``: ``T(δ + dδ) ≈ T(δ)·Exp(C·dδ)`` (tangent
    ``[ω, v]``), ``C = diag(Jr(ω), Exp(ω)ᵀ)``.
    """
    delta = np.asarray(delta, dtype=float)
    E = expmap(delta[:3])
    C = np.zeros((6, 6))
    C[:3, :3] = right_jacobian(delta[:3])
    C[3:, 3:] = E.T
    return R0 @ E, t0 + R0 @ delta[3:], C


def adjoint(R, t):
    """``Ad_T`` of ``T = (R, t)`` in tangent order ``[ω, v]``: ``T·Exp(ξ)·T⁻¹ = Exp(Ad_T·ξ)``; batched."""
    R = np.asarray(R, dtype=float)
    out = np.zeros(R.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., 3:, :3] = skew(t) @ R
    return out


def inverse(R, t):
    """``T⁻¹`` of ``T = (R, t)``, batched: ``(Rᵀ, −Rᵀ·t)``."""
    RT = np.swapaxes(R, -1, -2)
    return RT, -np.einsum("...ij,...j->...i", RT, t)
