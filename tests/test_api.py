"""The public API (gcal/__init__.py, gcal.api): what the command decides, decided by the library."""
import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
import gcal
from gcal.api import calibration_layout, holdout_rows, infer_method, method_spec
from gcal.io.campaign import Campaign, campaign_csv
from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.analysis.paper import PAPER_ROWS
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import robot_toml

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def position():
    """The README's walk-through campaign: 300 position configurations, seed 1."""
    return gcal.simulate("position", n_configs=300, seed=1)


def test_import_gcal_loads_neither_numpy_nor_gtsam():
    code = "import sys, gcal; print('numpy' in sys.modules, 'gtsam' in sys.modules, callable(gcal.calibrate))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False", "True"]


def test_the_command_line_loads_the_api_only_when_a_command_runs():
    """``gcal --help`` and the Ctrl-C guard of the start-up do not wait for scipy.stats (about 2 s)."""
    code = "import sys, gcal.cli; print('gcal.api' in sys.modules, 'gcal.estimation.calibration' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


def test_no_module_shares_a_name_with_an_api_function():
    """``gcal.<name>`` is always the API's function: no module, at any depth, is named like one."""
    modules = {p.stem for p in (ROOT / "gcal").rglob("*.py")} | {p.name for p in (ROOT / "gcal").iterdir() if p.is_dir()}
    functions = {name for name in gcal.__all__ if callable(getattr(gcal, name, None))}
    assert "calibrate" in functions and "identify" in functions          # the check has something to check
    assert modules & functions == set()
    for name in ("calibrate", "identify", "simulate", "export"):
        assert getattr(gcal, name) is getattr(gcal.api, name)
    with pytest.raises(AttributeError):
        gcal.no_such_name


def test_the_api_sits_below_the_reports_and_the_command_line():
    """gcal.api and the modules it is made of import neither report, plots nor cli (at any depth)."""
    import ast
    for name in ("api", "arguments", "synthetic"):
        tree = ast.parse((ROOT / "gcal" / f"{name}.py").read_text())
        used = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not {m for m in used if m.split(".")[:2] in (["gcal", "report"], ["gcal", "plots"], ["gcal", "cli"])}


def test_method_spec_reads_what_describe_writes():
    for row in PAPER_ROWS:
        assert method_spec(row.spec.describe()) == row.spec
    assert method_spec(MethodSpec("pose")) == MethodSpec("pose")
    with pytest.raises(GcalInputError, match="unknown method"):
        method_spec("laser")
    with pytest.raises(GcalInputError, match="must be a str"):
        method_spec(3)


def _campaign(spec, n=40, seed=0):
    return gcal.simulate(spec, n_configs=n, seed=seed).campaign


def test_infer_method_names_every_kind_of_column():
    pose, position = _campaign("pose"), _campaign("position")
    assert infer_method(pose) == "pose"
    assert infer_method(Campaign.concatenate([pose, position])) == "pose+position"
    assert infer_method(_campaign("inclinometers")) == "inclinometers"
    assert infer_method(_campaign("locked U1,S4", 30)) == "locked S4,U1"
    assert infer_method(_campaign("encoders 1.1,3.2")) == "encoders 1.1,3.2"
    with pytest.raises(GcalInputError, match="leg readings only"):
        infer_method(Campaign.empty(position.q))


def test_the_layout_follows_the_campaign():
    assert calibration_layout(_campaign("inclinometers")) == Layout(measured=("gamma",))
    assert calibration_layout(_campaign("position")) == Layout(frame=True)
    assert calibration_layout(_campaign("position"), frame="base") == Layout()
    assert calibration_layout(_campaign("pose")) == Layout(frame=True, target=True)
    encoders = _campaign("encoders 1.1,3.2")
    assert calibration_layout(encoders) == Layout()
    assert calibration_layout(encoders, encoder_offsets=True).measured == ("t1off1", "t2off3")
    with pytest.raises(GcalInputError, match="--frame estimate: the campaign has no measured positions"):
        calibration_layout(encoders, frame="estimate")
    with pytest.raises(GcalInputError, match="--encoder-offsets: the campaign has no encoder angles"):
        calibration_layout(_campaign("position"), encoder_offsets=True)
    with pytest.raises(GcalInputError, match="frame must be"):
        calibration_layout(_campaign("position"), frame="world")


