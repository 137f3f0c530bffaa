"""The batched Schur step and marginal information equal GTSAM's elimination of the whole graph."""
import json
from dataclasses import replace

import numpy as np
import pytest

from gcal.estimation import schur

from gcal.estimation import solve
from gcal.estimation.calibration import Robust, cost_and_weights, calibrate
from gcal.estimation.fit import linearity_rises
from gcal.analysis.design import design_identifiability
from gcal.io.campaign import Campaign
from gcal.cli import main
from gcal.estimation.frame import registration
from gcal.estimation.graph import Problem, initial_state, residual_blocks
from gcal.model.lie import Frames, identity
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import frame_layout
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import (measure, perturb_robot, sample_locked_sjoint, sample_locked_ujoint, sample_poses,
                           simulate_campaign)
from gcal.estimation.solve import marginal_information, solve_step

SPECS = {
    "pose": MethodSpec("pose"),
    "position": MethodSpec("position"),
    "inclinometers": MethodSpec("inclinometers"),
    "locked-U1": MethodSpec("locked", locked=("U1",)),
    "locked-S4": MethodSpec("locked", locked=("S4",)),
    "locked-U1-S4": MethodSpec("locked", locked=("U1", "S4")),
    "encoders-1.1": MethodSpec("encoders", encoders=((1, 1),)),
    "encoders-6": MethodSpec("encoders", encoders=((1, 1), (1, 2), (2, 1), (3, 2), (5, 1), (6, 2))),
}


def _mixed():
    """Rows of every measurement type, two lock sets, measured on a robot that differs from nominal."""
    rng = np.random.default_rng(4)
    layout = Layout(measured=("gamma", "t1off2", "t2off5"))
    true = perturb_robot(TABLE_1, layout, layout.names, rng)
    R, t = sample_poses(true, 40, rng)
    parts = [measure(true, MethodSpec("pose"), R[:10], t[:10], rng, Noise()),
             measure(true, MethodSpec("position"), R[10:20], t[10:20], rng, Noise()),
             measure(true, MethodSpec("inclinometers"), R[20:30], t[20:30], rng, Noise()),
             measure(true, MethodSpec("encoders", encoders=((2, 1), (5, 2), (1, 1))), R[30:], t[30:], rng, Noise())]
    Ru, tu = sample_locked_ujoint(true, 3, 12, rng)
    Rs, ts = sample_locked_sjoint(true, 6, 12, rng)
    parts.append(measure(true, MethodSpec("locked", locked=("U3",)), Ru, tu, rng, Noise(), lock="U3", lock_set=0))
    parts.append(measure(true, MethodSpec("locked", locked=("S6",)), Rs, ts, rng, Noise(), lock="S6", lock_set=1))
    return Problem(TABLE_1, Campaign.concatenate(parts), layout, Noise())


def _in_tracker(method):
    """A campaign measured by an instrument 2 m and 30° away, with its frame (and a target's) estimated."""
    spec = MethodSpec(method)
    rng = np.random.default_rng(2)
    layout = frame_layout(spec)
    true = perturb_robot(TABLE_1, layout, spec.layout().names[:36], rng)
    Rz = np.array([[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0], [0, 0, 1]])
    frames = Frames(Rz, np.array([2.0, 0.0, 0.5]), *identity())
    campaign, _, _ = simulate_campaign(true, spec, 60, rng, noise=Noise(), frames=frames)
    origin = registration(TABLE_1, campaign, target=layout.target)
    return Problem(TABLE_1, campaign, layout, Noise(), frame_origin=origin), spec.describe()


def _problem(name):
    if name == "mixed":
        return _mixed(), "mixed"
    if name.endswith("-in-tracker"):
        return _in_tracker(name.split("-")[0])
    spec = SPECS[name]
    rng = np.random.default_rng(1)
    true = perturb_robot(TABLE_1, spec.layout(), spec.layout().names[:36], rng)
    campaign, _, _ = simulate_campaign(true, spec, 60, rng, noise=Noise())
    return Problem(TABLE_1, campaign, spec.layout(), Noise()), spec.describe()


