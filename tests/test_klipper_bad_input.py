"""gcal import klipper on malformed configurations: one line naming file, line, section and key; exit 2; nothing written."""
import pytest

from gcal.cli import main
from gcal.io.klipper_config import AUTOSAVE_HEADER
from tests.conftest import ROOT

GOOD = (ROOT / "examples" / "klipper" / "printer.cfg").read_text()
ANALYZED = (ROOT / "examples" / "klipper" / "printer_analyzed.cfg").read_text()
LINEAR = ("[printer]\nkinematics: delta\ndelta_radius: 150\n[stepper_a]\nposition_endstop: 300\narm_length: 300\n"
          "rotation_distance: 40\nmicrosteps: 16\n[stepper_b]\nrotation_distance: 40\nmicrosteps: 16\n"
          "[stepper_c]\nrotation_distance: 40\nmicrosteps: 16\n")
ROTARY = ("[printer]\nkinematics: rotary_delta\nshoulder_radius: 33.9\nshoulder_height: 412.7\n"
          "[stepper_a]\ngear_ratio: 107:20\nmicrosteps: 16\nposition_endstop: 252\nupper_arm_length: 170\n"
          "lower_arm_length: 320\n[stepper_b]\ngear_ratio: 107:20\nmicrosteps: 16\n[stepper_c]\n"
          "gear_ratio: 107:20\nmicrosteps: 16\n")


def _sub(old, new, text=GOOD):
    assert old in text, old
    return text.replace(old, new, 1)


def _drop_saved(key, text=GOOD):
    return "\n".join(line for line in text.split("\n") if not line.startswith(f"#*# {key} ")) + "\n"


