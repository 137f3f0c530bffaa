"""Bed probe: the probe's trigger point touches the bed, ``h(T_k·o) = h_k`` (m).

The probe's trigger point is ``o`` in ``F_E`` (``probe_ox probe_oy probe_oz``, from the tool point; all
zero for a height measured at the nozzle itself). The bed is the plane
``z = bed_z + bed_tx·x + bed_ty·y`` of ``F_-1`` (its height at the base origin and its slopes, m/m), and
the height of a point ``p`` above it, along its unit normal, is

    h(p) = (p_z − bed_z − bed_tx·p_x − bed_ty·p_y) / √(1 + bed_tx² + bed_ty²).

The CSV column ``probe_z`` holds the measured height ``h_k`` (the probe's trigger height at the
configuration where it triggered). The six numbers are unknowns of the geometry; their nominal values come
from the robot file's table ``[probe]`` (``offset = [x, y, z]`` in ``F_E``, ``bed = [z, tx, ty]``), else 0.
On a platform that rotates, ``probe_oz`` and ``bed_z`` change the heights differently; on an effector that
stays level (a delta with exact parallelograms) they move every height alike, and identify holds one of
them by the priority order. One equation per configuration.
"""
import math

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors._custom import geometry_columns, pose_geometry_factor
from gcal.factors.measurement import Measurement, NoiseKey, Parameter, add_noise, diagonal, fill
from gcal.model.lie import skew

OFFSET = ("probe_ox", "probe_oy", "probe_oz")        # o in F_E, m
BED = ("bed_z", "bed_tx", "bed_ty")                  # the bed plane in F_-1: m, m/m, m/m
MAX_COORDINATE = 100.0                                # m, as for the robot's joints
MAX_SLOPE = 1.0                                       # a bed tilted by more than 45° is no bed


def predict_height(world_R_ee, world_t_ee, ee_p_probe, bed, H=None):
    """``(n,)`` heights ``h(R·o + t)`` of the probe point above the bed ``bed = (z, tx, ty)``, m.

    ``H`` receives ``[dh/dξ (n, 6), dh/do (n, 3), dh/dbed (n, 3)]``, with ``ξ = [ω, v]`` the pose's right
    perturbation.
    """
    z0, tx, ty = bed
    p = world_R_ee @ ee_p_probe + world_t_ee
    norm = math.sqrt(1.0 + tx * tx + ty * ty)
    w = p[:, 2] - z0 - tx * p[:, 0] - ty * p[:, 1]
    h = w / norm
    if H is not None:
        dh_dp = np.array([-tx, -ty, 1.0]) / norm
        dR = dh_dp @ world_R_ee                                       # dh/dp·R, (n, 3)
        d_xi = np.concatenate([-dR @ skew(ee_p_probe), dR], axis=-1)   # dp/dξ = [−R[o]×, R]
        d_bed = np.column_stack([np.full(len(h), -1.0 / norm), -p[:, 0] / norm - h * tx / norm ** 2,
                                 -p[:, 1] / norm - h * ty / norm ** 2])
        H[:] = [d_xi, dR, d_bed]
    return h


def residual_height(world_R_ee, world_t_ee, g, layout, measured):
    """Error ``(n, 1)`` = predicted − measured height, ``H_pose (n, 1, 6)``, ``H_geom (n, 1, P)``."""
    offset, bed = layout.indices(OFFSET), layout.indices(BED)
    H = []
    e = predict_height(world_R_ee, world_t_ee, g[offset], g[bed], H) - measured[:, 0]
    H_geom = geometry_columns(1, e.shape[0], layout.size)
    H_geom[:, 0, offset] = H[1]
    H_geom[:, 0, bed] = H[2]
    return e[:, None], H[0][:, None, :], H_geom


def make_probe_factor(pose_key, geometry_key, measured, layout, noise_model):
    """Factor on (``Pose3``, geometry) for one measured height ``measured`` (m)."""
    h = np.array([[float(measured)]])
    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_height(R, t, g, layout, h))


class Probe(Measurement):
    """The probe's trigger height above the bed at the configurations where it triggered."""

    def residual(self, problem, state, rows):
        return residual_height(state.world_R_ee[rows], state.world_t_ee[rows], state.g, problem.layout,
                               problem.campaign.measurements[self.field][rows])

    def factors(self, problem):
        c, model = problem.campaign, diagonal([problem.noise.probe])
        return [make_probe_factor(keys.pose(k), keys.GEOMETRY, c.measurements[self.field][k, 0], problem.layout,
                                  model) for k in np.flatnonzero(self.row_mask(c))]

    def nominal_parameters(self, base, platform):
        return dict.fromkeys(OFFSET + BED, 0.0)

    def read_robot_table(self, table, where):
        if not isinstance(table, dict) or set(table) - {"offset", "bed"}:
            raise GcalInputError(f"{where} must hold only 'offset = [x, y, z]' (m) and 'bed = [z, tx, ty]' "
                                 "(m, m/m, m/m)")
        values = {}
        for key, names, bound in (("offset", OFFSET, (MAX_COORDINATE,) * 3),
                                  ("bed", BED, (MAX_COORDINATE, MAX_SLOPE, MAX_SLOPE))):
            if key in table:
                values |= dict(zip(names, _three(table[key], f"{where} {key!r}", bound)))
        return values

    def robot_table_toml(self, values):
        lines = [f"{key} = [{', '.join(repr(float(values[n])) for n in names)}]"
                 for key, names in (("offset", OFFSET), ("bed", BED)) if all(n in values for n in names)]
        return "\n".join([f"[{self.robot_table}]"] + lines) if lines else ""

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        v = self.values(robot)
        h = predict_height(world_R_ee, world_t_ee, np.array([v[n] for n in OFFSET]), tuple(v[n] for n in BED))
        return fill(which, add_noise(h[:, None], rng, noise, "probe"))


def _three(value, where, bounds):
    """Three finite numbers, each within its bound."""
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
        raise GcalInputError(f"{where} must be three numbers, got {value!r}"[:200])
    for x, bound in zip(value, bounds):
        if not (math.isfinite(x) and abs(x) <= bound):
            raise GcalInputError(f"{where} must be finite and within ±{bound:g}, got {value!r}"[:200])
    return [float(x) for x in value]


MEASUREMENT = Probe(
    name="probe", field="probe", columns=("probe_z",), units="m", bound=1e4,
    noise=(NoiseKey("probe", 1e-5, "m", "bed probe trigger height"),), methods=(("probe", ""),),
    label="probe heights", display_units="µm", display_scale=1e6, column_rank=7,
    parameters=tuple(Parameter(n, "m", "probe trigger point from the tool point, in F_E") for n in OFFSET)
    + (Parameter("bed_z", "m", "bed height at the base origin, in F_-1"),
       Parameter("bed_tx", "m/m", "bed slope along x"), Parameter("bed_ty", "m/m", "bed slope along y")),
    robot_table="probe")
