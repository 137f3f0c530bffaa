"""Identifiability (§3, §4): the paper's table on Table 1 and on a second hexapod, eq. 8, and the rank gap.

Every campaign is simulated noise-free from a fixed seed with about four
equations per parameter (:func:`gcal.analysis.paper.identify_method`).
"""
import functools
import sys
from pathlib import Path

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import analyse, identify_problem, paper_observation_matrix
from gcal.model.kinematics import direct_kinematics, leg_lengths
from gcal.io.methods import MethodSpec
from gcal.analysis.paper import INCLINOMETER_GAUGE, PAPER_ROWS, expected_non_identifiable, identify_method
from gcal.model.parameters import FRAME_NAMES, N_LEGS, base_slice, offset_index, platform_slice
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot
from gcal.simulation.simulator import sample_poses, simulate_campaign

SECOND_HEXAPOD = Path(__file__).parent.parent / "robots" / "second_hexapod.toml"
ROBOTS = {"table-1": TABLE_1, "second-hexapod": load_robot(SECOND_HEXAPOD)}
ROWS = {row.slug: row for row in PAPER_ROWS}
SEED = 0
SEEDS = (0, 1, 2)   # the table must not hang on one lucky campaign

# The paper's finite differences (§3): step on each parameter, m.
FD_EPSILON = 1e-6


@functools.cache
def analysed(robot_id: str, slug: str, seed: int = SEED):
    return identify_method(ROBOTS[robot_id], ROWS[slug].spec, seed=seed)


def every_row(rows=PAPER_ROWS):
    return pytest.mark.parametrize("slug", [row.slug for row in rows])


every_robot = pytest.mark.parametrize("robot_id", ROBOTS)
every_seed = pytest.mark.parametrize("seed", SEEDS)
SINGLE_LOCK_ROWS = [row for row in PAPER_ROWS if row.spec.method == "locked" and len(row.spec.locked) == 1]
EXACT_ROWS = [row for row in PAPER_ROWS if expected_non_identifiable(row) is not None]
INCLINOMETERS = next(row.slug for row in PAPER_ROWS if row.spec.method == "inclinometers")
POSITION = next(row.slug for row in PAPER_ROWS if row.spec.method == "position")


def test_the_second_hexapod_is_in_the_paper_frame_convention_and_not_planar():
    robot = ROBOTS["second-hexapod"]
    for points in (robot.base, robot.platform):
        assert np.all(points[0] == 0) and points[1, 1] == 0 and points[1, 2] == 0 and points[5, 2] == 0
        assert np.count_nonzero(points[:, 2]) >= 3
    assert not np.allclose(robot.base, TABLE_1.base) and not np.allclose(robot.platform, TABLE_1.platform)
    # The default workspace fits it: every sampled pose keeps its legs in reach, away from singularities.
    world_R_ee, world_t_ee = sample_poses(robot, 1000, np.random.default_rng(SEED))
    lengths = leg_lengths(world_R_ee, world_t_ee, robot)
    assert lengths.min() >= robot.leg_length[0] and lengths.max() <= robot.leg_length[1]


@every_robot
@every_row()
@every_seed
def test_rank_is_the_papers(robot_id, slug, seed):
    assert analysed(robot_id, slug, seed).rank == ROWS[slug].rank


@every_robot
@every_row(EXACT_ROWS)
@every_seed
def test_non_identifiable_set_is_the_one_spec_3_states(robot_id, slug, seed):
    assert set(analysed(robot_id, slug, seed).non_identifiable) == expected_non_identifiable(ROWS[slug])


@every_robot
@every_row(SINGLE_LOCK_ROWS)
@every_seed
def test_one_locked_joint_loses_one_more_parameter_on_its_own_side(robot_id, slug, seed):
    # §4.4.4: sliding the locked joint's centre along its leg keeps the lock.
    non = set(analysed(robot_id, slug, seed).non_identifiable)
    assert non >= set(FRAME_NAMES)
    (extra,) = non - set(FRAME_NAMES)
    side = "A" if ROWS[slug].spec.locked[0].startswith("U") else "B"
    assert side in extra


