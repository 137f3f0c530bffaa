"""Identify and calibrate on the hexaglide (6-PUS) and the rotary hexapod (6-RUS).

The ranks and non-identifiable sets that ``gcal identify`` reports are checked against a Jacobian that
owes nothing to the factors: each parameter is moved by ±h, the closures are solved for the poses by the
direct kinematics at the same readings (legs exact), the measured quantities are written from the poses
directly, and the rank is that of the central differences. Recovery: campaigns simulated on a perturbed
robot (2 mm and 2 mrad on every identifiable parameter) are calibrated back.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.analysis.paper import identify_method
from gcal.cli import main
from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.kinematics import direct_kinematics, readings
from gcal.model.lie import logmap
from gcal.io.robot_file import load_robot
from gcal.simulation.simulator import perturb_robot, sample_poses, simulate_campaign

ROBOTS = Path(__file__).resolve().parent.parent / "robots"
FILES = {"hexaglide": ROBOTS / "hexaglide.toml", "rotary": ROBOTS / "rotary_hexapod.toml"}
METHODS = ("pose", "position", "inclinometers", "ballbar")
STEP = 1e-5              # m or rad: truncation ~STEP²·f‴ and rounding ~1e-15/STEP, both ~1e-10
GAP = 1e-7               # numerical rank: singular values above GAP·σ_max (identifiable ones are ≥ 1e-5·σ_max)


def _measured(spec, layout, g, R, t, R0):
    """The method's measured quantities at poses ``R, t`` ``(n, …)``, written from the pose (not the factors)."""
    if spec.method == "pose":
        return np.concatenate([t, logmap(np.swapaxes(R0, 1, 2) @ R)], axis=1)
    if spec.method == "position":
        return t
    if spec.method == "inclinometers":
        gamma = g[layout.index("gamma")]
        u = np.array([[1.0, 0.0, 0.0], [np.cos(gamma), np.sin(gamma), 0.0]])
        return np.arcsin(R[:, 2, :] @ u.T)
    base = g[layout.indices(["bar_xA", "bar_yA", "bar_zA"])]
    platform = g[layout.indices(["bar_xB", "bar_yB", "bar_zB"])]
    return np.linalg.norm((R @ platform) + t - base, axis=1)[:, None]


def central_differences(measure, g0):
    """``d measure / d g`` at ``g0`` by central differences of step :data:`STEP`, one column per parameter."""
    J = np.empty((measure(g0).size, g0.size))
    for j in range(g0.size):
        d = np.zeros(g0.size)
        d[j] = STEP
        J[:, j] = (measure(g0 + d) - measure(g0 - d)) / (2 * STEP)
    return J


def numerical_rank(robot, spec, seed=7):
    """Rank of d(measurements)/d(parameters) with the legs exact, the Jacobian and the layout.

    As many random configurations as identify draws by default (about four equations per parameter).
    """
    layout = spec.layout()
    R0, t0 = sample_poses(robot, spec.default_configurations(), np.random.default_rng(seed))
    q = readings(R0, t0, robot)
    g0 = geometry_vector(robot, layout)

    def measure(g):
        moved = robot.with_vector(layout, g)
        R, t, ok = direct_kinematics(q, moved, R0, t0)
        assert ok.all()
        return _measured(spec, layout, g, R, t, R0).ravel()

    J = central_differences(measure, g0)
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > GAP * s[0])), J, layout


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", sorted(FILES))
def test_identify_agrees_with_a_numerical_rank_of_the_closures(name, method, tmp_path, capsys):
    out = tmp_path / "identify.json"
    assert main(["identify", "--robot", str(FILES[name]), "--method", method, "--json", str(out)]) == 0
    capsys.readouterr()
    data = json.loads(out.read_text())
    robot = load_robot(FILES[name])
    spec = MethodSpec(method, architecture=robot.architecture)
    rank, J, layout = numerical_rank(robot, spec)
    s = np.linalg.svd(J, compute_uv=False)
    assert s[rank - 1] / s[0] > 1e2 * GAP and (rank == len(s) or s[rank] / s[0] < 1e-1 * GAP), s / s[0]   # a clear gap
    assert data["rank"] == rank == len(data["identifiable"])
    assert set(data["identifiable"]) | set(data["non_identifiable"]) == set(layout.names)
    kept = np.linalg.svd(J[:, layout.indices(data["identifiable"])], compute_uv=False)
    assert kept[-1] / s[0] > 1e2 * GAP     # the identifiable set is a basis of what the measurements see
    assert set(data["non_identifiable"]) == DOCUMENTED[name, method]


FRAME = {"xA1", "yA1", "zA1", "yA2", "zA2", "zA6", "xB1", "yB1", "yB2", "zB1", "zB2", "zB6"}
RAILS = {f"xA{i}" for i in range(1, 7)}
# What docs/model.md says each method leaves on the shipped robots (the inclinometers: the Stewart-Gough's
# eight frame coordinates, with the base's shift along x taken by the rails on the hexaglide).
DOCUMENTED = {
    ("rotary", "pose"): set(), ("rotary", "position"): {"yB2", "zB2", "zB6"},
    ("rotary", "inclinometers"): {"xA1", "yA1", "yA2", "zA6", "xB1", "yB2", "zB6", "yB6"},
    ("rotary", "ballbar"): FRAME,
    ("hexaglide", "pose"): RAILS, ("hexaglide", "position"): RAILS | {"yB2", "zB2", "zB6"},
    ("hexaglide", "inclinometers"): RAILS | {"qoff6", "yA1", "yA2", "zA6", "xB1", "yB2", "zB6"},
    ("hexaglide", "ballbar"): RAILS | FRAME | {"bar_xA"},
}


