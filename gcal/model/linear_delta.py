"""A linear delta as its robot file describes it (docs/files.md, "Delta robot file"; docs/model.md, "Linear delta").

Three carriages ``c`` on straight rails, ``A_c(q) = rail_point_c + (q_c +
offset_c)·rail_direction_c``; each carries two rods of fixed length, rod
``j`` from the ball joint ``A_c(q) + carriage_joint_cj`` (base frame) to the
effector's ball joint ``T·effector_joint_cj`` (effector frame, origin at the
tool point). The effector is a full pose ``T = (R, p)``: six closures
``‖A_c(q_c) + carriage_joint_cj − R·effector_joint_cj − p‖ = length_cj``
for three readings. When each carriage's two rods form an exact
parallelogram with the effector, ``R`` stays the identity and the delta is
Klipper's reduced model.

This module holds what gcal needs before the delta architecture is built on
the leg-type seam: the geometry, the readings that put the tool at given
points (with the effector's tilt), and the build from Klipper's model.
"""
from dataclasses import dataclass

import numpy as np

from gcal.model.klipper_delta import KlipperDelta, Unreachable
from gcal.model.lie import expmap, skew

MM = 1e-3
CLOSURE_TOLERANCE = 1e-13    # m: Newton on the six closures stops below this
MAX_NEWTON = 30