@every_robot
def test_inclinometers_lose_four_base_and_three_platform_parameters_and_eqs_16_17_are_a_gauge(robot_id):
    ident = analysed(robot_id, INCLINOMETERS)
    assert "gamma" in ident.identifiable
    assert sorted(name[1] for name in ident.non_identifiable) == ["A"] * 4 + ["B"] * 3
    assert ident.admissible_gauge(INCLINOMETER_GAUGE)
    assert ident.admissible_gauge(ident.non_identifiable)
    # The position method's gauge fixes E's orientation, which inclinometers see, and leaves B1 free.
    assert not ident.admissible_gauge(("yB2", "zB2", "zB6"))
    assert not ident.admissible_gauge(INCLINOMETER_GAUGE[:4] + ("yB2", "zB2", "zB6"))


@every_robot
@every_row()
@every_seed
def test_rank_gap_is_at_least_8_decades(robot_id, slug, seed):
    assert analysed(robot_id, slug, seed).rank_gap_decades >= 8


@every_row()
def test_condition_number_is_within_a_factor_10_of_the_papers_on_table_1(slug):
    ratio = analysed("table-1", slug).condition_number / ROWS[slug].paper_condition
    assert 0.1 <= ratio <= 10


def eq_8(robot, world_R_ee, world_t_ee):
    """The paper's eq. 8, one row per configuration and leg, in storage column order."""
    W = np.zeros((len(world_t_ee), N_LEGS, 42))
    for k, (R, P) in enumerate(zip(world_R_ee, world_t_ee)):
        for i in range(N_LEGS):
            v = robot.base[i] - R @ robot.platform[i] - P     # A − R·B − P
            L = np.linalg.norm(v)
            row = np.concatenate([v, -v @ R, [-L]]) / L        # (1/L)[vᵀ, −vᵀR, −L]
            W[k, i, base_slice(i)], W[k, i, platform_slice(i)], W[k, i, offset_index(i)] = row[:3], row[3:6], row[6]
    return W.reshape(-1, 42)


@every_robot
def test_pose_observation_matrix_is_eq_8_row_by_row(robot_id):
    robot, spec = ROBOTS[robot_id], MethodSpec("pose")
    campaign, world_R_ee, world_t_ee = simulate_campaign(robot, spec, 12, np.random.default_rng(SEED))
    problem = Problem(robot, campaign, spec.layout())
    W = paper_observation_matrix(problem, initial_state(problem))
    np.testing.assert_allclose(W, eq_8(robot, world_R_ee, world_t_ee), rtol=0, atol=1e-12)


def finite_difference_observation_matrix(robot, campaign, layout):
    """The paper's route (§3): perturb each parameter by ε, re-solve the DKM, ``W_j = Δp/ε``."""
    g = geometry_vector(robot, layout)
    world_R_ee, world_t_ee, ok = direct_kinematics(campaign.q, robot)
    assert ok.all()
    columns = []
    for j in range(layout.size):
        step = np.zeros(layout.size)
        step[j] = FD_EPSILON
        _, t, ok = direct_kinematics(campaign.q, robot.with_vector(layout, g + step), world_R_ee, world_t_ee)
        assert ok.all()
        columns.append(((t - world_t_ee) / FD_EPSILON).ravel())
    return np.column_stack(columns)


@every_robot
def test_analytic_rank_gap_beats_the_papers_finite_differences_on_the_position_method(robot_id):
    robot, row = ROBOTS[robot_id], ROWS[POSITION]
    layout = row.spec.layout()
    campaign, _, _ = simulate_campaign(robot, row.spec, row.spec.default_configurations(),
                                       np.random.default_rng(SEED))
    problem = Problem(robot, campaign, layout)
    ours = identify_problem(problem, initial_state(problem), method="position")
    W_fd = finite_difference_observation_matrix(robot, campaign, layout)
    fd = analyse(W_fd, layout.names, layout.priority_order(), method="position",
                 n_configurations=campaign.n, n_equations=3 * campaign.n)
    # The finite-difference gap over the same split as ours: its "dropped" columns are only ~ε small.
    keep = np.isin(fd.priority_order, ours.identifiable)
    fd_gap = float(np.log10(fd.r_diag[keep].min() / fd.r_diag[~keep].max()))
    print(f"{robot_id}: rank gap analytic {ours.rank_gap_decades:.1f} decades, finite differences {fd_gap:.1f} "
          f"(at the default threshold finite differences give rank {fd.rank}, not {ours.rank})")
    assert ours.rank == row.rank
    assert ours.rank_gap_decades >= 8
    assert ours.rank_gap_decades >= fd_gap + 2


