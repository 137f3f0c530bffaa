"""A delta robot file through the command line: identify, simulate (carriage readings, a delta truth),
calibrate (a delta robot file out, which export --format klipper reads), and one exit-2 line for what does
not apply to a delta."""
import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcal.cli import main
from gcal.io.delta_files import read_delta_robot
from gcal.model.delta import rigid_carriages
from tests.tolerances import rounding

ROBOT = Path(__file__).resolve().parent.parent / "robots" / "delta_printer.toml"
DELTA = read_delta_robot(ROBOT)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_simulate_on_a_delta_writes_carriage_readings_and_a_delta_truth(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["simulate", "--robot", str(ROBOT), "--method", "position", "--configs", "30", "--seed", "1",
                 "--noise-free", "--length-error", "2e-4", "--angle-error", "2e-4", "--out", str(out)]) == 0
    rows = _rows(out)
    assert list(rows[0]) == ["config", "q1", "q2", "q3", "px", "py", "pz"]      # one reading per carriage
    truth = read_delta_robot(tmp_path / "c.truth.toml")                          # a delta robot file
    assert np.max(np.abs(truth.rod_lengths - DELTA.rod_lengths)) > 1e-5          # perturbed
    q = np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows])
    measured = np.array([[float(r[c]) for c in ("px", "py", "pz")] for r in rows])
    _, tool, converged = truth.tool_at(q)
    assert converged.all()
    # the truth file, written to the shortest exact decimal, moves the tool as the simulation's truth did
    np.testing.assert_allclose(tool, measured, rtol=0, atol=rounding(0.6, factor=1e5))


def test_identify_on_a_delta_file_and_the_methods_that_do_not_apply(capsys, tmp_path):
    assert main(["identify", "--robot", str(ROBOT), "--method", "probe", "--json", str(tmp_path / "i.json")]) == 0
    assert "rank" in capsys.readouterr().out
    for method in ("inclinometers", "ballbar", "locked", "encoders", "reflectors"):
        assert main(["identify", "--robot", str(ROBOT), "--method", method]) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and "does not apply to a delta" in err and "probe" in err, err


@pytest.mark.parametrize("header, word", [("config,q1,q2,q3,q4,probe_z", "'q4'"), ("config,q1,q2,probe_z", "q3"),
                                          ("config,q1,q2,q3,sigma_q1,probe_z", "'sigma_q1'")])
def test_a_delta_campaign_names_a_reading_it_cannot_use(tmp_path, capsys, header, word):
    data = tmp_path / "c.csv"
    values = {"config": "1", "q1": "0.1", "q2": "0.1", "q3": "0.1", "q4": "0.1", "sigma_q1": "1e-6",
              "probe_z": "0.01"}
    data.write_text(header + "\n" + ",".join(values[h] for h in header.split(",")) + "\n")
    assert main(["calibrate", "--robot", str(ROBOT), "--data", str(data), "--robot-out",
                 str(tmp_path / "r.toml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and word in err and str(data) in err, err
    assert not (tmp_path / "r.toml").exists()


def test_calibrate_on_a_delta_writes_a_delta_robot_file_that_exports_to_klipper(tmp_path, capsys):
    data = tmp_path / "c.csv"
    assert main(["simulate", "--robot", str(ROBOT), "--method", "position", "--configs", "60", "--seed", "4",
                 "--length-error", "0", "--angle-error", "0", "--out", str(data)]) == 0
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--robot", str(ROBOT), "--data", str(data), "--frame", "base", "--robot-out",
                 str(out)]) == 0
    calibrated = read_delta_robot(out)
    assert calibrated.name.startswith(DELTA.name)
    # the calibrated seam and the file written for it move the tool alike
    rows = _rows(data)
    q = np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows])
    _, tool, converged = calibrated.tool_at(q)
    assert converged.all()
    measured = np.array([[float(r[c]) for c in ("px", "py", "pz")] for r in rows])
    assert np.sqrt(np.mean((tool - measured) ** 2)) < 3e-5        # the fit's residual, 10 µm noise
    capsys.readouterr()
    assert main(["export", str(out), "--format", "klipper", "--out", str(tmp_path / "k.cfg")]) == 0
    assert "delta_radius" in (tmp_path / "k.cfg").read_text()


def test_a_delta_is_written_back_from_its_seam():
    """with_seam of a delta's own seam gives the delta back; of a perturbed seam with rigid carriages, a delta
    whose seam moves the tool as the perturbed one does (offset differences folded into the carriage joints)."""
    same = DELTA.with_seam(DELTA.robot())
    for f in ("rail_points", "rail_directions", "offsets", "carriage_joints", "effector_joints", "rod_lengths",
              "bed_point", "bed_normal", "probe_offset"):
        np.testing.assert_allclose(getattr(same, f), getattr(DELTA, f), rtol=0, atol=rounding(1.0))
    rng = np.random.default_rng(7)
    seam = DELTA.robot()
    x = seam.leg_parameters + np.column_stack([rng.normal(0, 1e-3, (6, 2)), rng.normal(0, 2e-4, 6)])
    # a seam fitted freely: its rods' offsets differ on one carriage (the rails agree)
    seam = replace(rigid_carriages(replace(seam, leg_parameters=x)), offsets=seam.offsets + rng.normal(0, 2e-4, 6),
                   base=seam.base + rng.normal(0, 2e-4, (6, 3)), platform=seam.platform + rng.normal(0, 2e-4, (6, 3)))
    written = DELTA.with_seam(seam)
    q = rng.uniform(0.1, 0.3, (20, 3))
    R0, t0, ok0 = replace(DELTA, name="x").tool_at(q)        # a start near both
    from gcal.model import kinematics
    from gcal.model.delta import leg_readings
    R1, t1, ok1 = kinematics.direct_kinematics(leg_readings(q), seam, R0, t0)
    R2, t2, ok2 = written.tool_at(q)
    assert ok1.all() and ok2.all()
    np.testing.assert_allclose(t2, t1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R2, R1, rtol=0, atol=1e-11)
