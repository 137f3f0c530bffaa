"""gcal's Levenberg-Marquardt loop against GTSAM's own optimizer on the same CustomFactor graph.

Run: ``python benchmarks/gtsam_lm.py [--method locked --locked S4] [--configs N]``.
Both start from the nominal robot, hold the same gauge (GTSAM: a tight prior on
the held parameters) and stop at a relative cost decrease of 1e-10.
"""
import argparse
import time

import gtsam
import numpy as np

from gcal.factors.registry import geometry_vector
from gcal.factors import keys
from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem, build_graph, initial_state
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import identify_method
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign


def gauge_factor(held, nominal):
    def error(this, values, H):
        g = values.atVector(keys.GEOMETRY)
        if H is not None:
            J = np.zeros((len(held), len(g)))
            J[np.arange(len(held)), held] = 1.0
            H[0] = J
        return g[held] - nominal[held]
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(len(held), 1e-9), [keys.GEOMETRY], error)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--method", default="locked")
    p.add_argument("--locked", default="S4")
    p.add_argument("--encoders")
    p.add_argument("--configs", type=int, default=228)
    p.add_argument("--seed", type=int, default=3)
    a = p.parse_args()
    spec = MethodSpec.from_options(a.method, a.locked if a.method == "locked" else None, a.encoders)
    rng = np.random.default_rng(a.seed)
    design = identify_method(TABLE_1, spec, seed=a.seed)
    true = perturb_robot(TABLE_1, spec.layout(), design.identifiable, rng)
    campaign, _, _ = simulate_campaign(true, spec, a.configs, rng, noise=Noise())
    problem = Problem(TABLE_1, campaign, spec.layout(), Noise())

    t0 = time.perf_counter()
    ours = calibrate(problem, method=spec.describe(), design=design)
    t_ours = time.perf_counter() - t0

    graph = build_graph(problem)
    held = np.array([problem.layout.index(n) for n in design.non_identifiable])
    graph.add(gauge_factor(held, geometry_vector(TABLE_1, problem.layout)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(200)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(0.0)
    params.setLinearSolverType("MULTIFRONTAL_QR")
    t0 = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial_state(problem).values(), params)
    theirs = optimizer.optimize()
    t_theirs = time.perf_counter() - t0
    g_theirs = theirs.atVector(keys.GEOMETRY)

    print(f"{spec.describe()}, {a.configs} configurations, seed {a.seed}")
    print(f"gcal LM:  {ours.iterations:3d} iterations  {t_ours:6.2f} s  cost {ours.cost:.4f}")
    print(f"GTSAM LM: {optimizer.iterations():3d} iterations  {t_theirs:6.2f} s  cost {graph.error(theirs):.4f}")
    print(f"largest difference of the estimates: {np.abs(ours.estimate - g_theirs).max():.2e} "
          f"(largest σ {ours.std.max():.2e})")


if __name__ == "__main__":
    main()