def test_a_user_order_names_other_parameters_but_keeps_the_rank():
    ident = analysed("table-1", POSITION)
    names = ident.priority_order          # ident.W has its columns in this order
    for order in (names[::-1], tuple(str(n) for n in np.random.default_rng(SEED).permutation(names))):
        other = analyse(ident.W, names, order, method=ident.method, n_configurations=ident.n_configurations,
                        n_equations=ident.n_equations)
        assert other.priority_order == order
        assert other.rank == ident.rank
        assert set(other.non_identifiable) != set(ident.non_identifiable)
        assert other.rank_gap_decades >= 8


# --- the campaign's own marginal information (the gauge of calibrate) ---------------------------

@functools.cache
def _noisy_campaign_at_nominal(slug):
    """A noisy campaign of a perturbed Table 1 (1 mm, 1 mrad on every parameter), as a Problem on the nominal."""
    from gcal.io.noise import Noise
    from gcal.simulation.simulator import perturb_robot
    spec = ROWS[slug].spec
    rng = np.random.default_rng(SEED + 1)
    truth = perturb_robot(TABLE_1, spec.layout(), spec.layout().names, rng)
    campaign, _, _ = simulate_campaign(truth, spec, spec.default_configurations(), rng, noise=Noise())
    return Problem(TABLE_1, campaign, spec.layout(), Noise())


@pytest.mark.parametrize("slug", ROWS)
def test_the_campaigns_marginal_information_and_the_papers_w_give_the_same_sets(slug):
    """On every paper row: the paper's ``W`` (legs exact) and the whitened marginal information agree.

    On the simulated design (nominal robot, noise-free) by both elimination
    routes, and on a noisy campaign of a perturbed robot linearized at the
    nominal one, where the paper's ``W`` at the DKM poses is not used.
    """
    from gcal.estimation.identifiability import campaign_identifiability
    row = ROWS[slug]
    spec = row.spec
    campaign, _, _ = simulate_campaign(TABLE_1, spec, spec.default_configurations(), np.random.default_rng(SEED))
    problem = Problem(TABLE_1, campaign, spec.layout())
    paper = identify_problem(problem, initial_state(problem), method=spec.describe())
    assert paper.rank == row.rank
    for ident in (campaign_identifiability(problem, method=spec.describe()),
                  campaign_identifiability(problem, method=spec.describe(), solver="gtsam"),
                  campaign_identifiability(_noisy_campaign_at_nominal(slug), method=spec.describe())):
        assert ident.rank == paper.rank
        assert ident.non_identifiable == paper.non_identifiable
        assert ident.rank_gap_decades > 6


@pytest.mark.parametrize("locked, rank_at_dkm", [(("U1",), 30), (("S4",), 33)])
def test_a_lock_set_is_re_solved_to_be_exactly_locked_before_the_analysis(locked, rank_at_dkm):
    """At the nominal robot's DKM poses a single locked joint's set is locked only to the robot's error.

    Analysed there, the rank comes out higher than the 29 of §4.4.4; with
    the set's poses re-solved the lock holds to 1e-10 rad and the rank is 29.
    """
    from gcal.estimation.identifiability import campaign_identifiability, locked_consistently
    from gcal.estimation.graph import residual_blocks
    from gcal.estimation.solve import marginal_information
    problem = _noisy_campaign_at_nominal(next(s for s, r in ROWS.items() if r.spec.locked == locked))
    names, order = problem.layout.names, problem.layout.priority_order()
    at_dkm = initial_state(problem)
    W = marginal_information(problem, residual_blocks(problem, at_dkm), np.arange(problem.layout.size))
    assert analyse(W, names, order, method="", n_configurations=0, n_equations=0).rank == rank_at_dkm
    locked_state = locked_consistently(problem, at_dkm)
    spread = max(np.abs(b.error).max() for b in residual_blocks(problem, locked_state) if b.kind == "lock")
    assert spread < 1e-10
    assert np.array_equal(locked_state.g, at_dkm.g)
    assert campaign_identifiability(problem, at_dkm, method="").rank == 29