@pytest.fixture(scope="module", params=list(SPECS) + ["mixed", "position-in-tracker", "pose-in-tracker"])
def linearized(request):
    """``(problem, blocks at the nominal robot, free geometry columns, robust weights)``."""
    problem, method = _problem(request.param)
    ident = design_identifiability(problem, method=method)
    free = np.array(sorted(problem.layout.names.index(n) for n in ident.identifiable))
    blocks = residual_blocks(problem, initial_state(problem))      # nominal robot: every residual non-zero
    _, weights = cost_and_weights(problem, blocks, Robust("huber", 1.0))
    assert min(w.min() for w in weights.values()) < 0.5            # the kernel does reweight
    return problem, blocks, free, weights


def relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def step_difference(a, b):
    return max([relative(a.pose, b.pose), relative(a.geometry, b.geometry)]
               + [relative(a.lock[s], b.lock[s]) for s in b.lock])


@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize("damping", [0.0, 1e-3])
def test_the_qr_step_equals_gtsams_full_elimination(linearized, damping, robust):
    problem, blocks, free, weights = linearized
    w = weights if robust else None
    reference = solve_step(problem, blocks, free, weights=w, damping=damping, solver="gtsam")
    step = solve_step(problem, blocks, free, weights=w, damping=damping, elimination="qr")
    assert set(step.lock) == set(reference.lock) == set(problem.lock_sets)
    assert step_difference(step, reference) < 1e-10


@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize("damping", [0.0, 1e-3])
def test_the_cholesky_step_equals_it_to_its_squared_condition(linearized, damping, robust):
    # Normal equations of the reduced system: rounding times cond², 1e-10 to 3e-9 relative without
    # lock sets and up to 1e-8 with one (a single locked S-joint is solved by QR instead).
    problem, blocks, free, weights = linearized
    w = weights if robust else None
    reference = solve_step(problem, blocks, free, weights=w, damping=damping, solver="gtsam")
    step = solve_step(problem, blocks, free, weights=w, damping=damping)
    assert step_difference(step, reference) < (1e-7 if problem.lock_sets else 1e-8)


def covariance_of_information(W):
    R = np.linalg.qr(W, mode="r")
    R_inv = np.linalg.solve(R, np.eye(len(R)))
    return R_inv @ R_inv.T


@pytest.mark.parametrize("robust", [False, True])
def test_the_marginal_information_equals_gtsams(linearized, robust):
    problem, blocks, free, weights = linearized
    w = weights if robust else None
    reference = marginal_information(problem, blocks, free, weights=w, solver="gtsam")
    W = marginal_information(problem, blocks, free, weights=w)
    assert W.shape[1] == len(free) and W.shape[0] < reference.shape[0]   # reduced, not the stacked rows
    assert relative(covariance_of_information(W), covariance_of_information(reference)) < 1e-10
    assert relative(W.T @ W, reference.T @ reference) < 1e-10


def test_configurations_split_across_chunks_give_the_same_step(linearized, monkeypatch):
    # Only the order of the sums changes: rounding, times the condition of a single locked S-joint (1e8).
    problem, blocks, free, weights = linearized
    whole = solve_step(problem, blocks, free, weights=weights, damping=1e-3, elimination="qr")
    W_whole = marginal_information(problem, blocks, free, weights=weights)
    monkeypatch.setattr(schur, "CHUNK", 7)
    assert step_difference(solve_step(problem, blocks, free, weights=weights, damping=1e-3, elimination="qr"),
                           whole) < 1e-10
    W = marginal_information(problem, blocks, free, weights=weights)
    assert relative(W.T @ W, W_whole.T @ W_whole) < 1e-12


@pytest.mark.parametrize("name", ["position", "locked-U1-S4"])
def test_calibrate_gives_the_same_result_with_either_solver(name):
    problem, method = _problem(name)
    schur = calibrate(problem, method=method)
    full = calibrate(problem, method=method, solver="gtsam")
    assert schur.converged and full.converged
    # Both stop within the same tolerance of the optimum (relative cost decrease 1e-10): 1e-4 σ apart.
    free = schur.identifiable
    assert np.all(np.abs(schur.estimate - full.estimate)[free] < 1e-3 * full.std[free])
    assert relative(schur.covariance, full.covariance) < 1e-8


