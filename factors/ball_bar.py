"""Telescopic ball bar: ``d_k = ‖T_k·p_e − p_b‖`` (m), the distance between two pivots.

A ball bar's one ball sits in a cup fixed on the base, at ``p_b`` in
``F_-1``; the other in a cup on the platform, at ``p_e`` in ``F_E``. Its
length is read at every configuration where it is mounted (CSV column
``ballbar``, metres). The two pivots are six extra unknowns of the geometry,
``bar_xA bar_yA bar_zA`` (``p_b``) and ``bar_xB bar_yB bar_zB`` (``p_e``),
placed among the method parameters of the priority order. Their nominal
values come from the robot file's table ``[ballbar]`` (``base = [x, y, z]``
in ``F_-1``, ``platform = [x, y, z]`` in ``F_E``); left out, the base pivot is
the centroid of the U-joint centres and the platform pivot the centroid of
the S-joint centres (a bar standing about upright between the two plates).

The distance does not depend on the legs: the geometry enters through the
leg factors that tie each pose to it. One equation per configuration.
"""
import math

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors._custom import geometry_columns, pose_geometry_factor
from gcal.factors.measurement import Measurement, NoiseKey, Parameter, add_noise, diagonal, fill

BASE_PIVOT = ("bar_xA", "bar_yA", "bar_zA")          # p_b in F_-1, m
PLATFORM_PIVOT = ("bar_xB", "bar_yB", "bar_zB")      # p_e in F_E, m
MAX_COORDINATE = 100.0                                # m, as for the robot's joints


def predict_bar_length(world_R_ee, world_t_ee, world_p_base, ee_p_platform, H=None):
    """``(n,)`` distances ``‖R·p_e + t − p_b‖`` in metres.

    ``world_R_ee (n, 3, 3)``, ``world_t_ee (n, 3)``, ``world_p_base (3,)``,
    ``ee_p_platform (3,)``. ``H`` receives ``[dd/dξ (n, 6), dd/dp_b (n, 3),
    dd/dp_e (n, 3)]``, with ``ξ = [ω, v]`` the pose's right perturbation.
    """
    v = world_R_ee @ ee_p_platform + world_t_ee - world_p_base
    d = np.sqrt(np.einsum("ni,ni->n", v, v))
    if H is not None:
        u = v / d[:, None]                                # unit vector p_b → T·p_e
        uR = np.einsum("ni,nij->nj", u, world_R_ee)       # uᵀR
        d_xi = np.concatenate([np.cross(ee_p_platform, uR), uR], axis=-1)   # uᵀ[−R[p_e]×, R]
        H[:] = [d_xi, -u, uR]
    return d


def residual_bar_length(world_R_ee, world_t_ee, g, layout, measured):
    """Error ``(n, 1)`` = predicted − measured length, ``H_pose (n, 1, 6)``, ``H_geom (n, 1, P)``.

    The pivots are read from ``g`` at the layout's ``bar_*`` entries.
    """
    base, platform = layout.indices(BASE_PIVOT), layout.indices(PLATFORM_PIVOT)
    H = []
    e = predict_bar_length(world_R_ee, world_t_ee, g[base], g[platform], H) - measured[:, 0]
    H_geom = geometry_columns(1, e.shape[0], layout.size)
    H_geom[:, 0, base] = H[1]
    H_geom[:, 0, platform] = H[2]
    return e[:, None], H[0][:, None, :], H_geom


def make_ball_bar_factor(pose_key, geometry_key, measured, layout, noise_model):
    """Factor on (``Pose3``, geometry) for one measured length ``measured`` (m)."""
    d = np.array([[float(measured)]])
    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_bar_length(R, t, g, layout, d))


class BallBar(Measurement):
    """The ball bar's length at the configurations where it is mounted."""

    def check_values(self, values, where):
        """A length is positive: a zero or negative one is a wrong sign or unit in the file, not noise."""
        bad = np.flatnonzero(values[:, 0] <= 0)          # NaN (not measured) compares False
        if bad.size:
            raise GcalInputError(f"{where} row {bad[0] + 1}: 'ballbar' is {values[bad[0], 0]:g} m; a ball bar's "
                                 "length is positive")

    def residual(self, problem, state, rows):
        return residual_bar_length(state.world_R_ee[rows], state.world_t_ee[rows], state.g, problem.layout,
                                   problem.campaign.measurements[self.field][rows])

    def factors(self, problem):
        c = problem.campaign
        rows = np.flatnonzero(self.row_mask(c))
        return [make_ball_bar_factor(keys.pose(k), keys.GEOMETRY, c.measurements[self.field][k, 0], problem.layout,
                                     diagonal(s)) for k, s in zip(rows, self.factor_sigmas(problem, rows))]

    def nominal_parameters(self, base, platform):
        return dict(zip(BASE_PIVOT + PLATFORM_PIVOT, np.r_[np.mean(base, axis=0), np.mean(platform, axis=0)]))

    def read_robot_table(self, table, where):
        if not isinstance(table, dict) or set(table) - {"base", "platform"}:
            raise GcalInputError(f"{where} must hold only 'base = [x, y, z]' and 'platform = [x, y, z]' (m)")
        values = {}
        for key, names in (("base", BASE_PIVOT), ("platform", PLATFORM_PIVOT)):
            if key in table:
                values |= dict(zip(names, checked_point(table[key], f"{where} {key!r}")))
        return values

    def robot_table_toml(self, values):
        lines = [f"{key} = [{', '.join(repr(float(values[n])) for n in names)}]"
                 for key, names in (("base", BASE_PIVOT), ("platform", PLATFORM_PIVOT))
                 if all(n in values for n in names)]
        return "\n".join([f"[{self.robot_table}]"] + lines) if lines else ""

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        pivots = self.values(robot)
        d = predict_bar_length(world_R_ee, world_t_ee, np.array([pivots[n] for n in BASE_PIVOT]),
                               np.array([pivots[n] for n in PLATFORM_PIVOT]))
        return fill(which, add_noise(d[:, None], rng, noise, "ballbar"))


def checked_point(value, where):
    """Three finite numbers within ±:data:`MAX_COORDINATE` m."""
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
        raise GcalInputError(f"{where} must be [x, y, z], three numbers in metres, got {value!r}"[:200])
    if not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE for x in value):
        raise GcalInputError(f"{where} must be finite and within ±{MAX_COORDINATE:g} m, got {value!r}")
    return [float(x) for x in value]


MEASUREMENT = BallBar(
    name="ballbar", field="ballbar", columns=("ballbar",), units="m", bound=1e4,
    noise=(NoiseKey("ballbar", 1e-6, "m", "telescopic ball bar length"),), methods=(("ballbar", ""),),
    label="ball bar lengths", display_units="µm", display_scale=1e6, column_rank=6,
    parameters=tuple(Parameter(n, "m", "ball bar pivot on the base, in F_-1") for n in BASE_PIVOT)
    + tuple(Parameter(n, "m", "ball bar pivot on the platform, in F_E") for n in PLATFORM_PIVOT),
    robot_table="ballbar")