def test_the_papers_inclinometer_gauge_is_admissible_and_held():
    from gcal.estimation.identifiability import campaign_identifiability, hold
    spec = MethodSpec("inclinometers")
    ident = campaign_identifiability(_noisy_campaign_at_nominal(next(s for s, r in ROWS.items() if r.spec == spec)),
                                     method=spec.describe())
    assert set(ident.non_identifiable) != set(INCLINOMETER_GAUGE)      # QR in the priority order picks others
    held = hold(ident, INCLINOMETER_GAUGE)
    assert held.rank == ident.rank == 36
    assert held.non_identifiable == INCLINOMETER_GAUGE
    assert ident.admissible_gauge(INCLINOMETER_GAUGE)


@pytest.mark.parametrize("gauge, named", [
    (("yB2", "zB2"), "it leaves zB6 undetermined"),                       # one too few
    (("yB2", "zB2", "zB6", "xA2"), "xA2 need not be held"),                # one too many
    (("yB2", "zB2", "zA2"), "it leaves zB6 undetermined"),                 # zA2 is determined: zB6 is not
    (("yB2", "zB2", "zB7"), "unknown parameters: zB7"),
])
def test_a_gauge_that_is_not_admissible_is_refused_naming_the_parameter(gauge, named):
    from gcal.errors import GcalInputError
    from gcal.estimation.identifiability import campaign_identifiability, hold
    spec = MethodSpec("position")
    ident = campaign_identifiability(_noisy_campaign_at_nominal(next(s for s, r in ROWS.items() if r.spec == spec)),
                                     method=spec.describe())
    assert ident.non_identifiable == ("yB2", "zB2", "zB6")
    with pytest.raises(GcalInputError, match=named):
        hold(ident, gauge)


# --- W formed and reduced a chunk of configurations at a time ------------------------------------------

EIGHT_LEGS = load_robot(Path(__file__).resolve().parent.parent / "robots" / "eight_legs.toml")


@pytest.mark.parametrize("robot, spec", [(TABLE_1, MethodSpec("position")),
                                         (TABLE_1, MethodSpec("encoders", encoders=((1, 1), (4, 2)))),
                                         (TABLE_1, MethodSpec("pose")), (TABLE_1, MethodSpec("inclinometers")),
                                         (EIGHT_LEGS, MethodSpec("position", n_legs=8))],
                         ids=["position", "encoders", "pose", "inclinometers", "eight-legs"])
def test_identify_in_chunks_is_identify_of_the_whole_w(robot, spec, monkeypatch):
    identify = sys.modules["gcal.estimation.identifiability"]
    campaign, _, _ = simulate_campaign(robot, spec, 230, np.random.default_rng(SEED))
    problem = Problem(robot, campaign, spec.layout())
    state = initial_state(problem)
    whole = identify_problem(problem, state, method=spec.method)
    monkeypatch.setattr(identify, "OBSERVATION_CHUNK", 40)              # six chunks, the last of 30
    root = identify.observation_root(problem, state)
    assert root.shape == (6 * problem.layout.size, problem.layout.size)  # each chunk reduced to its R
    chunked = identify_problem(problem, state, method=spec.method)
    assert chunked.identifiable == whole.identifiable and chunked.grouping.keys() == whole.grouping.keys()
    np.testing.assert_allclose(chunked.r_diag, whole.r_diag, rtol=1e-10, atol=1e-14)
    assert chunked.condition_number == pytest.approx(whole.condition_number, rel=1e-9)
    np.testing.assert_allclose(chunked.W.T @ chunked.W, whole.W.T @ whole.W, rtol=0, atol=1e-10)
