"""What a leg type declares (:class:`LegType`), and the closure every type shares.

A leg ``i`` joins the base-side point ``A_i(s)`` to the platform joint
``B_i`` by a rod of length ``ℓ_i(s)``: the closure

    ‖A_i(s_i) − T·B_i‖ = ℓ_i(s_i),        s_i = q_i + qoff_i,

holds at every pose ``T``, with ``q_i`` the actuator's reading and ``s_i``
the actuated coordinate (a leg length, a carriage position or a crank angle).
Every type writes ``A_i(s) = A0_i + f(x_i, s)``, ``A0_i`` the point stored
as ``xA<i> yA<i> zA<i>``, and ``x_i`` its own per-leg parameters
(:attr:`LegType.extra`). Arrays are batched: ``s`` ``(…, L)``, ``A0`` and
``B`` ``(L, 3)``, ``x`` ``(L, k)``, world points ``p`` ``(…, L, 3)``.
"""
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.model.lie import wrap_angle


@dataclass(frozen=True)
class LegParam:
    """A per-leg parameter beyond ``A0_i``, ``B_i`` and ``qoff_i``; leg ``i``'s is named ``f"{prefix}{i}"``."""

    prefix: str       # e.g. "rod"
    unit: str         # "m" or "rad"
    meaning: str


@dataclass(frozen=True)
class Joint:
    """A passive joint of the leg: where its centre is, and whether the actuator moves it."""

    kind: str         # "U" (two axes) or "S" (three)
    point: str        # "A": the base-side point A_i(s); "B": the platform joint B_i
    moves: bool       # True: its centre moves in the base frame when the actuator does


class LegType(ABC):
    """One leg architecture. Subclasses set the class attributes and give the three functions of ``s``."""

    name: str = ""            # the robot file's architecture, e.g. "pus"
    title: str = ""           # one line for docs and messages
    actuator: str = ""        # "prismatic" (q in m) or "revolute" (q in rad)
    extra: tuple[LegParam, ...] = ()
    joints: tuple[Joint, ...] = ()
    coordinate: str = ""      # what s = q + qoff is, for messages: "leg length", "carriage position", …
    range_key: str = "stroke"  # the robot file's key for the reachable [min, max] of s
    file_keys: tuple[tuple[str, int], ...] = ()   # the robot file's per-leg keys and their numbers per leg
    rods_per_actuator: int = 1  # 2: legs 2c and 2c + 1 ride on one actuator and read the same (a delta's carriage)
    per_actuator: tuple[str, ...] = ()   # prefixes of :attr:`extra` one rigid actuator gives both its rods

    def from_file(self, values: dict) -> np.ndarray:
        """The ``(L, k)`` parameters from the robot file's :attr:`file_keys` (``{key: (L, width)}`` arrays)."""
        return np.zeros((len(next(iter(values.values()))) if values else 0, 0))

    def to_file(self, x: np.ndarray) -> dict:
        """``{key: (L, width) array}`` of :attr:`file_keys` for the parameters ``x`` ``(L, k)``."""
        return {}

    def check(self, x: np.ndarray) -> str | None:
        """Why the parameters ``x`` ``(L, k)`` describe no leg of this type (one line), or None."""
        return None

    @property
    def angular(self) -> bool:
        """True when the reading is an angle (rad), wrapped to (−π, π]."""
        return self.actuator == "revolute"

    @property
    def fixed_base_joint(self) -> bool:
        """True when the base-side joint does not move with the actuator: locks and encoders take the paper's equations."""
        return not any(j.point == "A" and j.moves for j in self.joints)

    @property
    def base_ujoint(self) -> bool:
        """True when the rod's base end is a U-joint: its angles (encoders) and the rod's orientation are defined."""
        return any(j.kind == "U" and j.point == "A" for j in self.joints)

    def joint_axes(self, x, q, H=None):
        """The rotation ``M(x, q)`` ``(…, L, 3, 3)`` that carries the base-side U-joint's axes from ``R_0``.

        The U-joint's frame is ``M·R_0`` (``R_0`` the base frame of ``A0_1, A0_2, A0_n``), its centre
        ``A(q + qoff)``. ``H`` receives ``[ω_q (…, L, 3), ω_x (…, L, 3, k)]``, the derivatives as rotations
        about base-frame axes: ``M(q + dq) = Exp(ω_q·dq)·M``. Here ``M = I``: axes fixed in the base frame
        (a fixed U-joint, or one on a carriage that only translates); a type whose actuator turns the joint
        overrides this.
        """
        q = np.asarray(q, dtype=float)
        if H is not None:
            H[:] = [np.zeros(q.shape + (3,)), np.zeros(q.shape + (3, x.shape[1]))]
        return np.broadcast_to(np.eye(3), q.shape + (3, 3))

    @abstractmethod
    def attachment(self, x, s, H=None):
        """``f(x, s)`` ``(…, L, 3)`` with ``A(s) = A0 + f``; ``H`` receives ``[df/ds (…, L, 3), df/dx (…, L, 3, k)]``."""

    @abstractmethod
    def rod(self, x, s, H=None):
        """``ℓ(x, s)`` ``(…, L)``; ``H`` receives ``[dℓ/ds (…, L), dℓ/dx (…, L, k)]``."""

    @abstractmethod
    def stroke(self, A0, x, p):
        """The closed-form inverse kinematics: ``s`` ``(…, L)`` with the closure exact at world points ``p``.

        NaN where no ``s`` closes the leg (out of reach). The branch is the type's, stated in its docstring.
        """

    # --- the closure, shared by every type ----------------------------------------------------------

    def base_points(self, A0, x, s):
        """``A(s)`` ``(…, L, 3)``."""
        return A0 + self.attachment(x, s)

    def closure(self, A0, x, s, p):
        """``‖A(s) − p‖ − ℓ(s)`` ``(…, L)``: zero on a closed leg."""
        return np.linalg.norm(self.base_points(A0, x, s) - p, axis=-1) - self.rod(x, s)

    def reading(self, A0, x, qoff, p, H=None):
        """The reading ``q = s − qoff`` ``(…, L)`` at world points ``p`` (:meth:`stroke`), wrapped if angular.

        ``H`` receives ``[dq/dp (…, L, 3), dq/dA0 (…, L, 3), dq/dx (…, L, k)]`` (``dq/dqoff = −1``):
        the implicit-function derivatives ``−(∂c/∂y)/(∂c/∂s)`` of the closure ``c``, exact because
        ``c`` vanishes at the returned ``s``.
        """
        s = self.stroke(A0, x, p)
        q = s - qoff
        if self.angular:
            q = wrap_angle(q)
        if H is not None:
            Hf, Hl = [], []
            w = A0 + self.attachment(x, s, Hf) - p
            self.rod(x, s, Hl)
            u = w / np.linalg.norm(w, axis=-1, keepdims=True)
            c_s = np.einsum("...i,...i->...", u, Hf[0]) - Hl[0]
            c_x = np.einsum("...i,...ik->...k", u, Hf[1]) - Hl[1]
            H[:] = [u / c_s[..., None], -u / c_s[..., None], -c_x / c_s[..., None]]
        return q

    def transmission(self, A0, x, s, p):
        """``|∂c/∂s|`` per unit of ``s`` scaled to a length ``(…, L)``: near 0 at a serial singularity."""
        Hf, Hl = [], []
        w = A0 + self.attachment(x, s, Hf) - p
        self.rod(x, s, Hl)
        u = w / np.linalg.norm(w, axis=-1, keepdims=True)
        scale = np.linalg.norm(Hf[0], axis=-1) if self.angular else 1.0
        return np.abs(np.einsum("...i,...i->...", u, Hf[0]) - Hl[0]) / scale


