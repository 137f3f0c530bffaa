"""The linear delta on the leg-type seam (docs/model.md, "Linear delta"; docs/files.md, "Delta robot file").

Three carriages ``c`` on straight rails, ``A_c(q) = rail_point_c + (q_c +
offset_c)·rail_direction_c``; each carries two rods of fixed length, rod
``j`` from the ball joint ``A_c(q) + carriage_joint_cj`` (base frame) to the
effector's ball joint ``T·effector_joint_cj`` (effector frame, origin at the
tool point). The effector is a full pose ``T = (R, p)``. On the seam
(:mod:`gcal.model.legs`) the delta is six ``pss`` legs (:meth:`LinearDelta.robot`):
rod ``j`` of carriage ``c`` is leg ``2c + j`` with ``A0 = rail_point_c +
carriage_joint_cj``, the carriage's rail and offset, its own rod length, and
platform joint ``effector_joint_cj``; legs ``2c`` and ``2c + 1`` share the
reading ``q_c`` (:func:`leg_readings`). When each carriage's two rods form an
exact parallelogram with the effector, ``R`` stays the identity and the
delta is Klipper's reduced model.

The direct kinematics (:meth:`LinearDelta.tool_at`) is the seam's
Gauss-Newton on the six closures; the readings that put the tool at given
points (:meth:`LinearDelta.readings_at`, the export's projection) solve the
same six closures for ``q`` and ``R`` at a fixed tool point.
"""
from dataclasses import dataclass, replace

import numpy as np

from gcal.model import kinematics
from gcal.model.legs.pss import PSS, tilts_from_file
from gcal.model.robot import Robot
from gcal.model.klipper_delta import KlipperDelta, Unreachable
from gcal.model.lie import expmap, skew, wrap_angle

CARRIAGE_OF_LEG = np.repeat(np.arange(3), 2)    # leg 2c + j rides on carriage c

MM = 1e-3
CLOSURE_TOLERANCE = 1e-13    # m: Newton on the six closures stops below this
MAX_NEWTON = 30