@dataclass(frozen=True)
class LinearDelta:
    """A linear delta in metres. ``c`` runs over the carriages a, b, c and ``j`` over each carriage's two rods."""

    name: str
    rail_points: np.ndarray        # (3, 3) A0_c: the carriage point at q_c + offset_c = 0, base frame
    rail_directions: np.ndarray    # (3, 3) unit u_c, the direction in which the reading grows
    offsets: np.ndarray            # (3,) offset_c (the endstop offset), m
    strokes: np.ndarray            # (3, 2) reachable [min, max] of q_c + offset_c
    carriage_joints: np.ndarray    # (3, 2, 3) carriage-side ball joints from A_c(q), base frame
    effector_joints: np.ndarray    # (3, 2, 3) effector-side ball joints, effector frame
    rod_lengths: np.ndarray        # (3, 2) rod lengths
    bed_point: np.ndarray          # (3,) a point of the bed plane, base frame
    bed_normal: np.ndarray         # (3,) unit normal of the bed, pointing to the effector
    probe_offset: np.ndarray       # (3,) the probe's trigger point from the tool point, effector frame
    print_radius: float            # the printable disc's radius about the bed point, m
    step_distances: np.ndarray | None = None   # (3,) m per motor step, when known (Klipper's stable positions)

    def carriage_points(self, q) -> np.ndarray:
        """(n, 3, 2, 3) the carriage-side joints at readings ``q`` (n, 3)."""
        q = np.atleast_2d(q)
        s = q + self.offsets
        a = self.rail_points + s[..., None] * self.rail_directions          # (n, 3, 3)
        return a[:, :, None, :] + self.carriage_joints

    def closure(self, q, R, p, jacobian=False):
        """Rod residuals ``‖A − R·e − p‖ − ℓ`` (n, 6) and, with ``jacobian``, their derivatives (n, 6, 6)
        by ``[q_a, q_b, q_c, ω]`` (ω a right rotation increment of ``R``)."""
        joints = self.carriage_points(q).reshape(-1, 6, 3)
        e = self.effector_joints.reshape(6, 3)
        v = joints - np.einsum("nij,kj->nki", R, e) - p[:, None, :]
        length = np.linalg.norm(v, axis=2)
        r = length - self.rod_lengths.reshape(6)
        if not jacobian:
            return r
        vhat = v / length[..., None]
        jac = np.zeros(r.shape + (6,))
        u = np.repeat(self.rail_directions, 2, axis=0)                        # (6, 3) each rod's rail
        for k in range(6):
            jac[:, k, k // 2] = vhat[:, k] @ u[k]
        jac[:, :, 3:] = np.einsum("nki,nij,kjl->nkl", vhat, R, skew_stack(e))  # d(−R e)/dω = R [e]×
        return r, jac

    def readings_at(self, tool) -> tuple[np.ndarray, np.ndarray]:
        """Readings (n, 3) and effector rotations (n, 3, 3) that put the tool point at ``tool`` (n, 3).

        Newton on the six closures from the untilted effector, each carriage
        above its effector joints (the branch of Klipper's model).
        :class:`Unreachable` when the rods cannot reach or Newton fails.
        """
        p = np.atleast_2d(np.asarray(tool, dtype=float))
        n = len(p)
        R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        q = self._untilted_readings(p)
        for _ in range(MAX_NEWTON):
            r, jac = self.closure(q, R, p, jacobian=True)
            if np.max(np.abs(r)) <= CLOSURE_TOLERANCE:
                return q, R
            step = np.linalg.solve(jac, -r[..., None])[..., 0]
            q = q + step[:, :3]
            R = np.einsum("nij,njk->nik", R, np.stack([expmap(w) for w in step[:, 3:]]))
        raise Unreachable(f"the closure of {self.name!r} did not converge at some tool points")

    def _untilted_readings(self, p) -> np.ndarray:
        target = p[:, None, None, :] + self.effector_joints - self.carriage_joints - self.rail_points[:, None, :]
        u = self.rail_directions[:, None, :]
        along = np.einsum("ncji,cji->ncj", target, np.broadcast_to(u, (3, 2, 3)))
        across2 = np.einsum("ncji,ncji->ncj", target, target) - along ** 2
        rise2 = self.rod_lengths ** 2 - across2
        if np.any(rise2 < 0):
            raise Unreachable(f"some tool points are out of reach of the rods of {self.name!r}")
        return np.mean(along - np.sqrt(rise2), axis=2) - self.offsets

    def bed_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (3, 3, columns x, y, z of the bed in the base frame) and origin of the bed frame."""
        z = self.bed_normal / np.linalg.norm(self.bed_normal)
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - z[1] * z
        x = x / np.linalg.norm(x)
        return np.column_stack([x, np.cross(z, x), z]), np.asarray(self.bed_point, dtype=float)


def skew_stack(e) -> np.ndarray:
    """(k, 3, 3) the cross-product matrices of the rows of ``e``."""
    return np.stack([skew(v) for v in e])


def from_klipper(model: KlipperDelta, name: str, print_radius: float, effector_radius: float = 0.03,
                 rod_spacing: float = 0.05, probe_offset=(0.0, 0.0, 0.0), reach: float | None = None) -> LinearDelta:
    """The linear delta whose tool point moves exactly as Klipper's reduced ``model`` says (lengths in m).

    Klipper's config does not give the effector's size: each carriage's two
    rods are placed ``rod_spacing`` apart, tangentially, with the effector
    joints ``effector_radius`` from the tool point and the carriage joints
    ``delta_radius + effector_radius`` from the tower axis, in the plane of
    the tool point; each rod is then parallel to Klipper's virtual rod, so the
    parallelograms are exact. Readings are metres of carriage travel down from
    each endstop (steps since the endstop times the step distance).
    ``print_radius`` in metres; ``reach`` the largest reading (default: the
    carriage's travel to put the tool on the bed at the edge of the disc).
    """
    a = np.radians(model.angles)
    radial = np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
    tangent = np.column_stack([-np.sin(a), np.cos(a), np.zeros(3)])
    radius = model.radius * MM
    rail_points = (radius + effector_radius) * radial + np.outer(model.abs_endstops() * MM, [0.0, 0.0, 1.0])
    half = 0.5 * rod_spacing * np.stack([tangent, -tangent], axis=1)             # (3, 2, 3)
    arms = np.asarray(model.arms) * MM
    if reach is None:
        far = np.sqrt(np.clip(arms ** 2 - (radius + print_radius) ** 2, 0.0, None))
        reach = float(np.max(model.abs_endstops() * MM - far))
    return LinearDelta(
        name=name, rail_points=rail_points, rail_directions=np.tile([0.0, 0.0, -1.0], (3, 1)),
        offsets=np.zeros(3), strokes=np.tile([0.0, reach], (3, 1)), carriage_joints=half,
        effector_joints=effector_radius * radial[:, None, :] + half, rod_lengths=np.repeat(arms[:, None], 2, axis=1),
        bed_point=np.zeros(3), bed_normal=np.array([0.0, 0.0, 1.0]), probe_offset=np.asarray(probe_offset, float),
        print_radius=float(print_radius),
        step_distances=np.asarray(model.step_distances, dtype=float) * MM)
