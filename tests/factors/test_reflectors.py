"""Several reflectors on the platform: Jacobians, the batched block, the rank against a numerical Jacobian, recovery."""
import functools
import json

import numpy as np
import pytest

from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import identify_problem
from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors.reflectors import (DEFAULT_REFLECTORS, MEASUREMENT, make_reflector_factor, reflector_columns,
                                     reflector_names)
from gcal.factors.registry import BY_NAME, geometry_vector
from gcal.io.campaign import read_campaign, write_campaign
from gcal.io.methods import METHODS, MethodSpec
from gcal.io.noise import Noise
from gcal.model.kinematics import direct_kinematics
from gcal.model.lie import Frames, expmap, logmap
from gcal.model.parameters import frame_names
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml
from gcal.simulation.simulator import measure, perturb_robot, simulate_campaign
from tests.conftest import assert_one_line_error
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     assert_within_4_sigma, method_identifiability, near_home_pose, perturbed_geometry, unit_noise,
                                     values_from)
from tests.tolerances import ROUNDING

SPEC = MethodSpec("reflectors")
LAYOUT = SPEC.layout()
FRAME_LAYOUT = LAYOUT.__class__(measured=LAYOUT.measured, frame=True)
X, G = keys.pose(0), keys.GEOMETRY
ORIGIN = Frames(expmap(np.array([0.1, -0.2, 0.7])), np.array([1.5, -0.4, 0.3]))
PLATFORM_FRAME = frame_names()[6:]


def random_configuration(seed, layout):
    rng = np.random.default_rng(seed)
    return near_home_pose(rng), perturbed_geometry(rng, layout), rng.normal(scale=0.5, size=3), 1 + seed % 3


CASES = [random_configuration(s, LAYOUT) for s in range(4)] + [random_configuration(s, FRAME_LAYOUT) for s in range(4)]


def factor_and_values(pose, g, p, j, layout):
    return make_reflector_factor(X, G, j, p, layout, ORIGIN, unit_noise(3)), {X: pose, G: g}


def test_registered_with_its_method_columns_and_unknowns():
    assert BY_NAME["reflectors"] is MEASUREMENT and "reflectors" in METHODS
    assert LAYOUT.measured == tuple(n for j in range(1, DEFAULT_REFLECTORS + 1) for n in reflector_names(j))
    assert MEASUREMENT.columns[:3] == ("r1_px", "r1_py", "r1_pz") and DEFAULT_REFLECTORS == 3
    assert MEASUREMENT.noise_key() == "position"


@pytest.mark.parametrize("pose, g, p, j", CASES[:4])
def test_jacobians_match_numerical_in_the_base_frame(pose, g, p, j):
    assert_jacobians_match_numerical(*factor_and_values(pose, g, p, j, LAYOUT))


@pytest.mark.parametrize("pose, g, p, j", CASES[4:])
def test_jacobians_match_numerical_in_an_instrument_frame(pose, g, p, j):
    factor, assignment = factor_and_values(pose, g, p, j, FRAME_LAYOUT)
    assert_jacobians_match_numerical(factor, assignment)
    assert_linearization_consistent(factor, assignment)
    # The error written out: R_I·(T·e_j) + t_I − p, with the instrument chart δ: R0·Exp(ω), t0 + R0·v.
    delta = g[FRAME_LAYOUT.frame_slice]
    R_I = ORIGIN.instrument_R_base @ expmap(delta[:3])
    t_I = ORIGIN.instrument_t_base + ORIGIN.instrument_R_base @ delta[3:]
    e = g[FRAME_LAYOUT.indices(reflector_names(j))]
    expected = R_I @ pose.transformFrom(e) + t_I - p
    np.testing.assert_allclose(factor.unwhitenedError(values_from(assignment)), expected, rtol=0, atol=ROUNDING)


@pytest.mark.parametrize("n, hidden, sizes", [(3, {1: [1, 4], 3: [4, 7]}, [7, 9, 7]),
                                              (4, {2: [1, 4], 4: [0, 4, 8]}, [9, 7, 9, 6])], ids=["three", "four"])
@pytest.mark.parametrize("frame", [False, True], ids=["base", "instrument"])
def test_the_custom_factors_equal_the_batched_blocks(n, hidden, sizes, frame):
    """Some reflectors missing on some rows (``hidden``: reflector → rows): one block per reflector, each equal
    to its factors."""
    spec = MethodSpec("reflectors", reflectors=n)
    layout = spec.layout().__class__(measured=spec.layout().measured, frame=frame)
    campaign, _, _ = simulate_campaign(TABLE_1, spec, 9, np.random.default_rng(3), noise=Noise())
    data = campaign.measurements["reflectors"]
    for j, rows in hidden.items():
        data[rows, 3 * j - 3:3 * j] = np.nan
    problem = Problem(TABLE_1, campaign, layout, frame_origin=ORIGIN if frame else None)
    state = initial_state(problem)
    state.g += np.random.default_rng(4).normal(scale=1e-3, size=state.g.size)
    blocks = MEASUREMENT.blocks(problem, state)
    assert [b.rows.size for b in blocks] == sizes
    assert MEASUREMENT.equations(campaign).sum() == 3 * sum(sizes)
    factors, values, sigma = MEASUREMENT.factors(problem), state.values(), Noise().position
    for block in blocks:
        for row in range(block.rows.size):
            A, b = factors.pop(0).linearize(values).jacobian()
            np.testing.assert_allclose(-b * sigma, block.error[row], rtol=0, atol=ROUNDING)
            np.testing.assert_allclose(A * sigma, np.hstack([block.H_pose[row], block.H_geom[row]]), rtol=0, atol=1e-12)
    assert not factors


