"""Klipper's model of a rotary delta printer (docs/model.md, "Rotary delta"), in Klipper's mm and degrees.

Arm ``i`` lies in the vertical plane through the bed's centre at angle
``angle_i`` (degrees, from the x axis; unit ``u_i`` outwards). Its shoulder is
``shoulder_radius`` out along ``u_i`` and ``shoulder_height`` up; the upper arm
(``upper_arm_length`` ``a_i``) ends at the elbow
``E_i(θ) = (shoulder_radius + a_i·cos θ)·u_i + (shoulder_height + a_i·sin θ)·z``,
θ the crank's elevation (rad). The lower arm (``lower_arm_length`` ``b_i``)
joins the elbow to the nozzle: one virtual rod per arm, the effector never
tilting (the effector's radius and height are folded into the shoulder's).
The nozzle is the lower intersection of the three spheres ``‖p − E_i‖ = b_i``.

A stable position is three step counts since the endstops; arm ``i`` is then
at ``θ_i = θe_i − s_i·step_i`` with ``θe_i`` the angle at which the nozzle is
at ``(0, 0, position_endstop_i)``. The angle at a nozzle point ``p``, with
``ρ`` and ``ζ`` its coordinates from the shoulder along ``u_i`` and ``z`` and
``τ`` across the arm's plane: ``ρ·cos θ + ζ·sin θ = K``,
``K = (ρ² + ζ² + τ² + a_i² − b_i²)/(2 a_i)``, and of the two solutions the one
with the elbow farther out, ``θ = atan2(ζ, ρ) + arccos(K/√(ρ² + ζ²))`` when
the nozzle is below the shoulder.
"""
from dataclasses import dataclass

import numpy as np

from gcal.model.delta import spheres_meet
from gcal.model.klipper_delta import Unreachable

DEFAULT_ANGLES = (30.0, 150.0, 270.0)     # degrees, arms a, b, c when the config does not say


@dataclass(frozen=True)
class KlipperRotaryDelta:
    """A rotary delta's keys as Klipper reads them: mm, degrees, and radians of crank turn per step."""

    shoulder_radius: float
    shoulder_height: float
    angles: tuple            # (3,) arm angles, degrees
    upper_arms: tuple        # (3,) upper_arm_length
    lower_arms: tuple        # (3,) lower_arm_length
    endstops: tuple          # (3,) position_endstop
    step_angles: tuple = (1.0, 1.0, 1.0)   # (3,) radians of crank turn per step

    def directions(self) -> np.ndarray:
        """(3, 3) the unit outward directions ``u_i`` of the arms' planes."""
        a = np.radians(self.angles)
        return np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])

    def elbows(self, theta) -> np.ndarray:
        """(n, 3, 3) the elbows at crank angles ``theta`` (n, 3), rad."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        ua = np.asarray(self.upper_arms)
        out = self.shoulder_radius + ua * np.cos(theta)
        up = self.shoulder_height + ua * np.sin(theta)
        return out[..., None] * self.directions() + up[..., None] * np.array([0.0, 0.0, 1.0])

    def crank_angles(self, xyz) -> np.ndarray:
        """(n, 3) the crank angles (rad) that put the nozzle at ``xyz`` (n, 3), the elbows out (module docstring).
        :class:`Unreachable` where an arm cannot reach."""
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        u = self.directions()
        rho = xyz @ u.T - self.shoulder_radius
        zeta = xyz[:, 2:3] - self.shoulder_height
        tau = xyz[:, :2] @ np.array([-u[:, 1], u[:, 0]])
        ua, la = np.asarray(self.upper_arms), np.asarray(self.lower_arms)
        K = (rho ** 2 + zeta ** 2 + tau ** 2 + ua ** 2 - la ** 2) / (2 * ua)
        m = np.hypot(rho, zeta)
        if np.any(np.abs(K) > m) or np.any(zeta >= 0):
            raise Unreachable("a point is out of reach of an arm, or not below the shoulders")
        return np.arctan2(zeta, rho) + np.arccos(K / m)

    def abs_endstops(self) -> np.ndarray:
        """(3,) the crank angles at the endstops: arm ``i``'s angle with the nozzle at ``(0, 0, position_endstop_i)``."""
        return np.array([self.crank_angles([[0.0, 0.0, e]])[0, i] for i, e in enumerate(self.endstops)])

    def angles_at(self, stable) -> np.ndarray:
        """(n, 3) crank angles (rad) at stable positions ``stable`` (n, 3), steps since each endstop."""
        return self.abs_endstops() - np.atleast_2d(stable) * np.asarray(self.step_angles)

    def position(self, stable) -> np.ndarray:
        """(n, 3) nozzle positions (mm) at stable positions (n, 3). :class:`Unreachable` if the arms cannot meet."""
        return spheres_meet(self.elbows(self.angles_at(stable)), np.asarray(self.lower_arms, dtype=float),
                            np.array([0.0, 0.0, -1.0]), "the rotary delta")

    def stable_position(self, xyz) -> np.ndarray:
        """(n, 3) stable positions that put the nozzle at ``xyz`` (n, 3), mm."""
        return (self.abs_endstops() - self.crank_angles(xyz)) / np.asarray(self.step_angles)
