"""``rus``: a crank turning about a fixed axis, a rod of fixed length between a U-joint on the crank and an S-joint.

``A0_i`` is the crank's centre on its axis ``w_i = (cos el_i·cos az_i, cos el_i·sin az_i, sin el_i)``
(azimuth ``az<i>``, elevation ``el<i>``, rad), ``crank<i>`` its radius ``r_i`` and
``A_i(θ) = A0_i + r_i·(cos θ·h_i + sin θ·v_i)`` with ``θ = q_i + qoff_i``, ``h_i = (−sin az_i, cos az_i, 0)``
(horizontal, normal to the axis) and ``v_i = w_i × h_i``: θ turns the crank positively about ``w_i``, from
``h_i``; ``qoff_i`` is the reading's zero angle. ``ℓ_i = rod<i>``. This covers 6-RUS and 6-RSS robots.

Branch of the inverse kinematics: with ``d = T·B_i − A0_i``, ``a = h_i·d``, ``b = v_i·d`` and
``K = (r_i² + ‖d‖² − ℓ_i²)/(2 r_i)``, ``θ = atan2(b, a) + arccos(K/√(a² + b²))``: the crank ahead of the
joint's direction, turning positively about ``w_i``. The other branch is the same robot with ``w_i`` reversed.

The U-joint turns with the crank: its axes are ``R_0``'s turned by the reading ``q_i`` about ``w_i``,
``M_i = Exp(q_i·w_i)`` (:meth:`Rus.joint_axes`), so they are ``R_0``'s where the reading is zero.
"""
import numpy as np

from gcal.model.lie import expmap, right_jacobian
from gcal.model.legs.leg_type import (MOVING_U, ROD, LegParam, LegType, direction, direction_angles,
                                      direction_from_file, fixed_rod)


def crank_frame(az, el):
    """``h, v`` ``(L, 3)`` and their derivatives by ``az`` and ``el`` (``dh/del = 0``)."""
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    z = np.zeros_like(az)
    h = np.stack([-sa, ca, z], axis=-1)
    v = np.stack([-se * ca, -se * sa, ce], axis=-1)
    h_az = np.stack([-ca, -sa, z], axis=-1)
    v_az = np.stack([se * sa, -se * ca, z], axis=-1)
    v_el = np.stack([-ce * ca, -ce * sa, -se], axis=-1)
    return h, v, h_az, v_az, v_el


class Rus(LegType):
    name = "rus"
    title = "crank turning about a fixed axis, U-joint on the crank, rod of fixed length, S-joint on the platform"
    actuator = "revolute"
    extra = direction_angles("the crank axis w_i") + (LegParam("crank", "m", "crank radius r_i, from the axis to "
                                                               "the U-joint centre"), ROD)
    joints = MOVING_U
    coordinate = "crank angle"
    file_keys = (("axis", 3), ("crank", 1), ("rod", 1))

    def from_file(self, values):
        return np.column_stack([direction_from_file(values["axis"], "axis"), values["crank"][:, 0], values["rod"][:, 0]])

    def to_file(self, x):
        return {"axis": direction(x[:, 0], x[:, 1]), "crank": x[:, 2:3], "rod": x[:, 3:4]}

    def check(self, x):
        for j, key in ((2, "crank"), (3, "rod")):
            if np.any(x[:, j] <= 0):
                return f"{key!r} entry {int(np.argmin(x[:, j])) + 1} must be a positive length"
        return None

    def attachment(self, x, s, H=None):
        h, v, h_az, v_az, v_el = crank_frame(x[:, 0], x[:, 1])
        r = x[:, 2]
        s = np.asarray(s, dtype=float)
        c, sn = np.cos(s)[..., None], np.sin(s)[..., None]
        radial = c * h + sn * v
        f = r[:, None] * radial
        if H is not None:
            d_x = np.empty(s.shape + (3, 4))
            d_x[..., 0] = r[:, None] * (c * h_az + sn * v_az)
            d_x[..., 1] = r[:, None] * sn * v_el
            d_x[..., 2] = radial
            d_x[..., 3] = 0.0
            H[:] = [r[:, None] * (-sn * h + c * v), d_x]
        return f

    def rod(self, x, s, H=None):
        return fixed_rod(x, s, 3, H)

    def joint_axes(self, x, q, H=None):
        """``M = Exp(q·w)``: the U-joint's axes turn with the crank; ``ω_x = Jr(q·w)ᵀ·q·dw/d[az, el]``."""
        Hw = [] if H is not None else None
        w = direction(x[:, 0], x[:, 1], Hw)                    # (L, 3)
        q = np.asarray(q, dtype=float)
        phi = q[..., None] * w
        M = expmap(phi)
        if H is not None:
            d_x = np.zeros(q.shape + (3, x.shape[1]))
            d_x[..., :2] = np.swapaxes(right_jacobian(phi), -1, -2) @ (q[..., None, None] * Hw[0])
            H[:] = [np.broadcast_to(w, phi.shape), d_x]
        return M

    def stroke(self, A0, x, p):
        """``θ = atan2(b, a) + arccos(K/√(a² + b²))`` (module docstring); NaN out of reach."""
        h, v, *_ = crank_frame(x[:, 0], x[:, 1])
        r, ell = x[:, 2], x[:, 3]
        d = p - A0
        a = np.einsum("...i,...i->...", d, h)
        b = np.einsum("...i,...i->...", d, v)
        K = (r ** 2 + np.einsum("...i,...i->...", d, d) - ell ** 2) / (2.0 * r)
        rho = np.hypot(a, b)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = K / rho
            return np.where(np.abs(ratio) <= 1.0, np.arctan2(b, a) + np.arccos(np.clip(ratio, -1.0, 1.0)), np.nan)


RUS = Rus()