# (id, configuration text, words the error line must hold)
CASES = [
    ("no-printer-section", _sub("[printer]\n", "[printer_x]\n", LINEAR), ["printer.cfg", "no [printer] section"]),
    ("no-kinematics", _sub("kinematics: delta\n", ""), ["[printer] kinematics", "missing"]),
    ("cartesian", _sub("kinematics: delta", "kinematics: cartesian"), ["line 7", "[printer] kinematics", "cartesian"]),
    ("corexy", _sub("kinematics: delta", "kinematics: corexy"), ["[printer] kinematics", "not a delta"]),
    ("deltesian", _sub("kinematics: delta", "kinematics: deltesian"), ["[printer] kinematics", "deltesian"]),
    ("no-delta-radius", _drop_saved("delta_radius"), ["[printer] delta_radius", "missing"]),
    ("radius-text", _sub("#delta_radius: 174.75", "delta_radius: abc"), ["line 10", "[printer] delta_radius", "number"]),
    ("radius-negative", _sub("#delta_radius: 174.75", "delta_radius: -5"), ["[printer] delta_radius", "above 0"]),
    ("radius-nan", _sub("#delta_radius: 174.75", "delta_radius: nan"), ["[printer] delta_radius", "number"]),
    ("radius-huge", _sub("#delta_radius: 174.75", "delta_radius: 1e9"), ["[printer] delta_radius", "at most"]),
    ("no-arm-length", _drop_saved("arm_length"), ["[stepper_a] arm_length", "missing"]),
    ("arm-too-short", _sub("[stepper_b]\n", "[stepper_b]\narm_length: 100\n"), ["[stepper_b] arm_length", "above delta_radius"]),
    ("arm-text", _sub("#arm_length: 333.0", "arm_length: 3x3"), ["line 21", "[stepper_a] arm_length", "number"]),
    ("no-endstop", _drop_saved("position_endstop"), ["[stepper_a] position_endstop", "missing"]),
    ("endstop-empty", _sub("#position_endstop: 297.05", "position_endstop:"), ["[stepper_a] position_endstop", "number"]),
    ("angle-text", _sub("[stepper_c]\n", "[stepper_c]\nangle: ninety\n"), ["[stepper_c] angle", "number"]),
    ("no-rotation-distance", _sub("microsteps: 16\nrotation_distance: 0.32\n\n[stepper_c]", "microsteps: 16\n\n[stepper_c]"),
     ["[stepper_b] rotation_distance", "missing"]),
    ("rotation-distance-zero", _sub("rotation_distance: 0.32", "rotation_distance: 0"), ["[stepper_a] rotation_distance", "above 0"]),
    ("no-microsteps", _sub("microsteps: 16\n", ""), ["[stepper_a] microsteps", "missing"]),
    ("microsteps-fraction", _sub("microsteps: 16", "microsteps: 16.5"), ["[stepper_a] microsteps", "integer"]),
    ("microsteps-zero", _sub("microsteps: 16", "microsteps: 0"), ["[stepper_a] microsteps", "at least 1"]),
    ("full-steps-not-4n", _sub("[stepper_b]\n", "[stepper_b]\nfull_steps_per_rotation: 201\n"),
     ["[stepper_b] full_steps_per_rotation", "multiple of 4"]),
    ("gear-ratio-one-number", _sub("[stepper_c]\n", "[stepper_c]\ngear_ratio: 3\n"), ["[stepper_c] gear_ratio", "a:b"]),
    ("gear-ratio-zero", _sub("[stepper_c]\n", "[stepper_c]\ngear_ratio: 80:0\n"), ["[stepper_c] gear_ratio", "positive"]),
    ("no-stepper-c", _sub("[stepper_c]\n", "[stepper_z]\n", LINEAR), ["no [stepper_c] section"]),
    ("height-pos-missing", _drop_saved("height3_pos"), ["[delta_calibrate] height3_pos", "missing"]),
    ("height-pos-two-values", _sub("height2_pos = 2869315.999,3303154.999,2869315.999", "height2_pos = 2869315.999,3303154.999"),
     ["line 69", "[delta_calibrate] height2_pos", "three step counts"]),
    ("height-pos-text", _sub("height2_pos = 2869315.999,3303154.999,2869315.999", "height2_pos = 1,2,x"),
     ["[delta_calibrate] height2_pos", "three step counts"]),
    ("height-pos-semicolons", _sub("height2_pos = 2869315.999,3303154.999,2869315.999", "height2_pos = 1;2;3"),
     ["[delta_calibrate] height2_pos"]),
    ("height-pos-huge", _sub("height2_pos = 2869315.999,", "height2_pos = 1e15,"), ["[delta_calibrate] height2_pos", "beyond"]),
    ("height-text", _sub("height1 = 0.0", "height1 = zero"), ["[delta_calibrate] height1", "number"]),
    ("height-unreachable", _sub("height2_pos = 2869315.999,3303154.999,2869315.999", "height2_pos = 0,0,9000000"),
     ["printer.cfg", "[delta_calibrate] saved height positions", "cannot meet"]),
    ("distance-unreachable", _sub("distance3_pos1 = ", "distance3_pos1 = 0,0,9000000#", ANALYZED),
     ["[delta_calibrate] saved distance positions", "cannot meet"]),
    ("towers-on-one-line", _sub("[stepper_a]\n", "[stepper_a]\nangle: 270\n", LINEAR.replace("[stepper_b]\n",
                                                                                             "[stepper_b]\nangle: 90\n")),
     ["angle", "on one line"]),
    ("distance-without-pos", GOOD + "#*# distance0 = 65.0\n", ["[delta_calibrate] distance0_pos1", "missing"]),
    ("distance-negative", _sub("distance0 = 65.0", "distance0 = -3", ANALYZED), ["[delta_calibrate] distance0", "positive"]),
    ("distance-pos2-bad", _sub("distance4_pos2 = ", "distance4_pos2 = 1,", ANALYZED), ["[delta_calibrate] distance4_pos2"]),
    ("manual-height-without-pos", GOOD + "#*# manual_height0 = 0.1\n", ["[delta_calibrate] manual_height0_pos", "missing"]),
    ("autosave-edited", GOOD + "delta_radius: 1\n", ["SAVE_CONFIG", "not a '#*# ' line"]),
    ("autosave-twice", GOOD + AUTOSAVE_HEADER.lstrip("\n") + "#*# [printer]\n", ["SAVE_CONFIG block is corrupted"]),
    ("stray-saved-line", "[printer]\nkinematics: delta\n#*# [printer]\n", ["line 3", "SAVE_CONFIG"]),
    ("option-before-section", "kinematics: delta\n" + GOOD, ["line 1", "before any [section]"]),
    ("indented-first-line", "[printer]\n  kinematics: delta\n", ["line 2", "indented"]),
    ("garbage-line", _sub("[delta_calibrate]\n", "[delta_calibrate]\nthis is not an option\n"), ["line 40", "expected [section]"]),
    ("missing-include", _sub("[delta_calibrate]\n", "[include missing.cfg]\n[delta_calibrate]\n"), ["[include missing.cfg]", "no such file"]),
    ("self-include", _sub("[delta_calibrate]\n", "[include printer.cfg]\n[delta_calibrate]\n"), ["includes itself"]),
    ("print-radius-zero", _sub("print_radius: 80", "print_radius: 0"), ["[printer] print_radius", "above 0"]),
    ("minimum-z-too-high", _sub("print_radius: 80", "print_radius: 80\nminimum_z_position: 400"),
     ["[printer] minimum_z_position", "at most"]),
    ("calibrate-without-radius", _sub("radius: 50\n", ""), ["[delta_calibrate] radius", "missing"]),
    ("rotary-with-rotation-distance", _sub("[stepper_b]\n", "[stepper_b]\nrotation_distance: 40\n", ROTARY),
     ["[stepper_b] rotation_distance", "gear_ratio"]),
    ("rotary-without-shoulder", _sub("shoulder_radius: 33.9\n", "", ROTARY), ["[printer] shoulder_radius", "missing"]),
    ("rotary-without-gear-ratio", _sub("[stepper_b]\ngear_ratio: 107:20\n", "[stepper_b]\n", ROTARY),
     ["[stepper_b] gear_ratio", "missing"]),
    ("rotary-without-shoulder-height", _sub("shoulder_height: 412.7\n", "", ROTARY),
     ["[printer] shoulder_height", "missing"]),
    ("rotary-shoulder-height-negative", _sub("shoulder_height: 412.7", "shoulder_height: -4", ROTARY),
     ["line 4", "[printer] shoulder_height", "above 0"]),
    ("rotary-shoulder-radius-text", _sub("shoulder_radius: 33.9", "shoulder_radius: wide", ROTARY),
     ["line 3", "[printer] shoulder_radius", "number"]),
    ("rotary-without-upper-arm", _sub("upper_arm_length: 170\n", "", ROTARY), ["[stepper_a] upper_arm_length", "missing"]),
    ("rotary-without-lower-arm", _sub("lower_arm_length: 320\n", "", ROTARY), ["[stepper_a] lower_arm_length", "missing"]),
    ("rotary-lower-arm-zero", _sub("lower_arm_length: 320", "lower_arm_length: 0", ROTARY),
     ["[stepper_a] lower_arm_length", "above 0"]),
    ("rotary-upper-arm-text", _sub("[stepper_b]\n", "[stepper_b]\nupper_arm_length: 1 7 0\n", ROTARY),
     ["[stepper_b] upper_arm_length", "number"]),
    ("rotary-angle-text", _sub("[stepper_c]\n", "[stepper_c]\nangle: south\n", ROTARY), ["[stepper_c] angle", "number"]),
    ("rotary-without-endstop", _sub("position_endstop: 252\n", "", ROTARY), ["[stepper_a] position_endstop", "missing"]),
    ("rotary-endstop-out-of-reach", _sub("position_endstop: 252", "position_endstop: 900", ROTARY),
     ["position_endstop", "cannot put the nozzle"]),
    ("rotary-without-microsteps", _sub("[stepper_c]\ngear_ratio: 107:20\nmicrosteps: 16\n", "[stepper_c]\ngear_ratio: 107:20\n",
                                       ROTARY), ["[stepper_c] microsteps", "missing"]),
    ("rotary-gear-ratio-malformed", _sub("[stepper_a]\ngear_ratio: 107:20", "[stepper_a]\ngear_ratio: 107-20", ROTARY),
     ["[stepper_a] gear_ratio"]),
    ("rotary-full-steps-not-multiple-of-4", _sub("[stepper_b]\n", "[stepper_b]\nfull_steps_per_rotation: 201\n", ROTARY),
     ["[stepper_b] full_steps_per_rotation", "multiple of 4"]),
    ("rotary-print-radius-out-of-reach", _sub("shoulder_height: 412.7\n", "shoulder_height: 412.7\nprint_radius: 5000\n",
                                              ROTARY), ["print_radius"]),
]


@pytest.mark.parametrize("text,words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_malformed_configuration(tmp_path, capsys, text, words):
    cfg = tmp_path / "printer.cfg"
    cfg.write_text(text)
    code = main(["import", "klipper", str(cfg), "--robot-out", str(tmp_path / "r.toml"),
                 "--out", str(tmp_path / "c.csv")])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if not line.startswith("gcal: warning:")]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("gcal: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["printer.cfg"]


def test_there_are_at_least_30_cases():
    assert len(CASES) >= 30 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("data,words", [(b"[printer]\nkinematics: delta\n\xff\xfe\n", ["line 3", "UTF-8"]),
                                        (None, ["no such file"])], ids=["not-utf8", "absent"])
def test_unreadable_files(tmp_path, capsys, data, words):
    cfg = tmp_path / "printer.cfg"
    if data is not None:
        cfg.write_bytes(data)
    code = main(["import", "klipper", str(cfg), "--robot-out", str(tmp_path / "r.toml"), "--out", str(tmp_path / "c.csv")])
    err = capsys.readouterr().err
    assert code == 2 and all(w in err for w in words) and len(err.splitlines()) == 1