def closure_measurements(g, q, layout, origin=None):
    """Every reflector's position, the pose solved from the leg readings ``q`` for geometry ``g``: a flat vector.

    Independent of the factors: the robot is rebuilt from ``g``, its direct
    kinematic model solves the closure, and the reflectors are placed by hand.
    """
    robot = TABLE_1.with_vector(layout, g)
    R, t, ok = direct_kinematics(q, robot)
    assert ok.all()
    R_I, t_I = np.eye(3), np.zeros(3)
    if layout.frame:
        d = g[layout.frame_slice]
        R_I = origin.instrument_R_base @ expmap(d[:3])
        t_I = origin.instrument_t_base + origin.instrument_R_base @ d[3:]
    numbers = sorted({int(n[1:].split("_")[0]) for n in layout.measured})
    points = [(np.einsum("nij,j->ni", R, g[layout.indices(reflector_names(j))]) + t) @ R_I.T + t_I
              for j in numbers]
    return np.concatenate(points, axis=1).ravel()


@pytest.mark.parametrize("layout, expected", [(LAYOUT, 45), (FRAME_LAYOUT, 45)], ids=["base", "instrument"])
def test_the_rank_equals_a_numerical_full_jacobian_rank(layout, expected):
    """Pose method 42 (of 42), plus 9 reflector coordinates, minus 6: a rigid motion of F_E (and of F_-1 with
    the instrument frame, whose 6 chart coordinates absorb it) changes no reading.

    Central differences with step h: the null directions' singular values are
    O(h²) of the leading ones and the DKM solves to 1e-13 m, so a gap of at
    least six decades separates them from the identifiable ones (measured ~11).
    """
    rng = np.random.default_rng(7)
    campaign, _, _ = simulate_campaign(TABLE_1, SPEC, 15, rng)
    g0 = geometry_vector(TABLE_1, layout)
    h = 1e-6
    J = np.column_stack([(closure_measurements(g0 + h * e, campaign.q, layout, ORIGIN)
                          - closure_measurements(g0 - h * e, campaign.q, layout, ORIGIN)) / (2 * h)
                         for e in np.eye(layout.size)])
    s = np.linalg.svd(J, compute_uv=False)
    numerical = int(np.sum(s > s[0] * 1e-6))
    assert numerical == expected and s[expected - 1] / s[0] > 1e-4 and (expected == s.size or s[expected] / s[0] < 1e-8)
    problem = Problem(TABLE_1, campaign, layout, frame_origin=ORIGIN if layout.frame else None)
    ident = identify_problem(problem, initial_state(problem), method="reflectors")
    assert ident.rank == numerical
    held = set(PLATFORM_FRAME) | (set(frame_names()[:6]) if layout.frame else set())
    assert set(ident.non_identifiable) == held


@functools.cache
def identifiability():
    return method_identifiability(SPEC, "reflectors")


def test_three_reflectors_recover_the_geometry_within_4_sigma():
    """Positions alone, no orientation: every identifiable parameter (all but F_E's six) within 4σ of the truth."""
    rng = np.random.default_rng(11)
    ident = identifiability()
    assert ident.rank == 45 and set(ident.non_identifiable) == set(PLATFORM_FRAME)
    truth = perturb_robot(TABLE_1, LAYOUT, ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, SPEC, 2 * SPEC.default_configurations(), rng, noise=Noise())
    assert not campaign.has_position.any()
    result = calibrate(Problem(TABLE_1, campaign, LAYOUT, Noise()), method="reflectors")
    assert result.converged and result.trusted, (result.message, result.fit)
    assert_within_4_sigma(result, truth, LAYOUT, ident.identifiable)
    idx = LAYOUT.indices(ident.identifiable)
    # The estimate moved: the nominal is many σ from the truth.
    assert np.abs((geometry_vector(TABLE_1, LAYOUT)[idx] - geometry_vector(truth, LAYOUT)[idx]) / result.std[idx]).max() > 10


