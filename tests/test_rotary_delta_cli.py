"""The rotary delta robot file through the command line: identify's rank against the independent numerical
ranks, a simulate → calibrate round trip from a truth with each crank rigid (a rotary delta file out that reads
back), the methods and the export that do not apply refused with one line."""
import csv
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcal.cli import main
from gcal.estimation.klipper_fit import disc_grid
from gcal.io.methods import MethodSpec
from gcal.io.rotary_delta_files import read_rotary_delta_robot, rotary_delta_toml
from gcal.model.klipper_rotary import KlipperRotaryDelta
from gcal.model.delta import rigid_carriages
from gcal.model.lie import wrap_angle
from tests.test_rotary_delta_estimation import probe_rank, position_rank
from tests.tolerances import rounding

ROBOT = Path(__file__).resolve().parent.parent / "robots" / "rotary_delta.toml"
DELTA = read_rotary_delta_robot(ROBOT)
# At the default perturbation (1 mm, 1 mrad) the position fit stops at its 100 iterations (exit 3; seeds 1-3);
# at 0.5 mm one seed in three converges, at 0.2 mm all three: the round trip is tested there.
PERTURBATION = "2e-4"


@pytest.mark.parametrize("method, rank", [("probe", probe_rank), ("position", position_rank)])
def test_identify_on_a_rotary_delta_file_gives_the_independent_rank(tmp_path, capsys, method, rank):
    out = tmp_path / "i.json"
    assert main(["identify", "--robot", str(ROBOT), "--method", method, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["rank"] == rank()


def _readings(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows, np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows])


def test_simulate_and_calibrate_a_rotary_delta_recover_every_identifiable_parameter(tmp_path, capsys):
    data, out, result = tmp_path / "c.csv", tmp_path / "cal.toml", tmp_path / "r.json"
    assert main(["simulate", "--robot", str(ROBOT), "--method", "position", "--seed", "2", "--length-error",
                 PERTURBATION, "--angle-error", PERTURBATION, "--out", str(data)]) == 0
    truth = read_rotary_delta_robot(tmp_path / "c.truth.toml")
    rows, q = _readings(data)
    assert list(rows[0]) == ["config", "q1", "q2", "q3", "px", "py", "pz"]      # one reading per crank
    seam = truth.robot()
    np.testing.assert_array_equal(rigid_carriages(seam).leg_parameters, seam.leg_parameters)   # cranks rigid
    np.testing.assert_array_equal(rigid_carriages(seam).offsets, seam.offsets)
    assert np.max(np.abs(truth.rod_lengths - DELTA.rod_lengths)) > 1e-5           # perturbed
    assert main(["calibrate", "--robot", str(ROBOT), "--data", str(data), "--frame", "base", "--robot-out",
                 str(out), "--out", str(result)]) == 0
    fit = json.loads(result.read_text())
    layout = MethodSpec("position", architecture="rss").layout()
    g = seam.vector(layout)
    z = {}
    for i, name in enumerate(layout.names):
        p = fit["parameters"][name]
        if p["identifiable"]:
            d = p["estimate"] - g[i]
            z[name] = (wrap_angle(d) if name.startswith(("az", "el", "qoff")) else d) / p["std"]
    assert len(z) == fit["rank"] == position_rank()
    assert max(abs(v) for v in z.values()) < 4, sorted(z.items(), key=lambda kv: -abs(kv[1]))[:3]
    # the file written is the rigid-crank rotary delta of the fitted seam (each crank's two rods' axes, radii
    # and zero angles averaged), and reads back to it
    estimate = np.array([fit["parameters"][name]["estimate"] for name in layout.names])
    expected = DELTA.with_seam(DELTA.robot().with_vector(layout, estimate))
    calibrated = read_rotary_delta_robot(out)
    assert calibrated.name.startswith(DELTA.name)
    for f in ("axes", "offsets", "crank_radii", "crank_joints", "effector_joints", "rod_lengths"):
        np.testing.assert_allclose(getattr(calibrated, f), getattr(expected, f), rtol=0, atol=1e-12)
    _, tool, converged = calibrated.tool_at(q)
    assert converged.all()


def test_a_rotary_delta_is_written_back_from_its_own_seam():
    same = DELTA.with_seam(DELTA.robot())
    for f in ("shoulder_points", "axes", "offsets", "crank_radii", "crank_joints", "effector_joints",
              "rod_lengths", "bed_point", "bed_normal", "probe_offset"):
        # metre-sized values through a mean of two equal rods and back: rounding of a unit quantity
        np.testing.assert_allclose(getattr(same, f), getattr(DELTA, f), rtol=0, atol=rounding(1.0))


@pytest.mark.parametrize("argv, words", [
    (["identify", "--robot", str(ROBOT), "--method", "ballbar"], ["does not apply to a delta", "probe"]),
    (["montecarlo", "--robot", str(ROBOT), "--method", "inclinometers", "--trials", "2"], ["does not apply"]),
    (["export", str(ROBOT), "--format", "klipper", "--units", "m", "--out", "k.cfg"], ["--units"]),
    (["export", str(ROBOT), "--format", "linuxcnc", "--out", "k.hal"], ["--format klipper"]),
])
def test_what_does_not_apply_to_a_rotary_delta_is_one_line(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err
    assert not list(tmp_path.iterdir())


def test_a_rotary_delta_campaign_names_a_reading_it_cannot_use(tmp_path, capsys):
    data = tmp_path / "c.csv"
    data.write_text("config,q1,q2,q3,q4,px,py,pz\n1,0.1,0.1,0.1,0.1,0,0,0.2\n")
    assert main(["calibrate", "--robot", str(ROBOT), "--data", str(data), "--robot-out", str(tmp_path / "r.toml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "'q4'" in err and str(data) in err, err
    assert not (tmp_path / "r.toml").exists()


def _block(path):
    """Klipper's rotary model of an exported block, read back as Klipper would: section, key, value."""
    values, section = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("["):
            section = line.strip("[]")
        elif ":" in line and not line.startswith("#"):
            key, value = line.split(":")
            values[section, key.strip()] = float(value)
    arm = [f"stepper_{t}" for t in "abc"]
    return KlipperRotaryDelta(values["printer", "shoulder_radius"], values["printer", "shoulder_height"],
                              *(tuple(values[s, key] for s in arm) for key in
                                ("angle", "upper_arm_length", "lower_arm_length", "position_endstop")),
                              tuple(DELTA.step_angles))


def test_export_klipper_of_the_imported_rotary_delta_gives_back_its_klipper_values(tmp_path, capsys):
    out = tmp_path / "k.cfg"
    assert main(["export", str(ROBOT), "--format", "klipper", "--out", str(out)]) == 0
    m = _block(out)
    # robots/rotary_delta.toml is examples/klipper/rotary_printer.cfg imported: exact parallelograms
    assert (m.shoulder_radius, m.shoulder_height) == (33.9, 412.9)
    assert m.angles == (30.0, 150.0, 270.0) and m.upper_arms == (170.0,) * 3 and m.lower_arms == (320.0,) * 3
    assert m.endstops == (252.0,) * 3
    assert "bed-height error 0.00 µm max, 0.00 µm RMS" in capsys.readouterr().out


def test_export_klipper_of_unequal_rods_states_the_height_error_the_pasted_block_leaves(tmp_path, capsys):
    """One crank's rods 0.3 mm unequal (the effector tilts): the block's own numbers, rounded as pasted, leave
    on the projection's points the bed-height error the command states (to its printed 0.01 µm)."""
    rods = DELTA.rod_lengths.copy()
    rods[0, 0] += 3e-4
    robot = tmp_path / "r.toml"
    robot.write_text(rotary_delta_toml(replace(DELTA, rod_lengths=rods)))
    out = tmp_path / "k.cfg"
    assert main(["export", str(robot), "--format", "klipper", "--out", str(out)]) == 0
    said = re.search(r"bed-height error ([0-9.]+) µm max, ([0-9.]+) µm RMS", capsys.readouterr().out)
    stated_max, stated_rms = float(said[1]), float(said[2])
    truth = read_rotary_delta_robot(robot)
    bed = np.column_stack([disc_grid(truth.print_radius), np.zeros(len(disc_grid(truth.print_radius)))])
    q, _ = truth.readings_at(bed)                                      # the bed frame is the base frame here
    height = (_block(out).position(-q / truth.step_angles)[:, 2] - 0.0) * 1e3     # µm
    assert stated_max > 1.0                                            # the tilt is not Klipper's to express
    assert abs(np.max(np.abs(height)) - stated_max) <= 0.02 and abs(np.sqrt(np.mean(height ** 2)) - stated_rms) <= 0.02
