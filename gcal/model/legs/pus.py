"""``pus``: a carriage on a straight rail, a rod of fixed length between a U-joint on the carriage and an S-joint.

``A_i(s) = A0_i + s·u_i`` with ``s = q_i + qoff_i`` the carriage's position along the unit rail direction
``u_i = (cos el_i·cos az_i, cos el_i·sin az_i, sin el_i)`` (azimuth ``az<i>`` and elevation ``el<i>``, rad:
two angles, the minimal chart of a direction, singular only for a vertical rail), and ``ℓ_i = rod<i>``.
This covers 6-PUS and 6-PSS robots (hexaglides, many positioning hexapods). ``A0_i`` and ``qoff_i`` move the
carriage along the rail alike: one combination of them per leg is not identifiable, whatever is measured.

Branch of the inverse kinematics: the carriage is on the ``−u_i`` side of the foot of the perpendicular
from ``T·B_i`` to the rail, ``s = u_i·(p − A0_i) − √(ℓ_i² − d_i²)`` with ``d_i`` the joint's distance from
the rail. The other branch is the same robot with ``u_i`` reversed.
"""
import numpy as np

from gcal.model.legs.leg_type import (MOVING_U, ROD, LegType, direction, direction_angles, direction_from_file,
                                      fixed_rod)


class Pus(LegType):
    name = "pus"
    title = "carriage on a straight rail, U-joint on the carriage, rod of fixed length, S-joint on the platform"
    actuator = "prismatic"
    extra = direction_angles("the rail direction u_i") + (ROD,)
    joints = MOVING_U
    coordinate = "carriage position"
    file_keys = (("rail", 3), ("rod", 1))

    def from_file(self, values):
        return np.column_stack([direction_from_file(values["rail"], "rail"), values["rod"][:, 0]])

    def to_file(self, x):
        return {"rail": direction(x[:, 0], x[:, 1]), "rod": x[:, 2:3]}

    def check(self, x):
        if np.any(x[:, 2] <= 0):
            return f"'rod' entry {int(np.argmin(x[:, 2])) + 1} must be a positive length"
        return None

    def attachment(self, x, s, H=None):
        Hu = [] if H is not None else None
        u = direction(x[:, 0], x[:, 1], Hu)                    # (L, 3)
        s = np.asarray(s, dtype=float)
        f = s[..., None] * u
        if H is not None:
            d_x = np.zeros(s.shape + (3, 3))
            d_x[..., :2] = s[..., None, None] * Hu[0]
            H[:] = [np.broadcast_to(u, f.shape), d_x]
        return f

    def rod(self, x, s, H=None):
        return fixed_rod(x, s, 2, H)

    def stroke(self, A0, x, p):
        """``s = u·(p − A0) − √(ℓ² − d²)``: the carriage behind the joint's foot on the rail (module docstring)."""
        u = direction(x[:, 0], x[:, 1])
        w = p - A0
        along = np.einsum("...i,...i->...", w, u)
        disc = x[:, 2] ** 2 - (np.einsum("...i,...i->...", w, w) - along ** 2)
        with np.errstate(invalid="ignore"):
            return np.where(disc >= 0, along - np.sqrt(np.maximum(disc, 0.0)), np.nan)


PUS = Pus()