def test_the_cli_takes_the_solver(tmp_path, capsys):
    outs = {}
    for solver in ("gtsam", "schur"):
        out = tmp_path / f"{solver}.json"
        assert main(["calibrate", "--data", "examples/tracker_campaign.csv", "--solver", solver,
                     "--out", str(out)]) == 0, capsys.readouterr().err
        outs[solver] = json.loads(out.read_text())["parameters"]
    for name, p in outs["gtsam"].items():
        assert outs["schur"][name]["estimate"] == pytest.approx(p["estimate"], abs=1e-6 * max(p["std"], 1e-9))
        assert outs["schur"][name]["std"] == pytest.approx(p["std"], rel=1e-8, abs=1e-15)


def test_an_unknown_solver_is_a_one_line_error(capsys):
    assert main(["calibrate", "--data", "examples/tracker_campaign.csv", "--solver", "lu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcal: error: ") and "--solver" in err[0]


@pytest.mark.parametrize("name", ["position", "locked-U1-S4", "position-in-tracker"])
def test_the_linearity_check_gives_gtsams_cost_rises(name):
    problem, method = _problem(name)
    result = calibrate(problem, method=method)
    free = np.flatnonzero(result.identifiable)
    rises = {solver: np.array(linearity_rises(problem, result.state, result.blocks, free, None, result.covariance, None,
                                         solver=solver))
             for solver in ("schur", "gtsam")}
    assert np.all(np.isfinite(rises["gtsam"])) and np.all(rises["gtsam"] != 0.5)   # ran, not the ½ of no axes
    assert relative(rises["schur"], rises["gtsam"]) < 1e-8


def test_marginalize_gives_the_covariance_and_the_response_of_the_qr_route(linearized):
    # Without lock sets and with every free parameter clearly determined, Cholesky of the normal matrix stands
    # for QR: the same information, the same covariance (both carry κ²·ε, κ² up to 1e8 here).
    problem, blocks, free, weights = linearized
    marginal = solve.marginalize(problem, blocks, free, weights=weights)
    W = marginal_information(problem, blocks, free, weights=weights)
    if not problem.lock_sets:                        # Cholesky's root is square; QR's has the row of b as well
        assert marginal.information.shape == (len(free), len(free)) and W.shape[0] > len(free)
    assert relative(marginal.information.T @ marginal.information, W.T @ W) < 1e-10
    cov = np.linalg.inv(W.T @ W)
    assert relative(np.linalg.inv(marginal.information.T @ marginal.information), cov) < 1e-7
    dg = np.sqrt(np.diag(cov))
    assert step_difference(marginal.response(dg), solve.nuisance_response(problem, blocks, free,
                                                                          weights=weights)(dg)) < 1e-7


def test_marginalize_falls_back_to_qr_where_a_parameter_is_not_clearly_determined():
    # Every geometry column free: the gauge's columns are undetermined, Cholesky cannot tell by how much.
    problem, _ = _problem("position")
    blocks = residual_blocks(problem, initial_state(problem))
    free = np.arange(problem.layout.size)
    W = solve.marginalize(problem, blocks, free).information
    assert np.array_equal(W, marginal_information(problem, blocks, free))


def test_held_steps_of_several_errors_equal_one_elimination_each(linearized):
    # One elimination of the poses for several right-hand sides, lock sets included, by either solver.
    problem, blocks, free, weights = linearized
    rng = np.random.default_rng(5)
    errors = [[b.error * (1.0 + 0.1 * rng.normal(size=b.error.shape)) for b in blocks] for _ in range(3)]
    together = solve.held_steps(problem, blocks, free, errors, weights=weights)
    by_gtsam = solve.held_steps(problem, blocks, free, errors, weights=weights, solver="gtsam")
    for rhs, step, reference in zip(errors, together, by_gtsam):
        alone = solve.nuisance_response(problem, [replace(b, error=e) for b, e in zip(blocks, rhs)], free[:0],
                                        weights=weights)(np.zeros(0))
        assert step.geometry.size == 0
        assert nuisance_difference(step, alone) < 1e-9 and nuisance_difference(step, reference) < 1e-8


def nuisance_difference(a, b):
    return max([relative(a.pose, b.pose)] + [relative(a.lock[s], b.lock[s]) for s in b.lock])
