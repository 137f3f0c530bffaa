"""The distance on the linear delta: the pair elimination against GTSAM's, identify's rank with and without
distances against an independent numerical rank, and Klipper's saved distances as two configurations."""
from pathlib import Path

import numpy as np

import gcal
from gcal.api import calibration_layout
from gcal.estimation.graph import Problem, initial_state, residual_blocks
from gcal.estimation.identifiability import identify_problem, r_diagonal
from gcal.estimation.solve import marginal_information
from gcal.factors.distance import partners
from gcal.io.campaign import Campaign
from gcal.io.delta_files import read_delta_robot
from gcal.arguments import method_spec
from gcal.model import kinematics
from gcal.model.delta import paired_pose
from gcal.simulation.simulator import measure
from tests.factors.test_distance import linearized
from tests.tolerances import rounding

DELTA = read_delta_robot(Path(__file__).resolve().parents[2] / "robots" / "delta_printer.toml")


def _identify(robot, campaign):
    """identify's QR analysis of a campaign (legs exact, at the nominal robot), without the design check."""
    problem = Problem(robot, campaign, calibration_layout(campaign, None, False, robot.architecture))
    return identify_problem(problem, initial_state(problem), method=gcal.infer_method(campaign))


def _delta_campaign(robot, n=40, seed=3):
    rng = np.random.default_rng(seed)
    parts = []
    for method in ("probe", "distance"):
        tool = np.column_stack([rng.uniform(-0.06, 0.06, (n, 2)), np.zeros(n)])
        R, _, ok = paired_pose(robot, tool)
        assert ok.all()
        parts.append(measure(robot, method_spec(method, 6, "pss"), R, tool))
    return Campaign.concatenate(parts), parts[0]


def test_on_a_delta_the_pair_elimination_gives_gtsams_marginal_information():
    robot = DELTA.robot()
    campaign = _delta_campaign(robot)[0]
    layout = calibration_layout(campaign, None, False, robot.architecture)
    free = layout.indices(_identify(robot, campaign).identifiable)
    problem, blocks, free = linearized(robot, campaign, free, frame=None)
    W, W_ref = (marginal_information(problem, blocks, free, solver=s) for s in ("schur", "gtsam"))
    M, M_ref = W.T @ W, W_ref.T @ W_ref
    # QR on both routes: rounding of the whitened rows (σ 2e-6 m on ~0.3 m lengths) times the system's size
    assert np.abs(M - M_ref).max() <= rounding(np.abs(M_ref).max(), 64 * len(free))


def _numerical_rank(robot, campaign, h=1e-6):
    """Singular values (largest first) of d(heights, distances)/d(parameters) at the campaign's readings,
    by central differences of the seam's direct kinematics (closures solved for the poses), written here
    from the heights' plane and the distances' norm, columns of unit norm."""
    layout = calibration_layout(campaign, None, False, robot.architecture)
    g0 = robot.vector(layout)
    R0, t0, ok = kinematics.direct_kinematics(campaign.q, robot)
    assert ok.all()
    probe = np.isfinite(campaign.measurements["probe"][:, 0])
    rows, other = partners(campaign)

    def predict(g):
        moved = robot.with_vector(layout, g)
        R, t, converged = kinematics.direct_kinematics(campaign.q, moved, R0, t0, tol=rounding(0.35))
        assert converged.all()
        o = g[layout.indices(("probe_ox", "probe_oy", "probe_oz"))]
        z0, tx, ty = g[layout.indices(("bed_z", "bed_tx", "bed_ty"))]
        p = (R @ o + t)[probe]
        heights = (p[:, 2] - z0 - tx * p[:, 0] - ty * p[:, 1]) / np.sqrt(1 + tx * tx + ty * ty)
        return np.r_[heights, np.linalg.norm(t[rows] - t[other], axis=1)]

    J = np.column_stack([(predict(g0 + h * e) - predict(g0 - h * e)) / (2 * h) for e in np.eye(len(g0))])
    s = np.linalg.svd(J / np.maximum(np.linalg.norm(J, axis=0), 1e-300), compute_uv=False)
    return s / s[0], J, layout.names


