"""The rotary delta on the leg-type seam (docs/model.md, "Rotary delta"; docs/files.md, "Rotary delta robot file").

Three cranks ``c`` (the shoulders, upper arms) turn about fixed axes ``w_c``
(unit, horizontal on a printer) through the shoulder points ``S_c``; each
carries two rods (lower arms) of fixed length, rod ``j`` from the ball joint
``E_cj(θ) = S_c + crank_joint_cj + r_c·(cos θ_c·h_c + sin θ_c·v_c)`` (base
frame; ``h_c = (−sin az_c, cos az_c, 0)`` and ``v_c = w_c × h_c`` as
:mod:`gcal.model.legs.rus` defines them, ``r_c`` the crank radius,
``θ_c = q_c + offset_c``) to the effector's ball joint ``T·effector_joint_cj``
(effector frame, origin at the tool point). ``crank_joint_cj`` places the
rod's joint along the axis (a joint on the crank describes a circle about
the axis); the effector is a full pose ``T = (R, p)``.

On the seam the rotary delta is six ``rss`` legs (:meth:`RotaryDelta.robot`):
rod ``j`` of crank ``c`` is leg ``2c + j`` with ``A0 = S_c + crank_joint_cj``,
the crank's axis, radius and zero angle, its own rod length and effector
joint; legs ``2c`` and ``2c + 1`` share the reading ``q_c``. When each crank's
two joints are apart along its axis by the same vector as their effector
joints, the parallelograms are exact and ``R`` stays the identity: Klipper's
model (:mod:`gcal.model.klipper_rotary`).
"""
from dataclasses import dataclass, replace

import numpy as np

from gcal.model.delta import CARRIAGE_OF_LEG, MM, PairedRods, spheres_meet
from gcal.model.klipper_rotary import KlipperRotaryDelta
from gcal.model.legs.leg_type import direction, direction_from_file
from gcal.model.legs.rss import RSS
from gcal.model.legs.rus import crank_frame
from gcal.model.robot import Robot

REACH_MARGIN = 0.05     # rad: the stroke's lower end below the lowest crank angle the printable disc needs


@dataclass(frozen=True)
class RotaryDelta(PairedRods):
    """A rotary delta in metres and radians. ``c`` runs over the cranks a, b, c and ``j`` over each crank's rods."""

    name: str
    shoulder_points: np.ndarray    # (3, 3) S_c: a point of crank c's axis, base frame
    axes: np.ndarray               # (3, 3) unit w_c: the crank axis; θ turns the crank positively about it
    offsets: np.ndarray            # (3,) offset_c: the crank angle θ_c at reading 0 (the endstop), rad
    strokes: np.ndarray            # (3, 2) reachable [min, max] of θ_c, rad
    crank_radii: np.ndarray        # (3,) r_c, the upper arm: from the axis to the rods' crank joints
    crank_joints: np.ndarray       # (3, 2, 3) the centre of rod j's joint circle from S_c (along w_c), base frame
    effector_joints: np.ndarray    # (3, 2, 3) effector-side ball joints, effector frame
    rod_lengths: np.ndarray        # (3, 2) rod (lower arm) lengths
    bed_point: np.ndarray          # (3,) a point of the bed plane, base frame
    bed_normal: np.ndarray         # (3,) unit normal of the bed, pointing to the effector
    probe_offset: np.ndarray       # (3,) the probe's trigger point from the tool point, effector frame
    print_radius: float            # the printable disc's radius about the bed point, m
    step_angles: np.ndarray | None = None   # (3,) rad of crank turn per motor step, when known

    def robot(self) -> Robot:
        """The rotary delta on the seam: six ``rss`` legs, rod ``j`` of crank ``c`` as leg ``2c + j``.

        The seam has one stroke for every leg: the union of the cranks' strokes.
        """
        c = CARRIAGE_OF_LEG
        chart = direction_from_file(self.axes[c], "axis")
        return Robot(name=self.name, base=(self.shoulder_points[:, None, :] + self.crank_joints).reshape(6, 3),
                     platform=self.effector_joints.reshape(6, 3), offsets=self.offsets[c],
                     leg_length=(float(self.strokes[:, 0].min()), float(self.strokes[:, 1].max())),
                     architecture=RSS.name,
                     leg_parameters=np.column_stack([chart, self.crank_radii[c], self.rod_lengths.reshape(6)]),
                     measured=self.probe_values())

    def with_seam(self, robot: Robot, name: str | None = None) -> "RotaryDelta":
        """This rotary delta with the geometry of ``robot``, its seam (:meth:`robot`) after a calibration.

        The seam gives each rod its own crank axis, radius and zero angle; a crank is one rigid body turning
        about one axis. Crank ``c`` takes the mean of its two rods' axes, radii and zero angles (exact when
        they agree, as they do for a seam that came from a rotary delta or a truth with rigid cranks,
        :func:`gcal.model.delta.rigid_carriages`); the shoulder point and strokes are kept, the rods' crank
        joints are the seam's base joints from it, their effector joints and lengths the seam's. The probe
        offset and the bed plane come from the probe's unknowns.
        """
        x = robot.leg_parameters
        axes = direction(x[:, 0], x[:, 1]).reshape(3, 2, 3).mean(axis=1)
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        offsets = robot.offsets.reshape(3, 2)
        offsets = offsets[:, 0] + 0.5 * np.angle(np.exp(1j * (offsets[:, 1] - offsets[:, 0])))   # the mean angle
        return replace(self, name=self.name if name is None else name, axes=axes, offsets=offsets,
                       crank_radii=x[:, 2].reshape(3, 2).mean(axis=1),
                       crank_joints=robot.base.reshape(3, 2, 3) - self.shoulder_points[:, None, :],
                       effector_joints=robot.platform.reshape(3, 2, 3), rod_lengths=x[:, 3].reshape(3, 2),
                       **self.probe_fields(robot))

    def elbows(self, q) -> np.ndarray:
        """(n, 3, 3) each crank's mean rod joint at readings ``q`` (n, 3)."""
        chart = direction_from_file(self.axes, "axis")
        h, v, *_ = crank_frame(chart[:, 0], chart[:, 1])
        theta = np.atleast_2d(np.asarray(q, dtype=float)) + self.offsets
        radial = np.cos(theta)[..., None] * h + np.sin(theta)[..., None] * v
        return self.shoulder_points + self.crank_joints.mean(axis=1) + self.crank_radii[:, None] * radial

    def untilted(self, q) -> np.ndarray:
        """(n, 3) the tool point at readings ``q`` (n, 3) were each crank's rods one virtual rod to a level effector:
        exact for exact parallelograms, the direct kinematics' start otherwise (the tool below the elbows)."""
        centres = self.elbows(q) - self.effector_joints.mean(axis=1)
        return spheres_meet(centres, self.rod_lengths.mean(axis=1), -np.asarray(self.bed_normal), self.name)


