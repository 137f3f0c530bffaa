"""Klipper's reduced model of a linear delta printer (docs/model.md, "Klipper's reduced delta model").

Klipper describes a linear delta by three vertical towers on a circle of
radius ``delta_radius`` at angles ``angle_a, angle_b, angle_c`` (degrees),
one virtual rod per tower of length ``arm_length`` from the carriage to the
nozzle, and a ``position_endstop`` per tower: the nozzle's height above the
bed, at the centre, when that tower's carriage is at its endstop. The
effector never tilts, so each parallelogram is one rod. Its units are kept
here: millimetres and degrees.

A *stable position* is a triple of step counts since each endstop (Klipper
saves probe points this way). Carriage ``i`` is then at height
``abs_endstop_i − s_i·step_i`` with ``abs_endstop_i = position_endstop_i +
√(arm_i² − radius²)``, and the nozzle is the lower intersection of the three
spheres of radius ``arm_i`` about the carriages.
"""
import math
from dataclasses import dataclass, replace

import numpy as np

DEFAULT_ANGLES = (210.0, 330.0, 90.0)   # degrees, towers a, b, c when the config does not say
TOWERS = "abc"
# Klipper's two parameterisations: DELTA_CALIBRATE's six and DELTA_ANALYZE's nine (the tower c angle stays).
BASIC = ("delta_radius", "angle_a", "angle_b", "endstop_a", "endstop_b", "endstop_c")
EXTENDED = BASIC + ("arm_a", "arm_b", "arm_c")
PARAMETER_UNITS = {"delta_radius": "mm", "angle": "deg", "endstop": "mm", "arm": "mm"}

# The calibration object DELTA_ANALYZE measures (Klipper's docs/prints/calibrate_size.stl): six pillars at these
# angles (degrees), the outer ones 65 mm from the centre, ridges 4.5 mm from each pillar's axis.
OBJECT_ANGLES = (210.0, 270.0, 330.0, 30.0, 90.0, 150.0)
OBJECT_OUTER_RADIUS = 65.0
OBJECT_RIDGE_RADIUS = 4.5


class Unreachable(ValueError):
    """Readings or a point that the three rods cannot reach (the spheres do not meet, or a rod is too short)."""