def test_in_an_instrument_frame_the_frame_and_geometry_are_recovered():
    """The base frame's six coordinates are held (the instrument frame absorbs them), so the truth keeps them."""
    rng = np.random.default_rng(12)
    free = tuple(n for n in identifiability().identifiable if n not in frame_names()[:6])
    truth = perturb_robot(TABLE_1, LAYOUT, free, rng)
    R, t = simulate_campaign(truth, SPEC, 60, rng)[1:]
    true_frame = Frames(expmap(np.array([0.02, -0.01, 0.5])), np.array([2.0, -1.0, 0.4]))
    campaign = measure(truth, SPEC, R, t, rng, Noise(), frames=true_frame)
    from gcal.api import calibration_layout
    layout = calibration_layout(campaign, frame="estimate")
    assert layout.frame and not layout.target
    result = calibrate(Problem(TABLE_1, campaign, layout, Noise()), method="reflectors")
    assert result.converged, result.message
    frame = result.measurement_frame
    # Body errors, as the σ are stated: instrument_T_base·Exp(ε) with ε = [ω, v].
    error = np.r_[logmap(true_frame.instrument_R_base.T @ frame.rotation),
                  true_frame.instrument_R_base.T @ (frame.translation - true_frame.instrument_t_base)]
    assert np.abs(error / frame.std).max() < 4, np.round(error / frame.std, 2)
    assert_within_4_sigma(result, truth, layout, free)


def test_a_campaign_file_keeps_its_reflector_columns_and_refuses_a_partial_one(tmp_path):
    campaign, _, _ = simulate_campaign(TABLE_1, SPEC, 5, np.random.default_rng(5), noise=Noise())
    campaign.measurements["reflectors"][2, 3:6] = np.nan
    write_campaign(campaign, tmp_path / "c.csv")
    header = (tmp_path / "c.csv").read_text().splitlines()[0].split(",")
    assert all(c in header for j in (1, 2, 3) for c in reflector_columns(j))
    back = read_campaign(tmp_path / "c.csv")
    np.testing.assert_array_equal(back.measurements["reflectors"], campaign.measurements["reflectors"])
    lines = (tmp_path / "c.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[header.index("r3_py")] = ""
    (tmp_path / "bad.csv").write_text("\n".join(lines[:2] + [",".join(cells)] + lines[3:]) + "\n")
    with pytest.raises(GcalInputError, match=r"bad.csv row 2: r3_px, r3_py, r3_pz must be given together"):
        read_campaign(tmp_path / "bad.csv")


def test_the_robot_file_table_gives_the_nominal_reflectors(tmp_path):
    text = robot_toml(TABLE_1) + "[reflectors]\nr1 = [0.1, 0.0, 0.05]\nr3 = [0.0, 0.3, 0.05]\n"
    (tmp_path / "r.toml").write_text(text)
    robot = load_robot(tmp_path / "r.toml")
    g = geometry_vector(robot, LAYOUT)
    np.testing.assert_array_equal(g[LAYOUT.indices(reflector_names(1) + reflector_names(3))],
                                  [0.1, 0.0, 0.05, 0.0, 0.3, 0.05])
    # Reflector 2, left out: 2 cm above the S-joint centre of leg 3.
    np.testing.assert_allclose(g[LAYOUT.indices(reflector_names(2))], TABLE_1.platform[2] + [0, 0, 0.02])
    (tmp_path / "again.toml").write_text(robot_toml(robot))
    assert load_robot(tmp_path / "again.toml").measured == robot.measured
    for bad, words in (("r13 = [0, 0, 0]", "must hold only r1 … r12"), ("r1 = [0, 0]", "'r1' must be [x, y, z]")):
        (tmp_path / "bad.toml").write_text(robot_toml(TABLE_1) + f"[reflectors]\n{bad}\n")
        with pytest.raises(GcalInputError, match=words.replace("[", r"\[").replace("]", r"\]")):
            load_robot(tmp_path / "bad.toml")


@pytest.mark.parametrize("frame, rank", [("base", 45), ("estimate", 45)])
def test_the_command_line_simulates_identifies_and_calibrates_reflectors(cli, tmp_path, frame, rank):
    data, out = tmp_path / "r.csv", tmp_path / "R.json"
    extra = ("--instrument-frame", "0.5,0.2,0.1,1,2,30") if frame == "estimate" else ()
    code, _, err = cli("simulate", "--method", "reflectors", "--seed", 3, *extra, "--out", data)
    assert code == 0, err
    code, printed, err = cli("calibrate", "--data", data, "--frame", frame, "--out", out)
    assert code == 0, err
    result = json.loads(out.read_text())
    assert result["method"] == "reflectors" and result["status"] == "converged" and result["fit"]["consistent"]
    assert result["rank"] == rank and set(result["residuals"]) == {"q", "reflectors"}
    assert "reflector positions" in printed or "reflectors" in printed
    code, printed, err = cli("identify", "--method", "reflectors", "--frame", frame)
    assert code == 0, err
    assert f"rank              {rank}" in printed


def test_a_partial_reflector_on_the_command_line_names_file_row_and_columns(cli, tmp_path):
    data = tmp_path / "r.csv"
    assert cli("simulate", "--method", "reflectors", "--seed", 1, "--out", data)[0] == 0
    lines = data.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[4].split(",")
    cells[header.index("r2_pz")] = ""
    data.write_text("\n".join(lines[:4] + [",".join(cells)] + lines[5:]) + "\n")
    code, _, err = cli("calibrate", "--data", data, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "r.csv", "row 4", "r2_pz")
    assert not (tmp_path / "R.json").exists()
