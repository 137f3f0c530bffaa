"""Two-inclinometer factor, §4.3: ``α_j = asin(z_-1 · R_k·u_j)``.

``u1 = x_E``, ``u2 = cos γ·x_E + sin γ·y_E``; ``γ`` (the angle between the two
sensor axes) is the one unknown this type declares: ``gamma`` in the parameter
layout, ``robot.measured["gamma"]``, and the robot file's top-level key
``gamma`` (written only when it is not π/2, the value a file without it gets).
"""
import math

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors._custom import geometry_columns, pose_geometry_factor
from gcal.factors.measurement import Measurement, NoiseKey, Parameter, add_noise, diagonal, fill
from gcal.model.file_values import number
from gcal.model.lie import skew

GAMMA = "gamma"                  # its name in the layout, in Robot.measured and in the robot file
DEFAULT_GAMMA = math.pi / 2      # rad: the inclinometer axes of a file that gives no gamma are at right angles
MIN_GAMMA = 0.01                 # rad: closer to 0 or π the two inclinometer axes coincide


def predict_inclinations(world_R_ee, gamma, H=None):
    """``(n, 2)`` angles ``[α1, α2]`` in radians.

    ``H`` receives ``[dα/dξ (n, 2, 6), dα/dγ (n, 2)]``. The platform position
    has no effect (§4.3), so the ``v`` columns are zero.
    """
    u = np.array([[1.0, 0.0, 0.0], [np.cos(gamma), np.sin(gamma), 0.0]])
    zR = world_R_ee[:, 2, :]                      # z_-1ᵀ R, (n, 3)
    s = zR @ u.T                                  # (n, 2)
    alpha = np.arcsin(np.clip(s, -1.0, 1.0))
    if H is not None:
        inv_cos = 1.0 / np.sqrt(np.maximum(1.0 - s**2, 1e-300))
        d_xi = np.zeros(world_R_ee.shape[:1] + (2, 6))
        d_xi[:, :, :3] = -np.einsum("ni,jik->njk", zR, skew(u)) * inv_cos[..., None]   # −zᵀR[u]×
        d_gamma = np.zeros_like(s)
        d_gamma[:, 1] = (zR @ np.array([-np.sin(gamma), np.cos(gamma), 0.0])) * inv_cos[:, 1]
        H[:] = [d_xi, d_gamma]
    return alpha


def residual_inclinations(world_R_ee, g, layout, gamma_nominal, alpha_measured):
    """Error ``(n, 2)``, ``H_pose (n, 2, 6)``, ``H_geom (n, 2, P)``.

    ``γ`` is read from ``g`` if the layout holds it, else ``gamma_nominal`` is used.
    """
    k = layout.measured_index(GAMMA)
    gamma = gamma_nominal if k is None else g[k]
    H = []
    e = predict_inclinations(world_R_ee, gamma, H) - alpha_measured
    H_geom = geometry_columns(2, e.shape[0], layout.size)
    if k is not None:
        H_geom[:, :, k] = H[1]
    return e, H[0], H_geom


def make_inclinometer_factor(pose_key, geometry_key, alpha_measured, layout, gamma_nominal, noise_model):
    """Factor on (``Pose3``, geometry) for the two angles ``alpha_measured`` ``(2,)``."""
    a = np.asarray(alpha_measured, dtype=float)[None]

    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_inclinations(R, g, layout, gamma_nominal, a))


class Inclinometers(Measurement):
    """Two inclinometer angles ``alpha1 alpha2`` per configuration; ``gamma`` from the layout or the robot."""

    def residual(self, problem, state, rows):
        return residual_inclinations(state.world_R_ee[rows], state.g, problem.layout, gamma_of(problem.robot),
                                     problem.campaign.alpha[rows])

    def factors(self, problem):
        c = problem.campaign
        rows = np.flatnonzero(self.row_mask(c))
        gamma = gamma_of(problem.robot)
        return [make_inclinometer_factor(keys.pose(k), keys.GEOMETRY, c.alpha[k], problem.layout, gamma, diagonal(s))
                for k, s in zip(rows, self.factor_sigmas(problem, rows))]

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        out = np.full(which.shape, np.nan)
        rows = which.any(axis=1)
        out[rows] = add_noise(predict_inclinations(world_R_ee[rows], gamma_of(robot)), rng, noise, "angle")
        return fill(which, out)

    def nominal_parameters(self, base, platform):
        return {GAMMA: DEFAULT_GAMMA}

    def read_robot_keys(self, data, n_legs):
        if GAMMA not in data:
            return {}
        gamma = number(data[GAMMA], GAMMA)
        if not (MIN_GAMMA <= gamma <= math.pi - MIN_GAMMA):
            raise GcalInputError(f"'gamma' (angle between the two inclinometer axes) must be in (0, π), at least "
                                 f"{MIN_GAMMA:g} rad from either end; got {gamma!r}")
        return {GAMMA: gamma}

    def robot_keys_toml(self, values, n_legs):
        gamma = values.get(GAMMA, DEFAULT_GAMMA)
        return [] if gamma == DEFAULT_GAMMA else [f"{GAMMA} = {gamma!r}"]


def gamma_of(robot) -> float:
    """The angle between the two inclinometer axes of ``robot`` (rad): its own, else π/2."""
    return robot.measured.get(GAMMA, DEFAULT_GAMMA)


MEASUREMENT = Inclinometers(
    name="angle", field="alpha", columns=("alpha1", "alpha2"), units="rad", bound=np.pi / 2,
    noise=(NoiseKey("angle", 2e-5, "rad", "inclinometer and U-joint encoder angles"),),
    methods=(("inclinometers", "4.3"),), label="inclinometer angles", display_units="µrad", display_scale=1e6,
    column_rank=3, parameters=(Parameter(GAMMA, "rad", "angle between the two inclinometer axes"),),
    robot_keys=(GAMMA,))