RECOVERY = [(name, method) for name in sorted(FILES) for method in ("pose", "position")]


def recovery(name, spec, noise, seed, size=3):
    """Calibrate a campaign of ``size`` default campaigns simulated on robot ``name`` perturbed by 2 mm / 2 mrad."""
    robot = load_robot(FILES[name])
    ident = identify_method(robot, spec)
    layout = spec.layout()
    rng = np.random.default_rng(seed)
    truth = perturb_robot(robot, layout, ident.identifiable, rng, length_sigma=2e-3, angle_sigma=2e-3)
    campaign, _, _ = simulate_campaign(truth, spec, spec.default_configurations() * size, rng, noise=noise)
    result = calibrate(Problem(robot, campaign, layout, noise or Noise()), method=spec.method)
    assert result.converged, result.message
    idx = layout.indices(ident.identifiable)
    return result, geometry_vector(truth, layout)[idx], geometry_vector(result.robot, layout)[idx], idx, layout


def assert_within_4_sigma(result, true, est, idx, layout):
    z = (est - true) / result.std[idx]
    assert np.abs(z).max() < 4, dict(zip(np.array(layout.names)[idx], np.round(z, 2)))


def assert_exact(result, true, est, idx, layout):
    lengths = np.array([n not in layout.angle_names() for n in np.array(layout.names)[idx]])
    np.testing.assert_allclose(est[lengths], true[lengths], rtol=0, atol=1e-9)
    np.testing.assert_allclose(est[~lengths], true[~lengths], rtol=0, atol=1e-8)


def _spec(name, method):
    return MethodSpec(method, architecture=load_robot(FILES[name]).architecture)


@pytest.mark.parametrize("name,method", RECOVERY)
def test_every_identifiable_parameter_is_recovered_within_4_sigma(name, method):
    assert_within_4_sigma(*recovery(name, _spec(name, method), Noise(), seed=11))


@pytest.mark.parametrize("name,method", RECOVERY)
def test_a_noise_free_campaign_is_recovered_exactly(name, method):
    assert_exact(*recovery(name, _spec(name, method), None, seed=12))


@pytest.mark.parametrize("fmt", ["linuxcnc", "json"])
def test_export_refuses_legs_it_cannot_describe(fmt, tmp_path, capsys):
    out = tmp_path / "robot.out"
    assert main(["export", str(FILES["hexaglide"]), "--format", fmt, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'pus' legs" in err and not out.exists(), err


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FILES))
def test_a_plan_beats_random_configurations(name, tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "--robot", str(FILES[name]), "--method", "position", "--configs", "40", "--frame", "base",
                 "--pool", "2000", "--out", str(out), "--seed", "3"]) == 0
    text = capsys.readouterr().out
    line = next(l for l in text.splitlines() if l.startswith("equivalent"))
    assert int(line.split()[1]) > 40, line
    campaign = tmp_path / "planned.csv"
    assert main(["simulate", "--robot", str(FILES[name]), "--method", "position", "--plan", str(out),
                 "--out", str(campaign)]) == 0


def test_readings_the_nominal_robot_cannot_close_start_at_the_least_squares_pose():
    """Near a singularity a 2 mm error leaves the nominal robot no pose for the truth's readings."""
    from gcal.estimation.graph import CLOSURE_SLACK, initial_state
    from gcal.model.kinematics import closure_miss
    robot = load_robot(FILES["hexaglide"])
    spec = MethodSpec("position", architecture="pus")
    layout = spec.layout()
    for seed in range(40):
        rng = np.random.default_rng(seed)
        truth = perturb_robot(robot, layout, layout.names, rng, 4e-3, 4e-3)
        R, t = sample_poses(truth, 400, rng)
        q = readings(R, t, truth)
        _, _, ok = direct_kinematics(q, robot)
        if not ok.all():
            break
    else:
        pytest.fail("no configuration out of the nominal robot's closure in 40 draws")
    rows = np.flatnonzero(~ok)
    campaign, _, _ = simulate_campaign(truth, spec, 2, rng)
    from gcal.io.campaign import Campaign
    campaign = Campaign(q=q[rows], measurements={k: np.full((len(rows), v.shape[1]), np.nan)
                                                 for k, v in campaign.measurements.items()})
    state = initial_state(Problem(robot, campaign, layout, Noise()))
    miss = closure_miss(campaign.q, robot, state.world_R_ee, state.world_t_ee)
    assert np.all((miss > 1e-9) & (miss < CLOSURE_SLACK))


def test_the_papers_table_is_refused_for_other_legs(tmp_path, capsys):
    assert main(["paper", "--robot", str(FILES["hexaglide"]), "--out", str(tmp_path / "p.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'pus' legs" in err and not (tmp_path / "p.html").exists(), err


def test_crank_angles_are_printed_in_radians(tmp_path, capsys):
    data = tmp_path / "c.csv"
    assert main(["simulate", "--robot", str(FILES["rotary"]), "--method", "pose", "--out", str(data)]) == 0
    assert main(["calibrate", "--robot", str(FILES["rotary"]), "--data", str(data), "--frame", "base"]) == 0
    lines = capsys.readouterr().out.splitlines()
    qoff = next(l for l in lines if l.startswith("qoff1 "))
    assert "mrad" in qoff and "µrad" in qoff, qoff
    rms = next(l for l in lines if l.startswith("residual RMS"))
    assert rms.split("q ", 1)[1].split()[1] == "µrad", rms