ROD = LegParam("rod", "m", "rod length ℓ_i between the U-joint centre and the S-joint centre")
MOVING_U = (Joint("U", "A", True), Joint("S", "B", False))   # a U-joint carried by the actuator, an S-joint


def direction_angles(what: str) -> tuple[LegParam, LegParam]:
    """``az<i>``, ``el<i>``: the two angles of the direction :func:`direction` of ``what`` (e.g. "the rail u_i")."""
    return (LegParam("az", "rad", f"azimuth of {what} in the base xy plane"),
            LegParam("el", "rad", f"elevation of {what} above the base xy plane"))


def fixed_rod(x, s, column: int, H=None):
    """A rod of fixed length ``ℓ = x[:, column]`` ``(…, L)``; ``H`` receives ``[dℓ/ds = 0, dℓ/dx]``."""
    s = np.asarray(s, dtype=float)
    ell = np.broadcast_to(x[:, column], s.shape)
    if H is not None:
        d_x = np.zeros(s.shape + (x.shape[1],))
        d_x[..., column] = 1.0
        H[:] = [np.zeros_like(s), d_x]
    return ell


def direction(az, el, H=None):
    """The unit vector ``(cos el·cos az, cos el·sin az, sin el)`` ``(…, 3)``; ``H`` receives ``d/d[az, el]`` ``(…, 3, 2)``.

    The chart is singular at ``el = ±π/2`` (a vertical direction), which robot files refuse.
    """
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    u = np.stack([ce * ca, ce * sa, se], axis=-1)
    if H is not None:
        d_az = np.stack([-ce * sa, ce * ca, np.zeros_like(ce)], axis=-1)
        d_el = np.stack([-se * ca, -se * sa, ce], axis=-1)
        H[:] = [np.stack([d_az, d_el], axis=-1)]
    return u


def angles_of(u):
    """``(az, el)`` of unit vectors ``u`` ``(…, 3)``: the inverse of :func:`direction`."""
    u = np.asarray(u, dtype=float)
    return np.arctan2(u[..., 1], u[..., 0]), np.arcsin(np.clip(u[..., 2], -1.0, 1.0))

MAX_ELEVATION = math.radians(80)   # the (az, el) chart is singular for a vertical direction


def direction_from_file(v, key):
    """``(az, el)`` ``(L, 2)`` of the robot file's direction vectors ``(L, 3)`` (any length but zero)."""
    norm = np.linalg.norm(v, axis=1)
    if np.any(norm < 1e-9):
        raise GcalInputError(f"{key!r} row {int(np.argmin(norm)) + 1} is a zero vector; it must give a direction")
    az, el = angles_of(v / norm[:, None])
    steep = np.flatnonzero(np.abs(el) > MAX_ELEVATION)
    if steep.size:
        raise GcalInputError(f"{key!r} row {steep[0] + 1} is within {90 - math.degrees(MAX_ELEVATION):g}° of vertical; "
                             "the azimuth-elevation angles that gcal estimates are singular there")
    return np.stack([az, el], axis=1)
