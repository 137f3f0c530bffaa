"""printer.cfg read as Klipper reads it: comments, duplicates, includes, the SAVE_CONFIG block and its conflicts."""
import numpy as np
import pytest

from gcal.errors import GcalInputError
from gcal.io.klipper import read_klipper_printer
from gcal.io.klipper_config import AUTOSAVE_HEADER, read_printer_config
from tests.conftest import ROOT

EXAMPLE = ROOT / "examples" / "klipper" / "printer.cfg"


def _write(tmp_path, text, name="printer.cfg"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_example_reads_as_klippers_test_printer():
    from tests.klipper_printer import SAVED, STABLE
    p = read_klipper_printer(EXAMPLE)
    assert p.kinematics == "delta" and p.delta == SAVED
    assert np.array_equal(p.probe.height_stable, STABLE) and p.print_radius == 80.0 and p.calibrate_radius == 50.0
    assert p.warnings == ()


def test_syntax_comments_case_and_continuations(tmp_path):
    text = ("[printer]\nKinematics = delta  ; the kind\ndelta_radius: 100 # mm\n"
            "[stepper_a]\nmacro: first\n  second\n;comment: 1\n#x: 2\n")
    c = read_printer_config(_write(tmp_path, text))
    assert c.get("printer", "kinematics").value == "delta"
    assert c.get("printer", "delta_radius").value == "100"
    assert c.get("stepper_a", "macro").value == "first\nsecond"
    assert not c.has("stepper_a", "x") and not c.has("stepper_a", ";comment")
    assert c.get("printer", "delta_radius").line == 3


def test_a_later_value_wins_and_sections_merge(tmp_path):
    c = read_printer_config(_write(tmp_path, "[printer]\na: 1\nb: 2\n[other]\n[printer]\na: 3\n"))
    assert c.get("printer", "a").value == "3" and c.get("printer", "b").value == "2"


def test_the_main_part_wins_over_the_saved_block_with_a_warning(tmp_path):
    text = "[printer]\ndelta_radius: 170\n" + AUTOSAVE_HEADER + "#*# [printer]\n#*# delta_radius = 174.75\n" \
           "#*# print_radius = 60\n"
    c = read_printer_config(_write(tmp_path, text))
    assert c.get("printer", "delta_radius").value == "170"
    assert c.get("printer", "print_radius").value == "60" and c.get("printer", "print_radius").saved
    assert len(c.warnings) == 1 and "delta_radius" in c.warnings[0] and "'170'" in c.warnings[0]


def test_includes_in_place_sorted_and_relative(tmp_path):
    (tmp_path / "parts").mkdir()
    _write(tmp_path, "[printer]\na: from-b\n", "parts/b.cfg")
    _write(tmp_path, "[printer]\na: from-a\nc: 1\n", "parts/a.cfg")
    main = _write(tmp_path, "[printer]\na: main\n[include parts/*.cfg]\n[printer]\nd: 4\n")
    c = read_printer_config(main)
    assert c.get("printer", "a").value == "from-b" and c.get("printer", "c").value == "1"
    assert c.get("printer", "d").value == "4" and c.get("printer", "a").file.endswith("b.cfg")
    empty = _write(tmp_path, "[include nothing/*.cfg]\n[printer]\na: 1\n", "glob.cfg")
    assert read_printer_config(empty).get("printer", "a").value == "1"    # an empty pattern is no error


def test_an_included_value_also_beats_the_saved_block(tmp_path):
    _write(tmp_path, "[printer]\ndelta_radius: 171\n", "geometry.cfg")
    c = read_printer_config(_write(tmp_path, "[include geometry.cfg]\n" + AUTOSAVE_HEADER
                                   + "#*# [printer]\n#*# delta_radius = 174\n"))
    assert c.get("printer", "delta_radius").value == "171" and c.warnings


def test_saved_heights_stop_at_the_first_gap_with_a_warning(tmp_path):
    text = EXAMPLE.read_text().replace("#*# height3 = 0.0\n", "")
    p = read_klipper_printer(_write(tmp_path, text))
    assert len(p.probe.heights) == 3
    assert any("height4" in w and "height3" in w for w in p.warnings)


def test_defaults_of_angles_endstops_and_arms(tmp_path):
    text = ("[printer]\nkinematics: delta\ndelta_radius: 150\n[stepper_a]\nposition_endstop: 300\narm_length: 300\n"
            "rotation_distance: 40\nmicrosteps: 16\ngear_ratio: 2:1, 3:4\n[stepper_b]\nrotation_distance: 40\n"
            "microsteps: 16\nfull_steps_per_rotation: 400\n[stepper_c]\nangle: 91\nrotation_distance: 40\n"
            "microsteps: 32\n")
    p = read_klipper_printer(_write(tmp_path, text))
    d = p.delta
    assert d.angles == (210.0, 330.0, 91.0) and d.arms == (300.0,) * 3 and d.endstops == (300.0,) * 3
    assert d.step_distances == pytest.approx((40 / (200 * 16 * 1.5), 40 / (400 * 16), 40 / (200 * 32)), rel=1e-15)
    assert p.print_radius == 150.0 and p.calibrate_radius is None and len(p.probe.heights) == 0


def test_rotary_delta_keys(tmp_path):
    text = ("[printer]\nkinematics: rotary_delta\nshoulder_radius: 33.9\nshoulder_height: 412.7\n"
            "[stepper_a]\ngear_ratio: 107:20, 20:16\nmicrosteps: 16\nposition_endstop: 252\n"
            "upper_arm_length: 170.0\nlower_arm_length: 320.0\n[stepper_b]\ngear_ratio: 107:20, 20:16\n"
            "microsteps: 16\n[stepper_c]\ngear_ratio: 107:20, 20:16\nmicrosteps: 16\nlower_arm_length: 321\n")
    p = read_klipper_printer(_write(tmp_path, text))
    r = p.rotary
    assert p.delta is None and r.angles == (30.0, 150.0, 270.0) and r.lower_arms == (320.0, 320.0, 321.0)
    assert r.step_angles[0] == pytest.approx(2 * np.pi / (200 * 16 * 107 / 20 * 20 / 16), rel=1e-15)


def test_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(GcalInputError, match="no such file"):
        read_printer_config(tmp_path / "absent.cfg")