class PairedRods:
    """What a delta with two rods per actuator shares, linear or rotary: its probe's unknowns, the six
    closures and their Jacobian, the readings at given tool points and the bed frame. A subclass gives
    :meth:`robot` (six legs of a type with ``rods_per_actuator == 2``) and the fields ``name``,
    ``bed_point``, ``bed_normal`` and ``probe_offset``."""

    def probe_values(self) -> dict:
        """The probe measurement type's unknowns of this delta: its probe offset, and its bed as
        ``z = bed_z + bed_tx·x + bed_ty·y`` (the plane through ``bed_point`` normal to ``bed_normal``)."""
        b, n = self.bed_point, self.bed_normal
        return {"probe_ox": float(self.probe_offset[0]), "probe_oy": float(self.probe_offset[1]),
                "probe_oz": float(self.probe_offset[2]), "bed_z": float(b[2] + (n[0] * b[0] + n[1] * b[1]) / n[2]),
                "bed_tx": float(-n[0] / n[2]), "bed_ty": float(-n[1] / n[2])}

    def probe_fields(self, robot: Robot) -> dict:
        """``bed_point``, ``bed_normal`` and ``probe_offset`` of a seam ``robot``'s probe unknowns (this
        delta's where it has none); the bed point keeps this delta's x and y."""
        v = self.probe_values() | robot.measured
        normal = np.array([-v["bed_tx"], -v["bed_ty"], 1.0])
        bed_point = np.array([self.bed_point[0], self.bed_point[1],
                              v["bed_z"] + v["bed_tx"] * self.bed_point[0] + v["bed_ty"] * self.bed_point[1]])
        return {"bed_point": bed_point, "bed_normal": normal / np.linalg.norm(normal),
                "probe_offset": np.array([v["probe_ox"], v["probe_oy"], v["probe_oz"]])}

    def closure(self, q, R, p, jacobian=False):
        """Rod residuals ``‖A(q) − R·e − p‖ − ℓ`` (n, 6) of the seam's closure (:meth:`LegType.closure`) and,
        with ``jacobian``, their derivatives (n, 6, 6) by ``[q_a, q_b, q_c, ω]`` (ω a right rotation increment
        of ``R``): ``∂c/∂q_c = ŵ·∂A/∂s`` on actuator ``c``'s two rods, ``∂c/∂ω = ŵᵀ·R·[e]×``."""
        robot = self.robot()
        x, s, legs = robot.leg_parameters, leg_readings(q) + robot.offsets, robot.leg_type
        joints = kinematics.platform_points(R, p, robot.platform)
        r = legs.closure(robot.base, x, s, joints)
        if not jacobian:
            return r
        Hf = []
        w = robot.base + legs.attachment(x, s, Hf) - joints
        w_hat = w / np.linalg.norm(w, axis=-1, keepdims=True)
        jac = np.zeros(r.shape + (6,))
        along = np.einsum("nki,nki->nk", w_hat, Hf[0])
        for k in range(6):
            jac[:, k, CARRIAGE_OF_LEG[k]] = along[:, k]
        jac[:, :, 3:] = np.einsum("nki,nij,kjl->nkl", w_hat, R, skew_stack(robot.platform))
        return r, jac

    def readings_at(self, tool) -> tuple[np.ndarray, np.ndarray]:
        """Readings (n, 3) and effector rotations (n, 3, 3) that put the tool point at ``tool`` (n, 3)
        (:func:`paired_pose`). :class:`Unreachable` when the rods cannot reach or Newton fails."""
        p = np.atleast_2d(np.asarray(tool, dtype=float))
        R, q, ok = paired_pose(self.robot(), p)
        if not ok.all():
            raise Unreachable(f"some tool points are out of reach of the rods of {self.name!r}, or their "
                              "closures did not converge")
        return q[:, 0::2], R

    def bed_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (3, 3, columns x, y, z of the bed in the base frame) and origin of the bed frame."""
        z = self.bed_normal / np.linalg.norm(self.bed_normal)
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - z[1] * z
        x = x / np.linalg.norm(x)
        return np.column_stack([x, np.cross(z, x), z]), np.asarray(self.bed_point, dtype=float)

    def tool_at(self, q, tol: float = 1e-13):
        """The direct kinematics: effector rotations (n, 3, 3), tool points (n, 3) and ``converged`` (n,) at
        readings ``q`` (n, 3), by the seam's Gauss-Newton on the six closures
        (:func:`gcal.model.kinematics.direct_kinematics`), started at the untilted effector of
        the subclass's ``untilted(q)``."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        start = self.untilted(q)
        R0 = np.repeat(np.eye(3)[None], len(q), axis=0)
        return kinematics.direct_kinematics(leg_readings(q), self.robot(), R0, start, tol=tol)


