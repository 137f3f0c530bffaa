"""The Levenberg-Marquardt loop's gradient test, against the whole whitened Jacobian."""
import numpy as np
import pytest

from gcal.io.campaign import Campaign
from gcal.estimation.graph import Problem, gaussian_graph, initial_state, residual_blocks
from gcal.estimation.lm import Robust, cost_and_weights, scaled_gradient
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure, perturb_robot, sample_locked_ujoint, sample_poses


def _problem():
    """Positions, encoder angles and a locked U-joint, measured on a robot that differs from nominal."""
    rng = np.random.default_rng(7)
    spec = MethodSpec("encoders", encoders=((1, 1), (4, 2)))
    layout = spec.layout()
    true = perturb_robot(TABLE_1, layout, layout.names[:36], rng)
    R, t = sample_poses(true, 30, rng)
    Ru, tu = sample_locked_ujoint(true, 2, 10, rng)
    parts = [measure(true, MethodSpec("position"), R[:15], t[:15], rng, Noise()),
             measure(true, spec, R[15:], t[15:], rng, Noise()),
             measure(true, MethodSpec("locked", locked=("U2",)), Ru, tu, rng, Noise(), lock="U2", lock_set=0)]
    return Problem(TABLE_1, Campaign.concatenate(parts), layout, Noise())


@pytest.mark.parametrize("robust", [False, True])
def test_the_scaled_gradient_is_the_largest_cosine_of_the_residuals_with_a_jacobian_column(robust):
    problem = _problem()
    blocks = residual_blocks(problem, initial_state(problem))
    weights = cost_and_weights(problem, blocks, Robust("cauchy", 2.0))[1] if robust else None
    free = np.arange(0, problem.layout.size, 2)                       # every other parameter
    A, b = gaussian_graph(problem, blocks, free, weights=weights).jacobian()   # whitened rows, b = −r
    norms = np.linalg.norm(A, axis=0)
    used = norms > 0
    expected = np.max(np.abs(A[:, used].T @ b) / (norms[used] * np.linalg.norm(b)))
    assert 0.0 < expected < 1.0
    assert scaled_gradient(problem, blocks, free, weights) == pytest.approx(expected, rel=1e-10)
