"""gcal import klipper and gcal export --format klipper, end to end: files, numbers, refusals."""
import csv
import re

import numpy as np
import pytest

from gcal.cli import main
from gcal.io.delta_files import delta_toml, read_delta_robot
from gcal.model.delta import from_klipper
from tests.conftest import ROOT
from tests.klipper_printer import SAVED, STABLE, STEP
from tests.tolerances import ROUNDING

EXAMPLES = ROOT / "examples" / "klipper"


def _import(tmp_path, cfg=EXAMPLES / "printer_analyzed.cfg", *extra):
    robot, campaign = tmp_path / "printer.toml", tmp_path / "probes.csv"
    code = main(["import", "klipper", str(cfg), "--robot-out", str(robot), "--out", str(campaign), *extra])
    return code, robot, campaign


def _block_values(text):
    values, section = {}, None
    for line in text.splitlines():
        if line.startswith("["):
            section = line.strip("[]")
        elif ":" in line and not line.startswith("#"):
            key, value = line.split(":")
            values[(section, key)] = float(value)
    return values


def test_import_then_export_gives_back_the_saved_values(tmp_path, capsys):
    code, robot, _ = _import(tmp_path)
    assert code == 0
    out = tmp_path / "klipper.cfg"
    assert main(["export", str(robot), "--format", "klipper", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "bed-height error 0.00 µm max, 0.00 µm RMS" in printed
    v = _block_values(out.read_text())
    assert v[("printer", "delta_radius")] == SAVED.radius
    for i, t in enumerate("abc"):
        assert v[(f"stepper_{t}", "angle")] == SAVED.angles[i]
        assert v[(f"stepper_{t}", "arm_length")] == SAVED.arms[i]
        assert v[(f"stepper_{t}", "position_endstop")] == SAVED.endstops[i]


def test_the_campaign_holds_the_readings_in_metres(tmp_path):
    code, robot, campaign = _import(tmp_path)
    rows = list(csv.DictReader(campaign.open()))
    assert [r["config"] for r in rows] == [f"height{i}" for i in range(7)] + [f"distance{i}" for i in range(12)]
    q = np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows[:7]])
    assert np.array_equal(q, STABLE * (STEP * 1e-3))
    assert all(float(r["probe_z"]) == 0.0 and r["distance"] == "" for r in rows[:7])
    assert all(float(r["distance"]) == pytest.approx(0.065, abs=1e-15) and r["distance_q3"] for r in rows[7:])


def test_tool_positions_from_the_imported_readings_are_klippers(tmp_path):
    """The robot file's six closures hold, untilted, at Klipper's nozzle positions for the imported readings."""
    _import(tmp_path)
    robot = read_delta_robot(tmp_path / "printer.toml")
    rows = list(csv.DictReader((tmp_path / "probes.csv").open()))
    q = np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows[:7]])
    nozzle = SAVED.position(STABLE) * 1e-3
    r = robot.closure(q, np.broadcast_to(np.eye(3), (7, 3, 3)), nozzle)
    assert np.max(np.abs(r)) <= 1e-12          # 1e-9 mm
    q_back, rot = robot.readings_at(nozzle)
    assert np.max(np.abs(q_back - q)) <= 1e-12 and np.max(np.abs(rot - np.eye(3))) <= 1e-12


def test_the_robot_file_reads_back_what_the_import_built(tmp_path):
    _import(tmp_path)
    robot = read_delta_robot(tmp_path / "printer.toml")
    built = from_klipper(SAVED, "printer_analyzed", 0.08)
    for field in ("rail_points", "rail_directions", "offsets", "strokes", "carriage_joints", "effector_joints",
                  "rod_lengths", "bed_point", "bed_normal", "probe_offset", "step_distances"):
        # the file's numbers read back exactly; the two sides compute them by other roundings (numpy builds)
        np.testing.assert_allclose(getattr(robot, field), getattr(built, field), rtol=ROUNDING, atol=ROUNDING,
                                   err_msg=field)
    shipped = read_delta_robot(ROOT / "robots" / "delta_printer.toml")      # the import of examples/klipper/printer.cfg
    assert shipped.name == "delta_printer"
    for field in ("rail_points", "carriage_joints", "effector_joints", "rod_lengths", "strokes", "step_distances"):
        np.testing.assert_allclose(getattr(shipped, field), getattr(built, field), rtol=ROUNDING, atol=ROUNDING,
                                   err_msg=field)


