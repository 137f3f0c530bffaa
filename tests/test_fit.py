"""The linearity check of a calibration: its shortcuts give the cost rises a direct evaluation gives."""
import math

import numpy as np
import pytest

from gcal.estimation.calibration import calibrate
from gcal.estimation.fit import linearity_rises
from gcal.estimation.graph import Problem, residual_blocks, retract_state
from gcal.estimation.lm import cost_and_weights
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from gcal.estimation.solve import nuisance_response


def _calibrated(spec, n, seed):
    rng = np.random.default_rng(seed)
    true = perturb_robot(TABLE_1, spec.layout(), spec.layout().names[:36], rng)
    campaign, _, _ = simulate_campaign(true, spec, n, rng, noise=Noise())
    problem = Problem(TABLE_1, campaign, spec.layout(), Noise())
    return problem, calibrate(problem, method=spec.describe())


def _direct_rises(problem, result, axes=4):
    """The rises by the definition: at each ±1σ point the poses' linear response, one Gauss-Newton step of the
    poses and lock variables at the moved point itself, and the cost of the residuals evaluated after it."""
    free = np.flatnonzero(result.identifiable)
    cov = result.covariance
    sd = np.sqrt(np.diag(cov))
    lam, U = np.linalg.eigh(cov / np.outer(sd, sd))
    response = nuisance_response(problem, result.blocks, free)
    cost0 = cost_and_weights(problem, result.blocks, None)[0]
    rises = []
    for j in np.argsort(lam)[::-1][:axes]:
        for sign in (1.0, -1.0):
            dg = sign * sd * math.sqrt(lam[j]) * U[:, j]
            moved = retract_state(result.state, response(dg), free)
            step = nuisance_response(problem, residual_blocks(problem, moved), free[:0])(np.zeros(0))
            after = residual_blocks(problem, retract_state(moved, step, free[:0]))
            rises.append(cost_and_weights(problem, after, None)[0] - cost0)
    return np.array(rises)


# Where the problem is linear the shortcuts (the held step in the solution's linearization, the cost linearized
# after it) are exact to rounding; a single locked S-joint is far from linear at this size (rises from 0.66 to 92,
# flagged), and there they move a rise by less than 1 % of itself (0.4 % measured).
@pytest.mark.parametrize("spec, seed, rel", [(MethodSpec("position"), 1, 1e-6),
                                             (MethodSpec("locked", locked=("U1", "S4")), 2, 1e-6),
                                             (MethodSpec("locked", locked=("S4",)), 3, 1e-2)])
def test_the_rises_equal_a_direct_evaluation_at_each_point(spec, seed, rel):
    problem, result = _calibrated(spec, 60, seed)
    free = np.flatnonzero(result.identifiable)
    direct = _direct_rises(problem, result)
    lo, hi = linearity_rises(problem, result.state, result.blocks, free, None, result.covariance, None)
    assert lo == pytest.approx(direct.min(), rel=rel) and hi == pytest.approx(direct.max(), rel=rel)
    linear = np.all(np.abs(direct / 0.5 - 1.0) <= 0.2)
    assert result.fit.linear == linear and linear == (rel < 1e-3)