def test_problem_refuses_a_layout_that_does_not_fit_the_campaign():
    with pytest.raises(GcalInputError, match="need the unknowns gamma"):
        Problem(TABLE_1, _campaign("inclinometers"), Layout())
    with pytest.raises(GcalInputError, match="instrument frame needs measured positions"):
        Problem(TABLE_1, _campaign("encoders 1.1"), Layout(frame=True))
    with pytest.raises(GcalInputError, match="'t1off7' is no unknown that a measurement type declares"):
        Problem(TABLE_1, _campaign("encoders 1.1"), Layout(measured=("t1off7",)))


def test_holdout_rows_are_drawn_from_the_position_rows_only():
    mixed = Campaign.concatenate([_campaign("position", 40), _campaign("inclinometers", 40)])
    rows = holdout_rows(mixed, 0.25, seed=3)
    assert rows.size == 10 and np.all(rows < 40) and np.all(np.diff(rows) > 0)
    assert np.array_equal(rows, holdout_rows(mixed, 0.25, seed=3))
    assert not np.array_equal(rows, holdout_rows(mixed, 0.25, seed=4))
    assert holdout_rows(mixed, 0.0).size == 0
    with pytest.raises(GcalInputError, match="--holdout needs configurations with a measured position"):
        holdout_rows(_campaign("inclinometers"), 0.2)
    with pytest.raises(GcalInputError, match="holds out none"):
        holdout_rows(mixed, 0.001)


def test_simulate_writes_what_the_command_writes(position, tmp_path, capsys):
    out = tmp_path / "campaign.csv"
    assert main(["simulate", "--method", "position", "--configs", "300", "--seed", "1", "--out", str(out)]) == 0
    assert out.read_text() == campaign_csv(position.campaign)
    assert (tmp_path / "campaign.truth.toml").read_text() == position.truth_toml()
    assert "[measurement_frame]" not in position.truth_toml() and position.frames is None


def test_calibrate_gives_what_the_command_gives(position, tmp_path, capsys):
    data, result = tmp_path / "campaign.csv", tmp_path / "result.json"
    data.write_text(campaign_csv(position.campaign))
    assert main(["calibrate", "--data", str(data), "--frame", "base", "--holdout", "0.2", "--out", str(result)]) == 0
    fit = gcal.calibrate(gcal.load_campaign(data), frame="base", holdout=0.2)
    assert fit.trusted and fit.held_out.size == 60
    assert json.loads(result.read_text()) == json.loads(json.dumps(fit.to_json()))
    assert fit.to_json()["accuracy"]["after"]["position"]["rms"] < 30e-6


def test_calibrate_recovers_the_true_robot_within_its_sigma(position):
    fit = gcal.calibrate(position.campaign, TABLE_1, frame="base")
    r = fit.result
    true = geometry_vector(position.truth, fit.problem.layout)
    z = (r.estimate - true)[r.identifiable] / r.std[r.identifiable]
    assert r.rank == 39 and np.abs(z).max() < 4.5             # 39 parameters: |z| > 4.5 has odds about 3e-4
    held = r.nominal_vector[~r.identifiable]
    assert np.array_equal(r.estimate[~r.identifiable], held)  # the gauge: held at nominal


