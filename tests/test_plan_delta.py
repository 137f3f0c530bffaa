"""`gcal plan` on a delta: probe points in the printable disc, for Klipper's model and the full model.

The plan must beat Klipper's 7 default points and random points of the same number on its criterion, lie in
the disc, find the equivalent random size as the Stewart-Gough's planner defines it, agree with the covariance
of Klipper's own least squares at the planned points, and refuse what it cannot plan with one exit-2 line.
"""
import csv
from pathlib import Path

import numpy as np
import pytest

from gcal.cli import main
from gcal.estimation.klipper_fit import Observations, residuals
from gcal.estimation.klipper_gauge import MODELS, reduced_model
from gcal.io.delta_files import read_delta_robot
from gcal.planning.delta_points import KLIPPER_POINTS, disc_candidates, tool_points
from gcal.planning.information import geometry_covariance, indices_of
from gcal.planning.klipper_plan import plan_reduced
from gcal.planning.random_campaigns import RandomCampaigns
from tests.tolerances import rounding

ROBOT = Path(__file__).resolve().parent.parent / "robots" / "delta_printer.toml"
DELTA = read_delta_robot(ROBOT)
NOMINAL = reduced_model(DELTA, str(ROBOT))
RADIUS_MM = DELTA.print_radius * 1e3
SIGMA_MM = 0.01


def _plan(model="klipper-basic", n=7, criterion="d", pool=400, seed=2):
    return plan_reduced(NOMINAL, MODELS[model], RADIUS_MM, n, pool=pool, criterion=criterion, sigma_mm=SIGMA_MM,
                        seed=seed)


@pytest.mark.parametrize("model, n", [("klipper-basic", 7), ("klipper-basic", 15), ("klipper-extended", 12)])
def test_the_plan_beats_klippers_points_and_random_points_on_its_criterion(model, n):
    plan = _plan(model, n)
    info = plan.info
    rng = np.random.default_rng(5)
    rest = np.arange(KLIPPER_POINTS, info.F.shape[0])
    klipper = geometry_covariance(info, np.r_[np.arange(KLIPPER_POINTS),
                                              rng.choice(rest, n - KLIPPER_POINTS, replace=False)])
    if klipper is not None:           # Klipper's 7 (and more) identify the model: the plan is better on D
        assert plan.indices["d"] > indices_of(klipper)["d"]
    randoms = [geometry_covariance(info, rng.choice(rest, n, replace=False)) for _ in range(20)]
    d_random = [0.0 if c is None else indices_of(c)["d"] for c in randoms]
    assert plan.indices["d"] > max(d_random)              # better than every one of 20 random campaigns
    if n == KLIPPER_POINTS and model == "klipper-basic":  # the same number of points: a smaller largest σ too
        assert plan.klipper.klipper_alone is not None
        assert plan.indices["max-std"] < plan.klipper.klipper_alone


def test_klippers_seven_points_cannot_identify_the_nine_parameters():
    plan = _plan("klipper-extended", 9)
    assert plan.klipper.klipper_rank == 7 and plan.klipper.klipper_alone is None


def test_the_predicted_sigma_is_that_of_klippers_least_squares_at_the_planned_points():
    plan = _plan("klipper-basic", 10)
    stable = NOMINAL.stable_position(np.column_stack([plan.xy, np.zeros(len(plan.xy))]))
    obs = Observations(heights=np.zeros(len(stable)), height_stable=stable, height_sigma=SIGMA_MM)
    _, J = residuals(NOMINAL, obs, MODELS["klipper-basic"])
    sigma = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    np.testing.assert_allclose(plan.std, sigma, rtol=1e-6)


@pytest.mark.parametrize("model", ["klipper-basic", "klipper-extended"])
def test_the_planned_points_lie_in_the_printable_disc(model):
    plan = _plan(model, 12)
    assert np.all(np.hypot(plan.xy[:, 0], plan.xy[:, 1]) <= RADIUS_MM)


def test_the_full_models_candidates_put_the_probe_on_the_bed_in_the_disc():
    robot = DELTA.robot()
    c = disc_candidates(robot, DELTA, 50, np.random.default_rng(0))
    xy = (c.world_t_ee + DELTA.probe_offset - DELTA.bed_point)[:, :2]
    assert np.all(np.hypot(xy[:, 0], xy[:, 1]) <= DELTA.print_radius)
    np.testing.assert_allclose(tool_points(DELTA, xy), c.world_t_ee, rtol=0, atol=rounding(1.0))
    probe = np.einsum("kij,j->ki", c.world_R_ee, DELTA.probe_offset) + c.world_t_ee
    heights = (probe - DELTA.bed_point) @ DELTA.bed_normal
    np.testing.assert_allclose(heights, 0.0, rtol=0, atol=rounding(1.0, factor=1e3))


def test_the_equivalent_random_size_is_the_smallest_size_whose_median_reaches_the_plan():
    seed = 2
    plan = _plan("klipper-basic", 7, seed=seed)
    randoms = RandomCampaigns(plan.info, np.random.default_rng([seed, 1]))     # as the planner draws them
    target = plan.indices["max-std"]
    m = plan.equivalent_random
    assert m is not None and m > 7
    assert randoms.median(m) <= target < randoms.median(m - 1)