@dataclass(frozen=True)
class LinearDelta(PairedRods):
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

    def robot(self) -> Robot:
        """The delta on the seam: six ``pss`` legs, rod ``j`` of carriage ``c`` as leg ``2c + j`` (module docstring).

        The seam has one stroke for every leg: the union of the carriages' strokes.
        """
        c = CARRIAGE_OF_LEG
        tilts = tilts_from_file(self.rail_directions[c], "rail_direction")
        return Robot(name=self.name, base=(self.rail_points[:, None, :] + self.carriage_joints).reshape(6, 3),
                     platform=self.effector_joints.reshape(6, 3), offsets=self.offsets[c],
                     leg_length=(float(self.strokes[:, 0].min()), float(self.strokes[:, 1].max())),
                     architecture=PSS.name,
                     leg_parameters=np.column_stack([tilts, self.rod_lengths.reshape(6)]),
                     measured=self.probe_values())

    def untilted(self, q) -> np.ndarray:
        """The direct kinematics' start (:func:`untilted_tool`)."""
        return untilted_tool(self, q)

    def with_seam(self, robot: Robot, name: str | None = None) -> "LinearDelta":
        """This delta with the geometry of ``robot``, its seam (:meth:`robot`) after a calibration.

        The seam gives each rod its own rail and offset; a carriage is one rigid body on one rail. Carriage
        ``c`` takes the mean of its two rods' rail directions and rod ``2c``'s offset; rod ``2c + 1``'s
        other offset moves its carriage joint along the rail (the same carriage position, as the paired
        closures hold it). The rail point is kept and the carriage joints are the seam's base joints from
        it (exact when the two rails agree, as they do when the seam came from a delta). The probe offset
        and the bed plane come from the probe's unknowns.
        """
        x = robot.leg_parameters
        u = PSS.rail_direction(x).reshape(3, 2, 3)
        rail = u.mean(axis=1)
        rail /= np.linalg.norm(rail, axis=1, keepdims=True)
        offsets = robot.offsets.reshape(3, 2)
        base = robot.base.reshape(3, 2, 3) + (offsets - offsets[:, :1])[..., None] * u
        return LinearDelta(
            name=self.name if name is None else name, rail_points=self.rail_points, rail_directions=rail,
            offsets=offsets[:, 0].copy(), strokes=self.strokes, carriage_joints=base - self.rail_points[:, None, :],
            effector_joints=robot.platform.reshape(3, 2, 3), rod_lengths=x[:, 2].reshape(3, 2),
            print_radius=self.print_radius, step_distances=self.step_distances, **self.probe_fields(robot))