def test_identify_a_method_and_a_campaign(position):
    by_method = gcal.identify("position")
    assert by_method.rank == 39 and by_method.non_identifiable == ("yB2", "zB2", "zB6")
    by_campaign = gcal.identify(position.campaign, frame="base")
    assert by_campaign.rank == 39 and by_campaign.non_identifiable == ("yB2", "zB2", "zB6")
    in_frame = gcal.identify(position.campaign)                       # an instrument frame, by default
    assert (in_frame.rank, len(in_frame.priority_order)) == (39, 48)
    assert gcal.identify("position", frame=True).non_identifiable == in_frame.non_identifiable
    assert gcal.identify("position", frame="base").non_identifiable == ("yB2", "zB2", "zB6")
    assert "t1off1" in gcal.identify("encoders 1.1", encoder_offsets=True).priority_order
    with pytest.raises(GcalInputError, match="only for method 'encoders'"):
        gcal.identify("position", encoder_offsets=True)
    assert gcal.identify(position.campaign, frame="base").identifiable == gcal.calibrate(
        position.campaign, frame="base").result.identifiability.identifiable
    with pytest.raises(GcalInputError, match="source must be"):
        gcal.identify(42)


def test_forward_and_inverse_kinematics_are_each_others_inverse(position):
    R, t = position.world_R_ee[:5], position.world_t_ee[:5]
    q = gcal.inverse_kinematics(R, t, position.truth)
    assert q.shape == (5, 6)
    R2, t2 = gcal.forward_kinematics(q, position.truth)
    assert np.allclose(R2, R, atol=1e-10) and np.allclose(t2, t, atol=1e-10)
    one_R, one_t = gcal.forward_kinematics(q[0], position.truth)
    assert one_R.shape == (3, 3) and one_t.shape == (3,)
    assert gcal.inverse_kinematics(one_R, one_t, position.truth).shape == (6,)
    # the readings the simulation measured, up to their noise (σ = 2 µm)
    assert np.abs(q - position.campaign.q[:5]).max() < 1e-5
    with pytest.raises(GcalInputError, match="expected"):
        gcal.inverse_kinematics(R, t[:, :2])


def test_forward_kinematics_names_a_configuration_without_a_pose():
    q = np.zeros((2, 6))
    q[1, 5] = 3.0                                                     # leg 6 three metres longer than the others
    with pytest.raises(GcalInputError, match="configuration 2"):
        gcal.forward_kinematics(q)


def test_simulate_in_an_instrument_frame_keeps_the_truth_in_the_base_frame():
    sim = gcal.simulate("pose", n_configs=30, seed=2, instrument_frame="2,0,0.5,0,0,30",
                        target_frame="0.01,0,0,0,0,0")
    R, t = sim.instrument_frame
    assert np.allclose(t, [2, 0, 0.5]) and np.isclose(np.degrees(np.arctan2(R[1, 0], R[0, 0])), 30)
    assert "[measurement_frame]" in sim.truth_toml() and "[target_frame]" in sim.truth_toml()
    measured = sim.campaign.position
    world = (sim.world_t_ee + np.einsum("nij,j->ni", sim.world_R_ee, [0.01, 0, 0])) @ R.T + t
    assert np.abs(measured - world).max() < 1e-4                      # the noise is 10 µm
    with pytest.raises(GcalInputError, match="--target-frame is for method pose"):
        gcal.simulate("position", instrument_frame="0,0,0,0,0,0", target_frame="0,0,0,0,0,0")
    with pytest.raises(GcalInputError, match="--target-frame needs --instrument-frame"):
        gcal.simulate("pose", target_frame="0,0,0,0,0,0")


def test_noise_false_simulates_exact_readings():
    sim = gcal.simulate("position", n_configs=10, seed=4, noise=False)
    q = gcal.inverse_kinematics(sim.world_R_ee, sim.world_t_ee, sim.truth)
    assert np.abs(q - sim.campaign.q).max() < 1e-12
    assert np.abs(sim.campaign.position - sim.world_t_ee).max() == 0.0


def test_export_is_the_command_s_file(tmp_path, capsys):
    robot = tmp_path / "robot.toml"
    robot.write_text(robot_toml(TABLE_1))
    out = tmp_path / "hexapod.hal"
    assert main(["export", str(robot), "--format", "linuxcnc", "--out", str(out)]) == 0
    from gcal.io.controllers import source_of
    assert out.read_text() == gcal.export(gcal.load_robot(robot), "linuxcnc", "mm", source_of(robot))


