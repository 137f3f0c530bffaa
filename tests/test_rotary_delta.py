"""The rotary delta on the seam (six rss rods, two per crank): its closures' Jacobian, the effector's tilt,
Klipper's kinematics re-derived independently, gcal import klipper of a rotary delta, and its robot file."""
import math
from dataclasses import replace

import numpy as np
import pytest

from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.io.rotary_delta_files import read_rotary_delta_robot, rotary_delta_from_dict, rotary_delta_toml
from tests.conftest import ROOT
from tests.delta_checks import assert_closure_jacobian_matches_central_differences

DELTA = read_rotary_delta_robot(ROOT / "robots" / "rotary_delta.toml")
CONFIG = ROOT / "examples" / "klipper" / "rotary_printer.cfg"
EPS = np.finfo(float).eps


def _tools(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), rng.uniform(0.0, 0.1, n)])


def _tilted(delta=0.3e-3):
    lengths = DELTA.rod_lengths.copy()
    lengths[0, 0] += delta
    return replace(DELTA, rod_lengths=lengths)


def test_closure_jacobian_by_the_readings_and_the_rotation_matches_central_differences():
    assert_closure_jacobian_matches_central_differences(_tilted(), _tools(6, 5))


def test_exact_parallelograms_never_tilt_and_unequal_rods_do():
    tool = _tools(30, 6)
    _, R = DELTA.readings_at(tool)
    assert np.max(np.abs(R - np.eye(3))) <= 1e-12
    q, R = _tilted().readings_at(tool)
    assert np.max(np.abs(_tilted().closure(q, R, tool))) <= 1e-13
    assert 1e-3 < np.max(np.abs(R - np.eye(3))) < 1e-2       # about 0.3 mm over the 50 mm between the rods


@pytest.mark.parametrize("rod_difference", [0.0, 0.3e-3])
def test_the_direct_kinematics_through_the_seam_recovers_the_tool_and_the_tilt(rod_difference):
    delta = _tilted(rod_difference)
    tool = _tools(10, 7)
    q, R = delta.readings_at(tool)
    R_dk, t_dk, converged = delta.tool_at(q)
    assert converged.all()
    assert np.max(np.abs(t_dk - tool)) <= 1e-11          # Newton's 1e-13 m closure over the pose Jacobian
    assert np.max(np.abs(R_dk - R)) <= 1e-10


def test_out_of_reach_is_nan_in_the_closed_form_reading():
    robot = DELTA.robot()
    far = np.array([[[0.0, 0.0, -2.0]] * 6])
    assert np.all(np.isnan(robot.leg_type.stroke(robot.base, robot.leg_parameters, far)))


def _klipper_tool(stable, sr, sh, angles, ua, la, endstops, step):
    """Klipper's rotary delta written out again, scalar by scalar: the endstop angle from the quadratic in the
    elbow's coordinates (the larger root, elbow out), the elbows, and the three-sphere trilateration below."""
    def angle_at(x, y, z, a, u, lo):
        c, s = math.cos(math.radians(a)), math.sin(math.radians(a))
        dx, dy, across = x * c + y * s - sr, z - sh, y * c - x * s
        lo2 = lo * lo - across * across
        c1 = 0.5 * (dx * dx + dy * dy + u * u - lo2) / dy          # elbow_y = c1 − c2·elbow_x
        c2 = dx / dy
        k = c2 * c2 + 1.0
        ex = (c1 * c2 + math.sqrt(k * u * u - c1 * c1)) / k
        return math.atan2(c1 - c2 * ex, ex)
    elbows = []
    for i in range(3):
        theta = angle_at(0.0, 0.0, endstops[i], angles[i], ua[i], la[i]) - stable[i] * step[i]
        r = sr + ua[i] * math.cos(theta)
        a = math.radians(angles[i])
        elbows.append(np.array([r * math.cos(a), r * math.sin(a), sh + ua[i] * math.sin(theta)]))
    p1, p2, p3 = elbows
    ex = (p2 - p1) / np.linalg.norm(p2 - p1)
    i = ex @ (p3 - p1)
    ey = (p3 - p1 - i * ex) / np.linalg.norm(p3 - p1 - i * ex)
    ez = np.cross(ex, ey)
    d, j = np.linalg.norm(p2 - p1), ey @ (p3 - p1)
    x = (la[0] ** 2 - la[1] ** 2 + d * d) / (2 * d)
    y = (la[0] ** 2 - la[2] ** 2 - x * x + (x - i) ** 2 + j * j) / (2 * j)
    return p1 + x * ex + y * ey - math.sqrt(la[0] ** 2 - x * x - y * y) * ez