def paired_pose(robot: Robot, tool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Effector rotations (n, 3, 3), leg readings (n, L) and ``ok`` (n,) with the tool point at ``tool`` (n, 3).

    ``robot``: a seam robot whose actuators drive two rods each (``pss`` carriages, ``rss`` cranks). The
    three actuator coordinates and the rotation are the unknowns of the six closures at a fixed tool point,
    solved by Newton from the level effector with each actuator at its rods' mean closed-form reading (the
    leg type's branch: the carriage above its effector joints, the crank's elbow out, Klipper's). Where no
    closure holds (out of reach, or no
    convergence) ``ok`` is False and the rotation and readings are NaN.
    """
    p = np.atleast_2d(np.asarray(tool, dtype=float))
    n, x, b, legs = len(p), robot.leg_parameters, robot.platform, robot.leg_type
    R = np.repeat(np.eye(3)[None], n, axis=0)
    with np.errstate(invalid="ignore"):
        s = np.repeat(legs.stroke(robot.base, x, p[:, None, :] + b).reshape(n, -1, 2).mean(axis=2), 2, axis=1)
    ok = np.all(np.isfinite(s), axis=1)
    s[~ok] = 0.0
    done = np.zeros(n, dtype=bool)
    for _ in range(MAX_NEWTON):
        Hf = []
        w = robot.base + legs.attachment(x, s, Hf) - kinematics.platform_points(R, p, b)
        length = np.linalg.norm(w, axis=-1)
        r = length - legs.rod(x, s)
        done = np.max(np.abs(r), axis=1) <= CLOSURE_TOLERANCE
        if np.all(done | ~ok):
            break
        w_hat = w / length[..., None]
        jac = np.zeros((n, 6, 6))
        along = np.einsum("nki,nki->nk", w_hat, Hf[0])            # ŵ·∂A/∂s of each rod (fixed rod lengths)
        for k in range(6):
            jac[:, k, CARRIAGE_OF_LEG[k]] = along[:, k]
        jac[:, :, 3:] = np.einsum("nki,nij,kjl->nkl", w_hat, R, skew_stack(b))
        go = ~done & ok
        step = np.zeros((n, 6))
        try:
            step[go] = np.linalg.solve(jac[go], -r[go][..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        s = s + np.repeat(step[:, :3], 2, axis=1)
        R = R @ expmap(step[:, 3:])
    ok &= done
    R[~ok], s[~ok] = np.nan, np.nan
    q = s - robot.offsets
    return R, (wrap_angle(q) if legs.angular else q), ok


def rigid_carriages(robot: Robot, held=()) -> Robot:
    """``robot`` (a seam whose actuators drive two rods each) with each actuator rigid: the seam gives every
    rod its own rail (or crank axis and radius, the leg type's :attr:`~gcal.model.legs.leg_type.LegType.per_actuator`)
    and offset; a rigid carriage or crank read by one encoder has one (a perturbed truth must be a delta,
    :meth:`LinearDelta.with_seam`, and its one reading per actuator must close both rods). The second rod
    takes the first rod's values, or, where one of the two is in ``held`` (names a calibration holds at
    nominal, e.g. ``tx<i> ty<i> qoff<i>``), both take the held one's.
    """
    x, offsets = robot.leg_parameters.copy(), robot.offsets.copy()
    prefixes = [p.prefix for p in robot.leg_type.extra]
    columns = [(x[:, prefixes.index(name)], name) for name in robot.leg_type.per_actuator] + [(offsets, "qoff")]
    held = set(held)
    for first in range(0, robot.n_legs, 2):
        for column, name in columns:
            keep = first + 1 if f"{name}{first + 2}" in held and f"{name}{first + 1}" not in held else first
            column[first] = column[first + 1] = column[keep]
    return replace(robot, leg_parameters=x, offsets=offsets)


def leg_readings(q) -> np.ndarray:
    """(n, 6) the six legs' readings of the carriages' readings ``q`` (n, 3): one reading drives two rods."""
    return np.repeat(np.atleast_2d(np.asarray(q, dtype=float)), 2, axis=1)


def untilted_tool(delta: LinearDelta, q) -> np.ndarray:
    """(n, 3) the tool point at readings ``q`` (n, 3) were each carriage's rods one virtual rod to a level effector.

    Exact for exact parallelograms, a start otherwise: the virtual rod of carriage ``c`` runs from
    ``A_c(q) + mean_j carriage_joint_cj − mean_j effector_joint_cj`` with the mean length, and the tool is the
    intersection of the three spheres on the side the rails point to (below the carriages).
    """
    s = np.atleast_2d(q) + delta.offsets
    centres = (delta.rail_points + s[..., None] * delta.rail_directions
               + delta.carriage_joints.mean(axis=1) - delta.effector_joints.mean(axis=1))   # (n, 3, 3)
    return spheres_meet(centres, delta.rod_lengths.mean(axis=1), delta.rail_directions.mean(axis=0), delta.name)


def spheres_meet(centres, radii, down, name: str) -> np.ndarray:
    """(n, 3) the intersection of three spheres about ``centres`` (n, 3, 3) of ``radii`` (3,) on the side of
    ``down`` (3,) from their centres' plane. :class:`Unreachable` where they do not meet."""
    c0, e1v, e2v = centres[:, 0], centres[:, 1] - centres[:, 0], centres[:, 2] - centres[:, 0]
    d = np.linalg.norm(e1v, axis=1)
    ex = e1v / d[:, None]
    i = np.einsum("ni,ni->n", ex, e2v)
    ey = e2v - i[:, None] * ex
    j = np.linalg.norm(ey, axis=1)
    ey = ey / j[:, None]
    ez = np.cross(ex, ey)
    ez = ez * np.sign(np.einsum("ni,i->n", ez, down))[:, None]
    x = (radii[0] ** 2 - radii[1] ** 2 + d ** 2) / (2 * d)
    y = (radii[0] ** 2 - radii[2] ** 2 + i ** 2 + j ** 2 - 2 * i * x) / (2 * j)
    z2 = radii[0] ** 2 - x ** 2 - y ** 2
    if np.any(z2 < 0):
        raise Unreachable(f"some readings put the actuators of {name!r} out of reach of their rods")
    return c0 + x[:, None] * ex + y[:, None] * ey + np.sqrt(z2)[:, None] * ez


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
