"""Distance between two configurations' tool points: Jacobians, its campaign columns, the pair elimination
against GTSAM's full elimination, leverages, recovery on a Stewart-Gough platform (the delta: test_distance_delta.py)."""
from dataclasses import replace

import gtsam
import numpy as np
import pytest

import gcal
from gcal.api import calibration_layout
from gcal.arguments import as_noise, method_spec
from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem, build_graph, initial_state, residual_blocks
from gcal.estimation.solve import marginal_information, solve_step
from gcal.factors import keys
from gcal.factors.distance import MEASUREMENT, make_distance_factor, partners
from gcal.factors.registry import BY_NAME
from gcal.io.campaign import Campaign, read_campaign, write_campaign
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     assert_within_4_sigma, near_home_pose, unit_noise, values_from)
from tests.tolerances import ROUNDING, rounding

X0, X1, G = keys.pose(0), keys.pose(1), keys.GEOMETRY
CONFIGURATIONS = [(near_home_pose(np.random.default_rng(s)), near_home_pose(np.random.default_rng(s + 100)),
                   0.05 + 0.01 * s) for s in range(6)]


def test_the_distance_is_registered_with_its_method_and_noise_key():
    assert BY_NAME["distance"] is MEASUREMENT and Noise().distance == 2e-5
    assert MEASUREMENT.parameters == ()


@pytest.mark.parametrize("a, b, d", CONFIGURATIONS)
def test_jacobians_of_both_poses_match_numerical(a, b, d):
    factor = make_distance_factor(X0, X1, G, d, 4, unit_noise(1))
    assert_jacobians_match_numerical(factor, {X0: a, X1: b, G: np.zeros(4)})
    assert_linearization_consistent(factor, {X0: a, X1: b, G: np.zeros(4)})


@pytest.mark.parametrize("a, b, d", CONFIGURATIONS)
def test_error_is_the_tool_points_distance_minus_the_reading(a, b, d):
    factor = make_distance_factor(X0, X1, G, d, 4, unit_noise(1))
    expected = np.sqrt(np.sum((np.asarray(a.translation()) - np.asarray(b.translation())) ** 2)) - d
    error = factor.unwhitenedError(values_from({X0: a, X1: b, G: np.zeros(4)}))
    np.testing.assert_allclose(error, [expected], rtol=0, atol=ROUNDING)


def _stewart_campaign(parts=("position", "distance"), n=40, truth=TABLE_1, noise=None, seed=0):
    cs = [simulate_campaign(truth, method_spec(m, 6, "ups"), n, np.random.default_rng(seed + i), noise=noise)[0]
          for i, m in enumerate(parts)]
    return Campaign.concatenate(cs)


def test_the_custom_factors_equal_the_batched_block():
    c = _stewart_campaign()
    problem = Problem(TABLE_1, c, calibration_layout(c, "base", False, "ups"))
    state = initial_state(problem)
    block = next(b for b in residual_blocks(problem, state) if b.kind == "distance")
    graph, values = build_graph(problem), state.values()
    found = 0
    for i in range(graph.size()):
        f = graph.at(i)
        if len(f.keys()) != 3:
            continue
        k, j = (gtsam.Symbol(key).index() for key in f.keys()[:2])
        row = int(np.flatnonzero(block.rows == k)[0])
        assert block.partner[row] == j
        lin = f.linearize(values)
        A, b = lin.jacobian()
        sigma = Noise().distance
        np.testing.assert_allclose(A[:, :6] * sigma, block.H_pose[row], rtol=0, atol=ROUNDING)
        np.testing.assert_allclose(A[:, 6:12] * sigma, block.H_partner[row], rtol=0, atol=ROUNDING)
        np.testing.assert_allclose(-b * sigma, block.error[row], rtol=0, atol=ROUNDING)
        found += 1
    assert found == len(block.rows) == 20


def test_simulated_distances_pair_each_even_row_with_the_next():
    c = _stewart_campaign(("distance",), n=7)
    rows, other = partners(c)
    np.testing.assert_array_equal(rows, [0, 2, 4])
    np.testing.assert_array_equal(other, [1, 3, 5])