def test_imported_tool_positions_equal_klippers_formulas_to_1e_9_mm(tmp_path, capsys):
    robot_file, campaign = tmp_path / "r.toml", tmp_path / "c.csv"
    assert main(["import", "klipper", str(CONFIG), "--robot-out", str(robot_file), "--out", str(campaign)]) == 0
    capsys.readouterr()
    delta = read_rotary_delta_robot(robot_file)
    step = 2 * math.pi / (200 * 16 * (107 / 16) * (60 / 16))          # the config's gearing, rad per step
    np.testing.assert_allclose(delta.step_angles, step, rtol=4 * EPS)
    rng = np.random.default_rng(9)
    stable = rng.uniform(18_000, 24_000, (25, 3))
    q = -stable * delta.step_angles                                   # the campaign's readings
    _, tool, converged = delta.tool_at(q)
    assert converged.all()
    klipper = np.array([_klipper_tool(s, 33.9, 412.9, (30.0, 150.0, 270.0), (170.0,) * 3, (320.0,) * 3,
                                      (252.0,) * 3, (step,) * 3) for s in stable])
    assert np.max(np.abs(tool * 1e3 - klipper)) <= 1e-9
    rows = campaign.read_text().splitlines()
    assert rows[0].startswith("config,q1,q2,q3,probe_z") and len(rows) == 8
    saved = np.array([[float(v) for v in r.split(",")[1:4]] for r in rows[1:]])
    _, at_saved, ok = delta.tool_at(saved)
    assert ok.all() and np.max(np.abs(at_saved[:, 2])) <= 2e-6       # the saved points: the bed, to 0.001 step


def test_the_shipped_robot_file_is_the_import_of_the_example_config(tmp_path, capsys):
    out = tmp_path / "r.toml"
    assert main(["import", "klipper", str(CONFIG), "--robot-out", str(out), "--out", str(tmp_path / "c.csv"),
                 "--name", "rotary_delta"]) == 0
    capsys.readouterr()
    new = read_rotary_delta_robot(out)
    for field in ("shoulder_points", "axes", "offsets", "strokes", "crank_radii", "crank_joints", "effector_joints",
                  "rod_lengths", "step_angles"):
        np.testing.assert_allclose(getattr(new, field), getattr(DELTA, field), rtol=0, atol=64 * EPS)


def test_robot_file_round_trip_is_exact(tmp_path):
    delta = replace(_tilted(), bed_normal=np.array([0.01, 0.0, 1.0]) / math.hypot(0.01, 1.0))
    path = tmp_path / "r.toml"
    path.write_text(rotary_delta_toml(delta, "a comment"))
    back = read_rotary_delta_robot(path)
    for field in ("shoulder_points", "axes", "offsets", "strokes", "crank_radii", "crank_joints", "effector_joints",
                  "rod_lengths", "bed_point", "bed_normal", "probe_offset", "step_angles"):
        np.testing.assert_array_equal(getattr(back, field), getattr(delta, field))


def _file(**changes):
    import tomllib
    data = tomllib.loads((ROOT / "robots" / "rotary_delta.toml").read_text())
    for key, value in changes.items():
        if key.startswith("crank_"):
            data["crank"][1][key[len("crank_"):]] = value
        else:
            data[key] = value
    return data


@pytest.mark.parametrize("changes,words", [
    ({"architecture": "delta"}, ["'architecture' must be \"rotary_delta\""]),
    ({"crank_axis": [0.0, 0.0, 1.0]}, ["[[crank]] 2 'axis'", "vertical"]),
    ({"crank_axis": [1.0, 1.0, 0.0]}, ["[[crank]] 2 axis", "unit vector"]),
    ({"crank_radius": -0.1}, ["[[crank]] 2 radius", "positive"]),
    ({"crank_stroke": [1.0, 0.5]}, ["[[crank]] 2 stroke", "min < max"]),
    ({"crank_rods": []}, ["[[crank]] 2 rods", "two rods"]),
    ({"crank_spin": 1}, ["[[crank]] 2", "unknown key 'spin'"]),
    ({"print_radius": -1}, ["'print_radius'"]),
], ids=["architecture", "vertical-axis", "axis-not-unit", "radius", "stroke", "rods", "unknown-key", "print-radius"])
def test_a_bad_robot_file_is_one_line_naming_the_key(changes, words):
    with pytest.raises(GcalInputError) as err:
        rotary_delta_from_dict(_file(**changes), "r.toml")
    for w in words:
        assert w in str(err.value), (w, str(err.value))
    assert "\n" not in str(err.value)
