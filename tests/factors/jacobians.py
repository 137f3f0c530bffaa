"""Shared set-up and checks for the factor tests.

Configurations are drawn near the home pose of the paper's Table 1 robot; the
analytic Jacobians of a factor are compared with
``gtsam.utils.numerical_derivative`` (central differences on each variable's
retraction, so a ``Pose3`` block is in the tangent ``[ω, v]``).
"""
import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11

from gcal.factors.registry import geometry_vector
from gcal.model.kinematics import home_pose
from gcal.model.robot import TABLE_1
from tests.tolerances import ROUNDING

DELTA = 1e-6   # numerical derivative step
ATOL = 1e-7    # absolute tolerance on every Jacobian entry


def unit_noise(dim: int):
    return gtsam.noiseModel.Unit.Create(dim)


def near_home_pose(rng, angle=0.2, offset=0.05) -> gtsam.Pose3:
    """The home pose of Table 1, rotated by ~``angle`` rad and shifted by ~``offset`` m."""
    R, t = home_pose(TABLE_1)
    return gtsam.Pose3(gtsam.Rot3(R).retract(rng.normal(scale=angle, size=3)),
                       t + rng.normal(scale=offset, size=3))


def perturbed_geometry(rng, layout, scale=0.01) -> np.ndarray:
    """Table 1's parameter vector in ``layout`` order plus ~``scale`` noise."""
    return geometry_vector(TABLE_1, layout) + rng.normal(scale=scale, size=layout.size)


def spec_base_frame(base_p_a) -> np.ndarray:
    """``R_0`` written from docs/model.md: x along A1→A2, z along x × (A6 − A1), y = z × x."""
    x = base_p_a[1] - base_p_a[0]
    x = x / np.linalg.norm(x)
    z = np.cross(x, base_p_a[5] - base_p_a[0])
    z = z / np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def pose_with_ujoint_angles(rng, g, leg, theta1, theta2, length=1.0) -> gtsam.Pose3:
    """A pose whose leg ``leg`` (1-based) has U-joint angles ``θ1, θ2`` (docs/model.md).

    The platform orientation is random near level; the translation puts
    ``T·B_leg`` at ``A_leg + length·R_0·Rx(θ1)·Ry(θ2)·e_z``.
    """
    base = g[:18].reshape(6, 3)
    ee_p_b = g[18 + 3 * (leg - 1):18 + 3 * leg]
    d0 = (gtsam.Rot3.Rx(theta1) * gtsam.Rot3.Ry(theta2)).matrix()[:, 2]
    R = gtsam.Rot3.Expmap(rng.normal(scale=0.2, size=3))
    p = base[leg - 1] + length * spec_base_frame(base) @ d0
    return gtsam.Pose3(R, p - R.matrix() @ ee_p_b)


def values_from(assignment: dict) -> gtsam.Values:
    values = gtsam.Values()
    for key, value in assignment.items():
        values.insert(key, value)
    return values


def assert_linearization_consistent(factor, assignment):
    """The error without Jacobians is 1-D and equals −b of the linearized factor (unit noise)."""
    values = values_from(assignment)
    error = factor.unwhitenedError(values)
    A, b = factor.linearize(values).jacobian()
    assert error.shape == (factor.dim(),)
    assert A.shape == (factor.dim(), sum(_dim(assignment[k]) for k in factor.keys()))
    np.testing.assert_allclose(b, -error, rtol=0, atol=ROUNDING)


def assert_jacobians_match_numerical(factor, assignment, delta=DELTA, atol=ATOL):
    """Every block of ``factor.linearize`` equals the numerical derivative of ``unwhitenedError``."""
    linear = factor.linearize(values_from(assignment))
    A, _ = linear.jacobian()
    column = 0
    for key in linear.keys():
        def error_at(x, key=key):
            return factor.unwhitenedError(values_from({**assignment, key: x}))

        numerical = numericalDerivative11(error_at, assignment[key], delta)
        block = A[:, column:column + numerical.shape[1]]
        np.testing.assert_allclose(block, numerical, rtol=0, atol=atol,
                                   err_msg=f"Jacobian block of {gtsam.DefaultKeyFormatter(key)}")
        column += numerical.shape[1]
    assert column == A.shape[1]


def _dim(value) -> int:
    return value.size if isinstance(value, np.ndarray) else value.dim()


def assert_factors_equal_block(measurement, spec, sigma, residual, seed=3):
    """The campaign's one Block of ``measurement`` equals its factors' errors and Jacobians, row by row.

    A campaign of 8 configurations of Table 1 simulated for ``spec``, the geometry moved 1 mm off nominal;
    ``residual(R, t, g, layout, measured)`` is the type's batched residual, ``sigma`` its noise.
    """
    from gcal.estimation.graph import Problem, initial_state
    from gcal.io.noise import Noise
    from gcal.simulation.simulator import simulate_campaign
    campaign, _, _ = simulate_campaign(TABLE_1, spec, 8, np.random.default_rng(seed), noise=Noise())
    problem = Problem(TABLE_1, campaign, spec.layout())
    state = initial_state(problem)
    state.g += np.random.default_rng(seed + 1).normal(scale=1e-3, size=state.g.size)
    [block] = measurement.blocks(problem, state)
    values = state.values()
    for row, factor in zip(block.rows, measurement.factors(problem)):
        A, b = factor.linearize(values).jacobian()
        np.testing.assert_allclose(-b * sigma, block.error[row], rtol=0, atol=ROUNDING)
        np.testing.assert_allclose(A * sigma, np.hstack([block.H_pose[row], block.H_geom[row]]), rtol=0, atol=1e-12)
    e, _, _ = residual(state.world_R_ee, state.world_t_ee, state.g, problem.layout,
                       campaign.measurements[measurement.field])
    np.testing.assert_array_equal(e, block.error)
def method_identifiability(spec, method: str):
    """What ``spec`` identifies on Table 1: its default number of configurations, seed 0, legs exact."""
    from gcal.estimation.graph import Problem, initial_state
    from gcal.estimation.identifiability import identify_problem
    from gcal.simulation.simulator import simulate_campaign
    campaign, R, t = simulate_campaign(TABLE_1, spec, spec.default_configurations(), np.random.default_rng(0))
    problem = Problem(TABLE_1, campaign, spec.layout())
    return identify_problem(problem, initial_state(problem, guess=(R, t)), method=method)


def assert_within_4_sigma(result, truth, layout, names):
    """Every parameter ``names`` of the calibration ``result`` has a σ and is within 4σ of the robot ``truth``."""
    idx = layout.indices(names)
    z = (result.estimate[idx] - geometry_vector(truth, layout)[idx]) / result.std[idx]
    assert np.all(result.std[idx] > 0)
    assert np.abs(z).max() < 4, dict(zip(names, np.round(z, 2)))