def test_plan_on_a_delta_writes_points_and_readings_that_put_the_tool_there(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "--robot", str(ROBOT), "--method", "probe", "--model", "klipper-basic", "--configs", "7",
                 "--pool", "300", "--out", str(out), "--json", str(tmp_path / "p.json")]) == 0
    text = capsys.readouterr().out
    assert "Klipper's 7 default points: largest σ" in text and "equivalent" in text
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["config", "x", "y", "q1", "q2", "q3"] and len(rows) == 7
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    q = np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows])
    _, tool, converged = DELTA.tool_at(q)
    assert converged.all()
    np.testing.assert_allclose(tool, tool_points(DELTA, xy), rtol=0, atol=rounding(1.0, factor=1e4))


@pytest.mark.parametrize("argv, words", [
    (["--method", "distance"], "--method distance: a delta's plan chooses probe heights"),
    (["--method", "position"], "--method position: a delta's plan chooses probe heights"),
    (["--model", "klipper-basic", "--criterion", "i"], "--criterion i"),
    (["--model", "klipper-extended", "--configs", "8"], "need at least 9 points"),
    (["--workspace", "x=0.1"], "--workspace: not for a delta's plan"),
])
def test_a_delta_plan_it_cannot_make_is_one_exit_2_line(tmp_path, capsys, argv, words):
    args = {"--method": "probe", "--configs": "9", "--pool": "100", "--out": str(tmp_path / "p.csv")}
    for flag, value in zip(argv[::2], argv[1::2]):
        args[flag] = value
    code = main(["plan", "--robot", str(ROBOT)] + [x for kv in args.items() for x in kv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and words in err
    assert not (tmp_path / "p.csv").exists()


def test_a_klipper_model_plan_needs_a_delta_robot(tmp_path, capsys):
    code = main(["plan", "--method", "position", "--model", "klipper-basic", "--configs", "9",
                 "--out", str(tmp_path / "p.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "delta robot file" in err


def test_the_full_model_from_heights_alone_is_refused_with_exit_3_and_its_sigma(tmp_path, capsys):
    code = main(["plan", "--robot", str(ROBOT), "--method", "probe", "--configs", "40", "--pool", "300",
                 "--out", str(tmp_path / "p.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 3 and len(err.splitlines()) == 1 and "only in name" in err
    assert not (tmp_path / "p.csv").exists()


def test_the_full_models_sigma_from_heights_alone_agrees_with_an_independent_numerical_jacobian():
    """The exit-3 claim: from heights on the bed, the parameters identify calls identifiable have a largest σ far
    above their prior (1 mm, 1 mrad). Here the heights' Jacobian is central differences of the seam's direct
    kinematics at fixed readings (the closures solved for the pose), the height written from the probe values,
    not the factor's; the planner's σ of every parameter must agree with it."""
    from gcal.arguments import method_spec
    from gcal.cli.delta_plan import FULL_PRIOR
    from gcal.factors.registry import geometry_vector, nominal_values
    from gcal.model import kinematics
    from gcal.model.delta import paired_pose
    from gcal.planning.delta_points import pool_identifiability
    from gcal.planning.information import candidate_information
    from gcal.io.noise import Noise
    robot = DELTA.robot()
    spec = method_spec("probe", 6, "pss")
    c = disc_candidates(robot, DELTA, 200, np.random.default_rng(1))
    ident = pool_identifiability(robot, spec, c)
    info = candidate_information(robot, spec, c, ident.identifiable, Noise())
    F = info.F.reshape(-1, info.b)
    planned = np.sqrt(np.diag(np.linalg.pinv(F.T @ F)))

    layout = spec.layout()
    g0 = geometry_vector(robot, layout)
    _, q, _ = paired_pose(robot, c.world_t_ee)

    def heights(g):
        r = robot.with_vector(layout, g)
        R2, t2, converged = kinematics.direct_kinematics(q, r, c.world_R_ee, c.world_t_ee, tol=rounding(0.35))
        assert converged.all()
        v = nominal_values(r)
        p = np.einsum("nij,j->ni", R2, [v["probe_ox"], v["probe_oy"], v["probe_oz"]]) + t2
        return ((p[:, 2] - v["bed_z"] - v["bed_tx"] * p[:, 0] - v["bed_ty"] * p[:, 1])
                / np.hypot(1.0, np.hypot(v["bed_tx"], v["bed_ty"])))

    h = 1e-6
    cols = [layout.names.index(n) for n in info.names]
    J = np.column_stack([(heights(g0 + h * e) - heights(g0 - h * e)) / (2 * h) for e in np.eye(len(g0))[cols]])
    J *= info.scale / Noise().probe
    numerical = np.sqrt(np.diag(np.linalg.pinv(J.T @ J)))
    assert planned.max() > 10 * FULL_PRIOR and numerical.max() > 10 * FULL_PRIOR
    # the weakest direction's singular value is some 1e-7 of the largest; the differences' rounding
    # (closure tolerance 0.35 m·eps·k over h = 1e-6) perturbs it by a few 1e-3 relative (0.9 % seen): 10 % bounds it
    np.testing.assert_allclose(planned, numerical, rtol=0.1)


@pytest.mark.parametrize("model", ["full", "klipper-basic"])
def test_a_printable_disc_the_delta_cannot_reach_is_one_exit_2_line(tmp_path, capsys, model):
    robot = tmp_path / "big.toml"
    robot.write_text(ROBOT.read_text().replace("print_radius = 0.08", "print_radius = 0.4"))
    code = main(["plan", "--robot", str(robot), "--method", "probe", "--model", model, "--configs", "7",
                 "--pool", "50", "--out", str(tmp_path / "p.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "print_radius" in err and str(robot) in err
    assert not (tmp_path / "p.csv").exists()