def from_klipper_rotary(model: KlipperRotaryDelta, name: str, print_radius: float, effector_radius: float = 0.03,
                        rod_spacing: float = 0.05, probe_offset=(0.0, 0.0, 0.0)) -> RotaryDelta:
    """The rotary delta whose tool point moves exactly as Klipper's ``model`` says (lengths in m).

    Klipper's config folds the effector's size into the shoulder: each crank's
    two rods are placed ``rod_spacing`` apart along its axis, the effector
    joints ``effector_radius`` out from the tool point in the arm's plane, and
    the shoulders ``shoulder_radius + effector_radius`` out; the parallelograms
    are exact. The axis ``w_c = (sin a_c, −cos a_c, 0)`` makes ``h_c`` the
    outward direction and θ Klipper's crank angle (the elbow out is then the
    ``rss`` branch); the zero angle is the endstop's, so the reading is
    ``q = −steps·step_angle`` (the crank turns down from its endstop).
    The stroke runs from :data:`REACH_MARGIN` below the lowest crank angle that
    puts the tool on the bed in the disc of ``print_radius`` (m) up to the endstop.
    """
    u = model.directions()
    a = np.radians(model.angles)
    axes = np.column_stack([np.sin(a), -np.cos(a), np.zeros(3)])
    half = 0.5 * rod_spacing * np.stack([axes, -axes], axis=1)                  # (3, 2, 3)
    shoulders = (model.shoulder_radius * MM + effector_radius) * u + np.outer(np.full(3, model.shoulder_height * MM),
                                                                              [0.0, 0.0, 1.0])
    endstop_angles = model.abs_endstops()
    ring = np.linspace(0.0, 2 * np.pi, 73)
    disc = np.column_stack([print_radius / MM * np.cos(ring), print_radius / MM * np.sin(ring), np.zeros(73)])
    lowest = model.crank_angles(np.vstack([disc, np.zeros(3)])).min(axis=0)
    return RotaryDelta(
        name=name, shoulder_points=shoulders, axes=axes, offsets=endstop_angles,
        strokes=np.column_stack([lowest - REACH_MARGIN, endstop_angles]),
        crank_radii=np.asarray(model.upper_arms, dtype=float) * MM, crank_joints=half,
        effector_joints=effector_radius * u[:, None, :] + half,
        rod_lengths=np.repeat(np.asarray(model.lower_arms, dtype=float)[:, None] * MM, 2, axis=1),
        bed_point=np.zeros(3), bed_normal=np.array([0.0, 0.0, 1.0]), probe_offset=np.asarray(probe_offset, float),
        print_radius=float(print_radius), step_angles=np.asarray(model.step_angles, dtype=float))