def test_a_conflict_is_a_warning_and_the_main_value_wins(tmp_path, capsys):
    cfg = tmp_path / "printer.cfg"
    cfg.write_text((EXAMPLES / "printer.cfg").read_text().replace("#delta_radius: 174.75", "delta_radius: 174.7"))
    code, robot, _ = _import(tmp_path, cfg)
    err = capsys.readouterr().err
    assert code == 0 and err.count("gcal: warning:") == 1 and "delta_radius" in err and "line 46" in err
    assert "delta_radius 174.700000 mm" in robot.read_text()


def test_export_of_a_tilting_effector_states_the_bed_error(tmp_path, capsys):
    robot = from_klipper(SAVED, "tilted", 0.08)
    lengths = robot.rod_lengths.copy()
    lengths[0, 0] += 0.3e-3
    path = tmp_path / "tilted.toml"
    path.write_text(delta_toml(type(robot)(**{**robot.__dict__, "rod_lengths": lengths})))
    out = tmp_path / "tilted.cfg"
    assert main(["export", str(path), "--format", "klipper", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    m = re.search(r"bed-height error ([\d.]+) µm max, ([\d.]+) µm RMS", printed)
    assert m and 1.0 < float(m.group(1)) < 100.0 and 0 < float(m.group(2)) <= float(m.group(1))
    assert f"bed-height error of {m.group(1)} um at most" in out.read_text()


@pytest.mark.parametrize("args,words", [
    (["--format", "klipper", "--units", "m"], ["--units", "mm"]),
    (["--format", "linuxcnc"], ["--format klipper only"]),
], ids=["units-m", "delta-to-linuxcnc"])
def test_export_refusals(tmp_path, capsys, args, words):
    out = tmp_path / "x.out"
    code = main(["export", str(ROOT / "robots" / "delta_printer.toml"), *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and all(w in err for w in words) and not out.exists()


def test_export_klipper_refuses_a_hexapod(tmp_path, capsys):
    code = main(["export", str(ROOT / "robots" / "eight_legs.toml"), "--format", "klipper", "--out",
                 str(tmp_path / "x.cfg")])
    assert code == 2 and "delta robot file" in capsys.readouterr().err


ROBOT_TEXT = (ROOT / "robots" / "delta_printer.toml").read_text()


@pytest.mark.parametrize("old,new,words", [
    ('architecture = "delta"\n', "", ["architecture"]),
    ("print_radius = 0.08", "print_radius = -1", ["print_radius"]),
    ("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 2.0]", ["[bed] normal", "unit"]),
    ("normal = [0.0, 0.0, 1.0]", "normal = [1.0, 0.0, 0.0]", ["[bed] normal", "within 45° of +z"]),
    ("rail_direction = [0.0, 0.0, -1.0]", "rail_direction = [0.0, 0.0]", ["[[carriage]] 1 rail_direction"]),
    ("rail_direction = [0.0, 0.0, -1.0]", "rail_direction = [0.0, 0.0, 1.0]",
     ["[[carriage]] 1 'rail_direction' is more than 60° from the downward vertical"]),
    ("length = 0.333000032}", "length = 0.0}", ["rod 1 length", "positive"]),
    ("stroke = [0.0,", "stroke = [1.0,", ["stroke", "min < max"]),
    ("[probe]\noffset", "[probe]\nofset", ["[probe]", "missing key 'offset'"]),
], ids=["no-architecture", "radius", "normal", "normal-sideways", "direction", "upwards", "rod", "stroke", "probe-key"])
def test_malformed_delta_robot_files(tmp_path, capsys, old, new, words):
    assert old in ROBOT_TEXT
    path = tmp_path / "r.toml"
    path.write_text(ROBOT_TEXT.replace(old, new, 1))
    code = main(["export", str(path), "--format", "klipper", "--out", str(tmp_path / "x.cfg")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1, err
    assert all(w in err for w in words), err
    assert not (tmp_path / "x.cfg").exists()


def test_outputs_are_all_or_nothing(tmp_path, capsys):
    (tmp_path / "adir").mkdir()
    code = main(["import", "klipper", str(EXAMPLES / "printer.cfg"), "--robot-out", str(tmp_path / "r.toml"),
                 "--out", str(tmp_path / "adir")])
    assert code == 2 and "--out" in capsys.readouterr().err
    assert not (tmp_path / "r.toml").exists()


def test_the_probe_offset_comes_from_the_probe_section(tmp_path):
    cfg = tmp_path / "printer.cfg"
    cfg.write_text((EXAMPLES / "printer.cfg").read_text().replace(
        "[delta_calibrate]\n", "[probe]\npin: ^PH6\nx_offset: 25\ny_offset: -3.5\nz_offset: 1.2\n\n[delta_calibrate]\n", 1))
    code, robot, _ = _import(tmp_path, cfg)
    assert code == 0
    assert np.array_equal(read_delta_robot(robot).probe_offset, [0.025, -0.0035, 0.0])
