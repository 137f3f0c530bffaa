"""Two-inclinometer factor, §4.3: ``α_j = asin(z_-1 · R_k·u_j)``.

``u1 = x_E``, ``u2 = cos γ·x_E + sin γ·y_E``; ``γ`` (the angle between the two
sensor axes) is a parameter of the geometry vector when the layout has it.
"""
import numpy as np

from gcal.factors import keys
from gcal.factors._custom import geometry_columns, pose_geometry_factor
from gcal.factors.measurement import Measurement, NoiseKey, add_noise, diagonal, fill
from gcal.model.lie import skew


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
    gamma = g[layout.gamma_index] if layout.gamma else gamma_nominal
    H = []
    e = predict_inclinations(world_R_ee, gamma, H) - alpha_measured
    H_geom = geometry_columns(2, e.shape[0], layout.size)
    if layout.gamma:
        H_geom[:, :, layout.gamma_index] = H[1]
    return e, H[0], H_geom


def make_inclinometer_factor(pose_key, geometry_key, alpha_measured, layout, gamma_nominal, noise_model):
    """Factor on (``Pose3``, geometry) for the two angles ``alpha_measured`` ``(2,)``."""
    a = np.asarray(alpha_measured, dtype=float)[None]

    return pose_geometry_factor(noise_model, pose_key, geometry_key,
                                lambda R, t, g: residual_inclinations(R, g, layout, gamma_nominal, a))


class Inclinometers(Measurement):
    """Two inclinometer angles ``alpha1 alpha2`` per configuration; ``gamma`` from the layout or the robot."""

    def residual(self, problem, state, rows):
        return residual_inclinations(state.world_R_ee[rows], state.g, problem.layout, problem.robot.gamma,
                                     problem.campaign.alpha[rows])

    def factors(self, problem):
        c = problem.campaign
        rows = np.flatnonzero(self.row_mask(c))
        return [make_inclinometer_factor(keys.pose(k), keys.GEOMETRY, c.alpha[k], problem.layout, problem.robot.gamma,
                                         diagonal(s)) for k, s in zip(rows, self.factor_sigmas(problem, rows))]

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        out = np.full(which.shape, np.nan)
        rows = which.any(axis=1)
        out[rows] = add_noise(predict_inclinations(world_R_ee[rows], robot.gamma), rng, noise, "angle")
        return fill(which, out)


MEASUREMENT = Inclinometers(
    name="angle", field="alpha", columns=("alpha1", "alpha2"), units="rad", bound=np.pi / 2,
    noise=(NoiseKey("angle", 2e-5, "rad", "inclinometer and U-joint encoder angles"),),
    methods=(("inclinometers", "4.3"),), label="inclinometer angles", display_units="µrad", display_scale=1e6,
    column_rank=3)
