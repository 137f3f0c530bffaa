"""``ups``: the Stewart-Gough leg. A U-joint fixed on the base at ``A_i``, a prismatic actuator, an S-joint at ``B_i``.

``A_i(s) = A0_i`` (no motion of the base-side point), ``ℓ_i(s) = s = q_i + qoff_i``: the closure is the
leg-length equation ``‖A_i − T·B_i‖ = q_i + qoff_i``. No parameters beyond ``A_i``, ``B_i``, ``qoff_i``.
The inverse kinematics has one branch (a length is positive).
"""
import numpy as np

from gcal.model.legs.leg_type import Joint, LegType


class Ups(LegType):
    name = "ups"
    title = "U-joint on the base, prismatic leg of variable length, S-joint on the platform (Stewart-Gough)"
    actuator = "prismatic"
    extra = ()
    joints = (Joint("U", "A", False), Joint("S", "B", False))
    coordinate = "leg length"
    range_key = "leg_length"

    def attachment(self, x, s, H=None):
        f = np.zeros(np.shape(s) + (3,))
        if H is not None:
            H[:] = [np.zeros_like(f), np.zeros(np.shape(s) + (3, 0))]
        return f

    def rod(self, x, s, H=None):
        s = np.asarray(s, dtype=float)
        if H is not None:
            H[:] = [np.ones_like(s), np.zeros(s.shape + (0,))]
        return s

    def stroke(self, A0, x, p):
        """``s = ‖A0 − p‖``, the leg length."""
        return np.linalg.norm(A0 - p, axis=-1)


UPS = Ups()