def test_calibrate_checks_its_options_before_the_work(position):
    with pytest.raises(GcalInputError, match="--max-iterations must be at least 1"):
        gcal.calibrate(position.campaign, max_iterations=0)
    with pytest.raises(GcalInputError, match="--method inclinometers: the campaign has no columns for it"):
        gcal.calibrate(position.campaign, method="inclinometers")
    with pytest.raises(GcalInputError, match="leaves 1 of 3 configurations"):
        gcal.calibrate(position.campaign.subset([0, 1, 2]), holdout=0.5)
    with pytest.raises(GcalInputError, match="--noise"):
        gcal.calibrate(position.campaign, noise="q=-1")
    with pytest.raises(GcalInputError, match="--solver must be one of"):
        gcal.calibrate(position.campaign, solver="cholesky")
    with pytest.raises(GcalInputError, match="--noise-scale must be"):
        gcal.calibrate(position.campaign, noise_scale="guess")
    setup = gcal.setup_calibration(position.campaign, frame="base", holdout=0.1, seed=5)
    assert setup.problem.campaign.n + setup.held_out.size == 300 and setup.method == "position"


@pytest.mark.parametrize("noise", [{"q": 3e-6, "position": 2e-5}, "q=3e-6,position=2e-5",
                                   gcal.Noise(q=3e-6, position=2e-5)], ids=["dict", "text", "Noise"])
def test_noise_is_taken_as_a_dict_a_noise_or_its_text_alike(noise):
    sim = gcal.simulate("position", n_configs=20, seed=4, noise=noise)
    reference = gcal.simulate("position", n_configs=20, seed=4, noise=gcal.Noise(q=3e-6, position=2e-5))
    np.testing.assert_array_equal(sim.campaign.q, reference.campaign.q)
    fit = gcal.calibrate(reference.campaign, frame="base", noise=noise)
    assert fit.problem.noise == gcal.Noise(q=3e-6, position=2e-5)


@pytest.mark.parametrize("noise, error, words", [
    (2e-6, TypeError, "noise must be a Noise, a dict"),
    (["q=2e-6"], TypeError, "got list"),
    ({"q": "2e-6"}, TypeError, "q must be a number"),
    ({"qq": 2e-6}, GcalInputError, "unknown key 'qq'"),
    ({"q": -1.0}, GcalInputError, "must be a positive number"),
    ({"q": 5.0}, GcalInputError, "not a plausible standard deviation"),
])
def test_noise_of_another_type_or_with_a_bad_entry_is_a_clear_error(noise, error, words):
    for call in (lambda: gcal.simulate("position", n_configs=20, noise=noise),
                 lambda: gcal.setup_calibration(gcal.simulate("position", n_configs=20).campaign, noise=noise)):
        with pytest.raises(error, match=words):
            call()


def test_montecarlo_and_make_plan_take_the_method_then_the_robot_as_simulate_does():
    from gcal.planning import monte_carlo, plan as planning
    mc = gcal.montecarlo("position", trials=3, n_configs=40, seed=2)
    direct = monte_carlo.montecarlo(gcal.TABLE_1, gcal.method_spec("position"), 3, n_configs=40, seed=2)
    assert isinstance(mc, gcal.MonteCarloResult) and mc.trials == 3
    assert np.array_equal(mc.rms_error, direct.rms_error) and mc.mean_nees == direct.mean_nees
    p = gcal.make_plan("position", n_configs=20, pool_size=300, seed=1)
    q = planning.make_plan(gcal.TABLE_1, gcal.method_spec("position"), 20, pool_size=300, seed=1)
    assert isinstance(p, gcal.Plan) and len(p.rows) == 20
    assert np.array_equal(p.rows, q.rows)
    with pytest.raises(TypeError, match="noise"):
        gcal.montecarlo("position", trials=1, noise=3.0)