def test_a_campaign_file_keeps_its_distances_and_a_subset_counts_partners_anew(tmp_path):
    c = _stewart_campaign(("distance",), n=6)
    write_campaign(c, tmp_path / "c.csv")
    assert {"distance", "distance_to"} <= set((tmp_path / "c.csv").read_text().splitlines()[0].split(","))
    back = read_campaign(tmp_path / "c.csv")
    np.testing.assert_array_equal(back.measurements["distance"], c.measurements["distance"])
    sub = c.subset([5, 4, 1, 2, 3])           # row 4 now before its partner, row 2's kept, row 0's dropped
    rows, other = partners(sub)
    np.testing.assert_array_equal(rows, [1, 3])
    np.testing.assert_array_equal(other, [0, 4])
    np.testing.assert_array_equal(sub.measurements["distance"][[1, 3], 0], c.measurements["distance"][[4, 2], 0])


@pytest.mark.parametrize("cells, fragment", [
    (("0.05", "5"), "must be a non-zero whole number of rows"),
    (("0.05", "0"), "must be a non-zero whole number of rows"),
    (("0.05", "1.5"), "must be a non-zero whole number of rows"),
    (("-0.05", "1"), "must be positive"),
    (("0.05", ""), "go together"),
])
def test_bad_distance_cells_are_one_line_naming_the_row(tmp_path, cells, fragment):
    c = _stewart_campaign(("distance",), n=4)
    write_campaign(c, tmp_path / "c.csv")
    lines = (tmp_path / "c.csv").read_text().splitlines()
    header = lines[0].split(",")
    row = lines[3].split(",")
    row[header.index("distance")], row[header.index("distance_to")] = cells
    lines[3] = ",".join(row)
    (tmp_path / "c.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(GcalInputError, match="row 3") as info:
        read_campaign(tmp_path / "c.csv")
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_a_configuration_in_two_distances_is_refused(tmp_path):
    c = _stewart_campaign(("distance",), n=4)
    write_campaign(c, tmp_path / "c.csv")
    lines = (tmp_path / "c.csv").read_text().splitlines()
    header = lines[0].split(",")
    row = lines[2].split(",")                       # row 2 is row 1's partner; make it measure to row 3 too
    row[header.index("distance")], row[header.index("distance_to")] = "0.05", "1"
    lines[2] = ",".join(row)
    (tmp_path / "c.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(GcalInputError, match="row 2 is already in the distance of row 1"):
        read_campaign(tmp_path / "c.csv")


def linearized(robot, c, free=None, frame="base"):
    problem = Problem(robot, c, calibration_layout(c, frame, False, robot.architecture))
    if free is None:
        free = np.flatnonzero(gcal.calibrate(c, robot, max_iterations=1, frame=frame).result.identifiable)
    return problem, residual_blocks(problem, initial_state(problem)), free


@pytest.mark.parametrize("damping", [0.0, 1e-3])
def test_the_pair_elimination_gives_gtsams_step_of_the_whole_graph(damping):
    """Poses of a distance eliminated together (12×12) and back-substituted: the step of GTSAM's QR
    elimination of the whole linearized graph, on a well-conditioned Stewart-Gough campaign."""
    truth = perturb_robot(TABLE_1, TABLE_1.layout(), TABLE_1.layout().names, np.random.default_rng(1))
    problem, blocks, free = linearized(TABLE_1, _stewart_campaign(truth=truth))
    ref = solve_step(problem, blocks, free, damping=damping, solver="gtsam")
    W = marginal_information(problem, blocks, free)
    kappa = np.linalg.cond(W / np.linalg.norm(W, axis=0))      # of the geometry, poses eliminated, unit columns
    for elimination, factor in (("qr", kappa), ("cholesky", kappa ** 2)):   # the normal equations square it
        step = solve_step(problem, blocks, free, damping=damping, elimination=elimination)
        assert np.abs(step.geometry - ref.geometry).max() <= rounding(np.abs(ref.geometry).max(), 64 * factor)
        assert np.abs(step.pose - ref.pose).max() <= rounding(np.abs(ref.pose).max(), 64 * factor), elimination


def test_eliminating_each_pose_alone_would_not_be_the_same_step():
    """The test above can fail: dropping the coupling (each pose of a distance on its own) changes the step."""
    truth = perturb_robot(TABLE_1, TABLE_1.layout(), TABLE_1.layout().names, np.random.default_rng(1))
    problem, blocks, free = linearized(TABLE_1, _stewart_campaign(truth=truth))
    ref = solve_step(problem, blocks, free, solver="gtsam")
    alone = [replace(b, partner=None, H_partner=None) for b in blocks]
    step = solve_step(problem, alone, free, elimination="qr")
    assert np.abs(step.geometry - ref.geometry).max() > 1e-6 * np.abs(ref.geometry).max()


@pytest.mark.parametrize("noise", [None, "q=2e-6,position=1e-5,distance=2e-5"])
def test_distances_with_positions_recover_a_stewart_gough_geometry(noise):
    """Ball-bar-like lengths between two configurations' tool points, with positions: noise-free to 1e-9 m,
    noisy within 4σ, the parameters identify calls identifiable perturbed (the others are the gauge)."""
    c0 = _stewart_campaign()
    names = [n for n, i in zip(TABLE_1.layout().names, gcal.calibrate(c0, TABLE_1, max_iterations=1,
                                                                      frame="base").result.identifiable) if i]
    truth = perturb_robot(TABLE_1, TABLE_1.layout(), names, np.random.default_rng(2))
    c = _stewart_campaign(truth=truth, noise=None if noise is None else as_noise(noise), n=60)
    cal = gcal.calibrate(c, TABLE_1, frame="base", noise=noise)
    r, layout = cal.result, cal.problem.layout
    assert r.converged
    if noise is None:
        assert np.abs(r.estimate - truth.vector(layout)).max() <= 1e-9
    else:
        assert_within_4_sigma(r, truth, layout, names)


def test_distances_alone_with_the_legs_are_not_enough_on_a_stewart_gough_and_identify_says_so():
    """Lengths between tool points do not place the platform in the base frame: identify finds fewer
    identifiable parameters than with positions."""
    with_positions = gcal.identify(_stewart_campaign(), TABLE_1)
    alone = gcal.identify(_stewart_campaign(("distance",), n=80), TABLE_1)
    assert alone.rank < with_positions.rank


def test_leverages_of_a_campaign_with_distances_are_the_diagonal_of_its_dense_hat_matrix():
    """The residuals' leverages with the poses of each distance projected together equal the diagonal of
    ``J (JᵀJ)⁻¹ Jᵀ`` of the whole whitened Jacobian (every pose and the free geometry), assembled densely."""
    from gcal.estimation.residuals import leverages
    c = _stewart_campaign(n=20, noise=as_noise(""))
    result = gcal.calibrate(c, TABLE_1, frame="base").result
    problem = Problem(TABLE_1, c, calibration_layout(c, "base", False, "ups"))
    free = np.flatnonzero(result.identifiable)
    rows = []
    for b in result.blocks:
        sig = np.broadcast_to(1.0 / np.asarray(b.sigmas if b.sigmas is not None else
                                               BY_NAME[b.kind].row_sigmas(problem.noise, b.error.shape[1])),
                              b.error.shape)
        for i, k in enumerate(b.rows):
            J = np.zeros((b.error.shape[1], 6 * c.n + free.size))
            J[:, 6 * k:6 * k + 6] = b.H_pose[i]
            if b.partner is not None:
                J[:, 6 * b.partner[i]:6 * b.partner[i] + 6] = b.H_partner[i]
            J[:, 6 * c.n:] = b.geom_free(free)[i]
            rows.append((b, i, J * sig[i][:, None]))
    J = np.vstack([r[2] for r in rows])
    Q, _ = np.linalg.qr(J)
    dense = np.sum(Q ** 2, axis=1)
    h = leverages(result, problem.noise)
    found = np.concatenate([h[[id(x) for x in result.blocks].index(id(b))][i] for b, i, _ in rows])
    assert any(b.kind == "distance" for b in result.blocks)
    # two projections onto the same column space; leverages() solves S = CᵀC, which squares J's condition number
    np.testing.assert_allclose(found, dense, rtol=0, atol=rounding(np.linalg.cond(J) ** 2))
    alone = [replace(b, partner=None, H_partner=None) for b in result.blocks]   # each pose of a pair on its own
    wrong = np.concatenate([leverages(replace(result, blocks=alone), problem.noise)[
        [id(x) for x in result.blocks].index(id(b))][i] for b, i, _ in rows])
    assert np.abs(wrong - dense).max() > 100 * rounding(np.linalg.cond(J) ** 2)


def test_the_command_line_simulates_and_calibrates_distances_on_a_stewart_gough(cli, tmp_path):
    """Distances alone with the legs, as a user runs it: the method read from the columns, a consistent fit,
    and every parameter it calls identifiable within 4σ of the simulated truth."""
    import json
    from gcal.io.robot_file import load_robot
    data, out = tmp_path / "d.csv", tmp_path / "R.json"
    code, _, err = cli("simulate", "--method", "distance", "--seed", 4, "--out", data)
    assert code == 0, err
    code, printed, err = cli("calibrate", "--data", data, "--out", out)
    assert code == 0, err
    result = json.loads(out.read_text())
    assert result["method"] == "distance" and result["status"] == "converged" and result["fit"]["consistent"]
    assert set(result["residuals"]) == {"q", "distance"} and "distance" in printed and "µm" in printed
    truth = load_robot(tmp_path / "d.truth.toml")
    layout = TABLE_1.layout()
    true = dict(zip(layout.names, truth.vector(layout)))
    z = {n: (p["estimate"] - true[n]) / p["std"] for n, p in result["parameters"].items() if p["identifiable"]}
    assert len(z) == result["rank"] == 33 and max(abs(v) for v in z.values()) < 4, z


def test_a_partner_outside_the_campaign_is_one_line_at_the_command_line(capsys, tmp_path):
    from tests.conftest import assert_one_line_error, run_cli
    c = _stewart_campaign(("distance",), n=30)
    write_campaign(c, tmp_path / "c.csv")
    lines = (tmp_path / "c.csv").read_text().splitlines()
    col = lines[0].split(",").index("distance_to")
    cells = lines[5].split(",")
    cells[col] = "-9"
    lines[5] = ",".join(cells)
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "calibrate", "--data", tmp_path / "bad.csv", "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, str(tmp_path / "bad.csv"), "row 5", "'distance_to'")
    assert not (tmp_path / "R.json").exists()


def test_distances_with_lock_sets_and_the_planner_refuse_with_one_line(cli, tmp_path):
    locked = simulate_campaign(TABLE_1, MethodSpec("locked", locked=("U1",)), 30, np.random.default_rng(1))[0]
    c = Campaign.concatenate([locked, _stewart_campaign(("distance",), n=10)])
    with pytest.raises(GcalInputError, match="cannot be combined with lock sets"):
        gcal.calibrate(c, TABLE_1)
    code, _, err = cli("plan", "--method", "distance", "--configs", 40, "--out", tmp_path / "p.csv")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "ties two configurations" in err, err
    assert not (tmp_path / "p.csv").exists()


def test_a_campaign_made_in_memory_is_checked_as_a_file_is():
    c = _stewart_campaign(("distance",), n=6)
    values = c.measurements["distance"].copy()
    values[2] = [0.05, -1.0]                           # row 3 back to row 2, already row 1's partner
    with pytest.raises(GcalInputError, match="campaign: row 3, column 'distance_to': row 2 is already"):
        partners(Campaign(q=c.q, measurements={**c.measurements, "distance": values}))


def test_the_sigma_of_a_distance_calibration_is_honest_by_monte_carlo():
    """Mean NEES of 24 trials of the distance method on a Stewart-Gough inside its exact 99.9 % interval, and
    outside it were σ reported 15 % too small or too large (the check has the power to see that)."""
    from gcal.planning.monte_carlo import montecarlo
    mc = montecarlo(TABLE_1, MethodSpec("distance"), 24, seed=3)
    lo, hi = mc.nees_bounds_999
    assert mc.honest, (mc.mean_nees, lo, hi)
    for sigma_factor in (0.85, 1.15):
        mean = float(np.mean(mc.nees / sigma_factor ** 2))
        assert not lo <= mean <= hi, (sigma_factor, mean, lo, hi)