def _practical_rank(J, names, ident):
    """The rank of the numerical ``J`` by identify's stated rule: QR in identify's priority order, columns of
    unit norm, a column kept when its |R_jj| is above the delta's practical threshold."""
    W = J[:, [list(names).index(n) for n in ident.priority_order]]
    return int(np.sum(r_diagonal(W, ident.threshold) > ident.threshold))


def test_on_a_delta_identify_with_and_without_distances_equals_an_independent_numerical_rank():
    """On the exact delta, 100 heights and 100 heights plus 50 distances: identify's rank equals the rank
    of central differences of the closures solved for the poses under the same practical threshold, and is at
    most the exact rank, 28 for both (the singular values there have a gap of two decades and more). The
    distances add no exact direction (the rods' common shifts stay invisible to both), but they lift the
    weakest one by more than 10×."""
    robot = DELTA.robot()
    both, heights = _delta_campaign(robot, n=100)
    weakest = {}
    for name, campaign in (("heights", heights), ("both", both)):
        s, J, names = _numerical_rank(robot, campaign)
        rank = int(np.sum(s > 1e-8))
        assert s[rank - 1] > 1e-7 and s[rank] < 1e-9, (name, s[rank - 2:rank + 2])
        assert rank == 28, name
        ident = _identify(robot, campaign)
        assert ident.rank == _practical_rank(J, names, ident) <= rank, name
        weakest[name] = s[rank - 1]
    assert weakest["both"] > 10 * weakest["heights"]


def test_klippers_saved_distances_pair_two_configurations_whose_tool_points_klipper_computes(tmp_path):
    """``gcal import klipper`` writes each saved distance on one row with its second configuration's readings;
    as gcal's campaign that is two configurations. At the imported printer the distance block's prediction is
    the distance of Klipper's own nozzle positions for the two stable positions, to 1e-9 mm."""
    import csv
    from gcal.cli import main
    from gcal.factors.distance import paired_rows
    from gcal.model.delta import leg_readings
    from tests.conftest import ROOT
    from tests.klipper_printer import SAVED, STEP
    robot_file, data = tmp_path / "printer.toml", tmp_path / "probes.csv"
    assert main(["import", "klipper", str(ROOT / "examples" / "klipper" / "printer_analyzed.cfg"),
                 "--robot-out", str(robot_file), "--out", str(data)]) == 0
    rows = [r for r in csv.DictReader(data.open()) if r["distance"]]
    q1 = np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows])
    q2 = np.array([[float(r[f"distance_q{k}"]) for k in (1, 2, 3)] for r in rows])
    measured = np.array([float(r["distance"]) for r in rows])
    q, values, source = paired_rows(q1, measured, q2)
    np.testing.assert_array_equal(source, np.repeat(np.arange(len(rows)), 2))
    delta = read_delta_robot(robot_file)
    campaign = Campaign(q=leg_readings(q), measurements={"distance": values})
    problem = Problem(delta.robot(), campaign, calibration_layout(campaign, None, False, "pss"))
    R, t, ok = delta.tool_at(q)
    assert ok.all()
    block = next(b for b in residual_blocks(problem, initial_state(problem, guess=(R, t))) if b.kind == "distance")
    mm = STEP * 1e-3
    klipper = np.linalg.norm(SAVED.position(q1 / mm) - SAVED.position(q2 / mm), axis=1) * 1e-3
    np.testing.assert_allclose(block.error[:, 0] + measured, klipper, rtol=0, atol=1e-12)


def test_paired_rows_puts_each_partner_right_after_its_distance():
    from gcal.factors.distance import paired_rows
    q = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    q2 = np.array([[0.0, 0.0], [20.0, 20.0], [0.0, 0.0]])
    out, values, source = paired_rows(q, [np.nan, 0.05, np.nan], q2)
    np.testing.assert_array_equal(out, [[1, 1], [2, 2], [20, 20], [3, 3]])
    np.testing.assert_array_equal(source, [0, 1, 1, 2])
    np.testing.assert_array_equal(values, [[np.nan, np.nan], [0.05, 1.0], [np.nan, np.nan], [np.nan, np.nan]])
    np.testing.assert_array_equal(partners(Campaign(q=np.repeat(out, 3, axis=1), measurements={"distance": values})),
                                  ([1], [2]))