@dataclass(frozen=True)
class KlipperDelta:
    """Klipper's reduced delta: every length in mm, every angle in degrees, towers in the order a, b, c."""

    radius: float                 # delta_radius: the towers' circle, carriage joints minus effector joints
    angles: tuple                 # (3,) tower angles, degrees, from the x axis
    arms: tuple                   # (3,) arm_length of each tower
    endstops: tuple               # (3,) position_endstop of each tower
    step_distances: tuple = (1.0, 1.0, 1.0)   # (3,) mm of carriage travel per step

    def __post_init__(self):
        for name in ("angles", "arms", "endstops", "step_distances"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 3:
                raise ValueError(f"KlipperDelta {name} must have 3 values (towers a, b, c), got {len(value)}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "radius", float(self.radius))
        if not all(a > self.radius for a in self.arms):
            raise Unreachable(f"every arm_length must exceed delta_radius {self.radius:g}, got {self.arms}")
        t = self.towers()
        u, w = t[1] - t[0], t[2] - t[0]
        if not abs(u[0] * w[1] - u[1] * w[0]) > 1e-6 * self.radius ** 2:
            raise Unreachable(f"the tower angles {self.angles} put the three towers on one line")

    # --- the towers --------------------------------------------------------------------------------
    def towers(self) -> np.ndarray:
        """(3, 2) x, y of each tower, mm."""
        a = np.radians(self.angles)
        return self.radius * np.column_stack([np.cos(a), np.sin(a)])

    def abs_endstops(self) -> np.ndarray:
        """(3,) the carriages' heights at their endstops: ``position_endstop + √(arm² − radius²)``, mm."""
        return np.asarray(self.endstops) + np.sqrt(np.square(self.arms) - self.radius ** 2)

    def carriage_heights(self, stable) -> np.ndarray:
        """(n, 3) carriage heights (mm) at stable positions ``stable`` (n, 3), steps since each endstop."""
        return self.abs_endstops() - np.atleast_2d(stable) * np.asarray(self.step_distances)

    # --- kinematics ----------------------------------------------------------------------------------
    def position(self, stable) -> np.ndarray:
        """(n, 3) nozzle positions (mm) at stable positions (n, 3). :class:`Unreachable` if the rods cannot meet."""
        return self.position_from_heights(self.carriage_heights(stable))

    def position_from_heights(self, heights) -> np.ndarray:
        """(n, 3) nozzle positions from carriage heights (n, 3), mm: the three spheres' lower intersection.

        The differences of the sphere equations are two planes; their line
        ``p0 + t·n`` meets the first sphere twice, and the nozzle hangs below
        the carriages (the smaller z).
        """
        heights = np.atleast_2d(np.asarray(heights, dtype=float))
        c = self._carriages(heights)                                  # (n, 3, 3)
        arm2 = np.square(self.arms)
        d = c[:, 1:] - c[:, :1]                                       # (n, 2, 3) C2 − C1, C3 − C1
        sq = np.einsum("nij,nij->ni", c, c)
        rhs = 0.5 * (arm2[0] - arm2[1:] + sq[:, 1:] - sq[:, :1])      # d · p = rhs, both planes
        gram = np.einsum("nij,nkj->nik", d, d)
        p0 = np.einsum("nij,ni->nj", d, np.linalg.solve(gram, rhs[..., None])[..., 0])   # nearest point to 0
        n = np.cross(d[:, 0], d[:, 1])
        w = p0 - c[:, 0]
        a = np.einsum("ni,ni->n", n, n)
        b = np.einsum("ni,ni->n", n, w)
        disc = b * b - a * (np.einsum("ni,ni->n", w, w) - arm2[0])
        if np.any(disc < 0) or not np.all(np.isfinite(disc)):
            raise Unreachable("the three rods cannot meet at these carriage heights")
        root = np.sqrt(disc)
        t = np.where(n[:, 2] > 0, -b - root, -b + root) / a           # the lower of the two intersections
        return p0 + t[:, None] * n

    def stable_position(self, xyz) -> np.ndarray:
        """(n, 3) stable positions (steps since each endstop) that put the nozzle at ``xyz`` (n, 3), mm."""
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        planar = np.sum(np.square(self.towers()[None] - xyz[:, None, :2]), axis=2)   # (n, 3)
        rise2 = np.square(self.arms) - planar
        if np.any(rise2 < 0):
            raise Unreachable("a point lies farther from a tower than its arm_length")
        heights = xyz[:, 2:3] + np.sqrt(rise2)
        return (self.abs_endstops() - heights) / np.asarray(self.step_distances)

    def _carriages(self, heights) -> np.ndarray:
        """(n, 3, 3) carriage points: tower x, y and the carriage height."""
        t = self.towers()
        return np.concatenate([np.broadcast_to(t, heights.shape + (2,)), heights[..., None]], axis=2)

    # --- parameters --------------------------------------------------------------------------------
    def vector(self, names) -> np.ndarray:
        """The values of parameters ``names`` (from :data:`EXTENDED`, or ``angle_c``)."""
        return np.array([self._get(n) for n in names])

    def with_vector(self, names, values) -> "KlipperDelta":
        """A copy with parameters ``names`` set to ``values``."""
        radius, angles, arms, endstops = self.radius, list(self.angles), list(self.arms), list(self.endstops)
        for name, v in zip(names, values):
            if name == "delta_radius":
                radius = float(v)
                continue
            kind, tower = name.split("_")
            {"angle": angles, "arm": arms, "endstop": endstops}[kind][TOWERS.index(tower)] = float(v)
        return replace(self, radius=radius, angles=tuple(angles), arms=tuple(arms), endstops=tuple(endstops))

    def _get(self, name):
        if name == "delta_radius":
            return self.radius
        kind, tower = name.split("_")
        return {"angle": self.angles, "arm": self.arms, "endstop": self.endstops}[kind][TOWERS.index(tower)]

    def position_jacobian(self, stable, names) -> tuple[np.ndarray, np.ndarray]:
        """Nozzle positions (n, 3) and their derivatives (n, 3, k) by parameters ``names`` at fixed stable positions.

        The closure ``‖p − C_i‖² = arm_i²`` gives ``D·dp = G·dθ`` with the
        rows ``D_i = p − C_i`` and ``G_ik = D_i·∂C_i/∂θ_k + arm_i·∂arm_i/∂θ_k``
        (docs/model.md).
        """
        stable = np.atleast_2d(np.asarray(stable, dtype=float))
        heights = self.carriage_heights(stable)
        p = self.position_from_heights(heights)
        dm = p[:, None, :] - self._carriages(heights)                     # (n, 3, 3) rows D_i
        g = np.zeros(dm.shape[:2] + (len(names),))
        a = np.radians(self.angles)
        rise = np.sqrt(np.square(self.arms) - self.radius ** 2)
        for k, name in enumerate(names):
            if name == "delta_radius":
                dc = np.column_stack([np.cos(a), np.sin(a), -self.radius / rise])
                g[:, :, k] = np.einsum("nij,ij->ni", dm, dc)
                continue
            kind, tower = name.split("_")
            i = TOWERS.index(tower)
            if kind == "angle":
                dc = math.radians(1.0) * self.radius * np.array([-math.sin(a[i]), math.cos(a[i]), 0.0])
                g[:, i, k] = dm[:, i] @ dc
            elif kind == "endstop":
                g[:, i, k] = dm[:, i, 2]
            else:                                                         # arm: the carriage rises, the rod grows
                g[:, i, k] = dm[:, i, 2] * self.arms[i] / rise[i] + self.arms[i]
        return p, np.linalg.solve(dm, g)


def object_points(scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The 12 pairs of points (mm, z = 0) whose distances DELTA_ANALYZE measures on the calibration object.

    Returns ``(first, second)``, each (12, 3): six centre distances (from
    the inner ridge of the centre pillar out to the outer pillar's ridge
    along each pillar's direction), then six outer distances (along the
    direction two pillars on, across each outer pillar).
    """
    a = np.radians(OBJECT_ANGLES)
    u = np.column_stack([np.cos(a), np.sin(a), np.zeros(6)])
    inner, outer = OBJECT_RIDGE_RADIUS * scale, (OBJECT_OUTER_RADIUS + OBJECT_RIDGE_RADIUS) * scale
    across = np.roll(u, -2, axis=0)                 # each outer pillar is measured along the direction 120° on
    start = OBJECT_OUTER_RADIUS * scale * u
    first = np.vstack([inner * u, start + inner * across])
    second = np.vstack([outer * u, start + outer * across])
    return first, second


def analyze_distances(center_dists, center_pillar_widths, outer_dists, outer_pillar_widths,
                      scale: float = 1.0) -> np.ndarray:
    """(12,) the ridge-to-ridge distances (mm) from DELTA_ANALYZE's caliper readings, in :func:`object_points` order.

    Each reading is over a pillar: its width is taken off. The three centre
    pillar widths apply to the six centre readings in the order
    ``w1, w3, w2, w1, w3, w2`` (the pillars each reading crosses).
    """
    cw = np.asarray(center_pillar_widths, dtype=float)
    if len(center_dists) != 6 or len(cw) != 3 or len(outer_dists) != 6 or len(outer_pillar_widths) != 6:
        raise ValueError("DELTA_ANALYZE takes 6 centre distances, 3 centre pillar widths, 6 outer distances "
                         "and 6 outer pillar widths")
    center = np.asarray(center_dists, dtype=float) - cw[[0, 2, 1, 0, 2, 1]]
    outer = np.asarray(outer_dists, dtype=float) - np.asarray(outer_pillar_widths, dtype=float)
    return np.concatenate([center, outer])


def analyze_stable_pairs(model: KlipperDelta, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The stable positions ((12, 3), (12, 3)) of :func:`object_points` at ``model`` (DELTA_ANALYZE's conversion)."""
    first, second = object_points(scale)
    return model.stable_position(first), model.stable_position(second)
