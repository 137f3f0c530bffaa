"""``gcal export``: the exported numbers give back gcal's leg lengths, read by us and by LinuxCNC itself.

The pure-Python tests read the exported files the way a controller does (the
``setp`` lines, the INI values, the JSON keys) and evaluate genhexkins'
inverse kinematics, ``joint_N = ‖t + R·platform_N − base_N‖`` with
``R = Rz(C)·Ry(B)·Rx(A)``, written here from GTSAM's ``Rot3.Ypr``.

``test_real_genhexkins_homes_on_the_exported_values_and_makes_five_moves``
starts LinuxCNC's own motion stack headless (``linuxcnc`` with a Python
script as its display) on a configuration built from the exported file (its
HAL lines and every ``#ini`` value: home pose, home offsets, homes, limits),
homes all joints, commands five poses by MDI and reads back ``joint.N.pos-cmd`` (strut length) and
``joint.N.motor-pos-cmd`` (joint position less the home offset: the leg
reading). It fails in CI (``CI=true``) when LinuxCNC is missing and is
skipped elsewhere. ``rtapi_app`` refuses to run as root, so as root the
configuration is run under the user ``gcalci`` (``.ci/run`` creates it).
"""
import json
import os
import pwd
import re
import shutil
import signal
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import gtsam
import numpy as np
import pytest

from gcal.estimation.calibration import calibrate
from gcal.cli import main
from gcal.io.controllers import abc_from_rotation, genhexkins_pose, rotation_from_abc
from gcal.estimation.graph import Problem
from gcal.model.kinematics import home_pose, leg_lengths, readings
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import identify_method
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import save_robot
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.tolerances import ROUNDING, rounding

TOL = 1e-9          # in the exported unit
HOME_TOL = 1e-4     # mm: genhexkins' iterative forward kinematics at homing (see the LinuxCNC test)
LINUXCNC_USER = "gcalci"


@lru_cache(maxsize=1)
def calibrated_robot():
    """The calibrated robot of a simulated 60-configuration position campaign on a perturbed Table 1 robot."""
    spec = MethodSpec("position")
    rng = np.random.default_rng(11)
    ident = identify_method(TABLE_1, spec)
    truth = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec, 60, rng, noise=Noise())
    result = calibrate(Problem(TABLE_1, campaign, spec.layout(), Noise()), method=spec.describe())
    assert result.converged
    return result.robot


def sample_poses():
    """``(X, Y, Z, A, B, C)`` in metres and degrees: the home pose and five moves from it, rotated ones among them."""
    R0, t0 = home_pose(calibrated_robot())
    x, y, z, a, b, c = genhexkins_pose(R0, t0, "m")
    moves = [(0, 0, 0, 0, 0, 0), (0.04, -0.03, 0.02, 0, 0, 0), (0, 0, 0, 8, 0, 0), (0, 0, 0, 0, -6, 12),
             (-0.05, 0.02, -0.03, 5, 7, -10), (0.03, 0.05, 0.04, -9, 4, 15)]
    return [(x + dx, y + dy, z + dz, a + da, b + db, c + dc) for dx, dy, dz, da, db, dc in moves]


def _gcal_pose(pose_m_deg):
    x, y, z, a, b, c = pose_m_deg
    return rotation_from_abc(a, b, c)[None], np.array([[x, y, z]])


def _export(tmp_path, fmt, units, robot=None):
    robot_file = tmp_path / "robot.toml"
    save_robot(robot or calibrated_robot(), robot_file)
    out = tmp_path / f"robot.{'hal' if fmt == 'linuxcnc' else 'json'}"
    assert main(["export", str(robot_file), "--format", fmt, "--units", units, "--out", str(out)]) == 0
    return out


def read_hal(text):
    """``(base (6, 3), platform (6, 3), home_offset (6,), limits (6, 2))`` from an exported HAL file."""
    base, platform = np.full((6, 3), np.nan), np.full((6, 3), np.nan)
    for kind, n, axis, value in re.findall(r"^setp genhexkins\.(base|platform)\.(\d)\.([xyz]) (\S+)$", text, re.M):
        (base if kind == "base" else platform)[int(n), "xyz".index(axis)] = float(value)
    ini = ini_values(text)
    home = np.array([float(ini[f"JOINT_{i}"]["HOME_OFFSET"]) for i in range(6)])
    limits = np.array([[float(ini[f"JOINT_{i}"][k]) for k in ("MIN_LIMIT", "MAX_LIMIT")] for i in range(6)])
    assert np.isfinite(base).all() and np.isfinite(platform).all()
    return base, platform, home, limits


def ini_values(text):
    """The ``#ini`` lines of an exported HAL file, as a controller's INI reader sees them: ``{section: {key: value}}``."""
    sections, current = {}, None
    for line in text.splitlines():
        if not line.startswith("#ini "):
            continue
        line = line.removeprefix("#ini ").strip()
        if line.startswith("["):
            current = sections.setdefault(line.strip("[]"), {})
        else:
            key, value = (s.strip() for s in line.split("=", 1))
            assert key not in current, f"{key} twice"
            current[key] = value
    return sections


def genhexkins_joints(base, platform, pose):
    """genhexkins' inverse kinematics, ``(6,)``: ``‖t + R·platform_N − base_N‖``, R from GTSAM's Ypr."""
    x, y, z, a, b, c = pose
    R = gtsam.Rot3.Ypr(*np.radians([c, b, a])).matrix()      # Rz(c)·Ry(b)·Rx(a)
    return np.linalg.norm(platform @ R.T + np.array([x, y, z]) - base, axis=1)


def test_rotation_convention_is_rz_ry_rx_in_degrees():
    rng = np.random.default_rng(3)
    for a, b, c in rng.uniform(-80, 80, size=(20, 3)):
        R = rotation_from_abc(a, b, c)
        np.testing.assert_allclose(R, gtsam.Rot3.Ypr(*np.radians([c, b, a])).matrix(), atol=ROUNDING)
        np.testing.assert_allclose(abc_from_rotation(R), (a, b, c), atol=1e-10)


@pytest.mark.parametrize("units, scale", [("mm", 1e3), ("m", 1.0)])
def test_linuxcnc_file_reproduces_leg_lengths_and_readings(tmp_path, units, scale):
    robot = calibrated_robot()
    base, platform, home, limits = read_hal(_export(tmp_path, "linuxcnc", units).read_text())
    np.testing.assert_allclose(limits, np.tile(np.array(robot.leg_length) * scale, (6, 1)), rtol=ROUNDING)
    for pose in sample_poses():
        R, t = _gcal_pose(pose)
        joints = genhexkins_joints(base, platform, (*(np.array(pose[:3]) * scale), *pose[3:]))
        np.testing.assert_allclose(joints, leg_lengths(R, t, robot)[0] * scale, rtol=0, atol=TOL)
        np.testing.assert_allclose(joints - home, readings(R, t, robot)[0] * scale, rtol=0, atol=TOL)


def test_json_file_reproduces_leg_lengths(tmp_path):
    robot = calibrated_robot()
    data = json.loads(_export(tmp_path, "json", "mm").read_text())
    assert data["format"] == "gcal-robot-export" and data["format_version"] == 1 and data["units"] == "mm"
    assert data["source"]["file"] == "robot.toml" and len(data["source"]["sha256"]) == 64
    assert {"base", "platform", "pose"} <= set(data["frames"])
    base = np.array([j["base"] for j in data["joints"]])
    platform = np.array([j["platform"] for j in data["joints"]])
    offsets = np.array(data["offsets"])
    assert data["n_joints"] == len(data["joints"]) == 6 and [j["leg"] for j in data["joints"]] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(data["leg_length"], np.array(robot.leg_length) * 1e3, rtol=ROUNDING)
    for pose in sample_poses():
        R, t = _gcal_pose(pose)
        lengths = np.linalg.norm(base - (platform @ R[0].T + t[0] * 1e3), axis=1)
        np.testing.assert_allclose(lengths, leg_lengths(R, t, robot)[0] * 1e3, rtol=0, atol=TOL)
        np.testing.assert_allclose(lengths - offsets, readings(R, t, robot)[0] * 1e3, rtol=0, atol=TOL)


def test_export_names_the_source_file_by_its_sha256(tmp_path):
    import hashlib
    text = _export(tmp_path, "linuxcnc", "mm").read_text()
    digest = hashlib.sha256((tmp_path / "robot.toml").read_bytes()).hexdigest()
    assert f"robot.toml (sha256 {digest})" in text


@pytest.mark.parametrize("argv, words", [
    (["export", "ROBOT", "--format", "fanuc", "--out", "OUT"], ["--format", "fanuc"]),
    (["export", "ROBOT", "--format", "json", "--units", "inch", "--out", "OUT"], ["--units", "inch"]),
    (["export", "ROBOT", "--format", "json"], ["--out"]),
    (["export", "MISSING", "--format", "json", "--out", "OUT"], ["no such file"]),
    (["export", "ROBOT", "--format", "json", "--out", "DIR"], ["--out", "is a directory"]),
    (["export", "ROBOT", "--format", "json", "--out", "ROBOT"], ["--out", "robot file being exported"]),
    (["export", "BAD", "--format", "linuxcnc", "--out", "OUT"], ["bad.toml", "base"]),
])
def test_bad_export_input_is_one_line_status_2_and_writes_nothing(tmp_path, capsys, argv, words):
    save_robot(TABLE_1, tmp_path / "robot.toml")
    (tmp_path / "bad.toml").write_text((tmp_path / "robot.toml").read_text().replace("base = [[0.0, 0.0, 0.0], ",
                                                                                    "base = ["))
    (tmp_path / "dir").mkdir()
    names = {"ROBOT": "robot.toml", "MISSING": "missing.toml", "OUT": "out.json", "DIR": "dir", "BAD": "bad.toml"}
    before = sorted(p.name for p in tmp_path.iterdir())
    robot_text = (tmp_path / "robot.toml").read_text()
    code = main([str(tmp_path / names[a]) if a in names else a for a in argv])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("gcal: error: "), err
    for w in words:
        assert w in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "robot.toml").read_text() == robot_text


@pytest.mark.parametrize("units, scale", [("mm", 1e3), ("m", 1.0)])
def test_linuxcnc_ini_values_home_inside_the_limits_at_the_exported_home_pose(tmp_path, units, scale):
    robot = calibrated_robot()
    text = _export(tmp_path, "linuxcnc", units).read_text()
    base, platform, home_offset, limits = read_hal(text)
    ini = ini_values(text)
    assert set(ini) == {"TRAJ"} | {f"JOINT_{i}" for i in range(6)}
    assert all(set(ini[f"JOINT_{i}"]) == {"HOME_OFFSET", "HOME", "MIN_LIMIT", "MAX_LIMIT"} for i in range(6))
    home = np.array([float(ini[f"JOINT_{i}"]["HOME"]) for i in range(6)])
    assert np.all((limits[:, 0] <= home) & (home <= limits[:, 1]))
    np.testing.assert_allclose(home_offset, robot.offsets * scale, rtol=ROUNDING)     # the switch: q = 0
    # [TRAJ] HOME is the pose whose strut lengths are the joints' HOME, by genhexkins' own inverse kinematics.
    pose = [float(v) for v in ini["TRAJ"]["HOME"].split()]
    np.testing.assert_allclose(genhexkins_joints(base, platform, pose), home, rtol=0, atol=TOL)
    R, t = home_pose(robot)
    np.testing.assert_allclose(pose[:3], t * scale, rtol=0, atol=TOL)
    np.testing.assert_allclose(rotation_from_abc(*pose[3:]), R, rtol=0, atol=ROUNDING)


def test_linuxcnc_comment_lines_never_read_as_values(tmp_path):
    """Only ``#ini`` lines hold INI values: no other comment line has the form ``KEY = …``."""
    text = _export(tmp_path, "linuxcnc", "mm").read_text()
    for line in text.splitlines():
        if line.startswith("#") and not line.startswith("#ini "):
            assert not re.search(r"\b[A-Z_]{2,}\s*=", line), line
    values = [line for line in text.splitlines() if re.search(r"\bHOME_OFFSET\s*=", line)]
    assert len(values) == 6 and all(line.startswith("#ini HOME_OFFSET = ") for line in values)


def test_a_robot_whose_home_pose_leaves_the_stroke_is_refused(tmp_path, capsys):
    from dataclasses import replace
    # A 1 µm stroke: at the home pose the mean strut is mid-stroke, but the calibrated struts differ by more.
    robot = replace(calibrated_robot(), leg_length=(0.95, 0.950001))
    robot_file = tmp_path / "short.toml"
    save_robot(robot, robot_file)
    out = tmp_path / "short.hal"
    code = main(["export", str(robot_file), "--format", "linuxcnc", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "short.toml" in err and "home pose" in err and "leg_length" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


# --- LinuxCNC itself ------------------------------------------------------------------------------

CORE_HAL = """\
loadrt [KINS]KINEMATICS
loadrt [EMCMOT]EMCMOT servo_period_nsec=[EMCMOT]SERVO_PERIOD num_joints=[KINS]JOINTS
addf motion-command-handler servo-thread
addf motion-controller servo-thread
""" + "".join(f"net motor-{i} joint.{i}.motor-pos-cmd => joint.{i}.motor-pos-fb\n" for i in range(6)) + """\
net estop-loop iocontrol.0.user-enable-out => iocontrol.0.emc-enable-in
"""

# Run by the system Python as LinuxCNC's display: home, move to each pose, read the joint pins, quit.
DRIVER = r'''#!/usr/bin/python3
import json, time
import hal, linuxcnc

probe = hal.component("gcalprobe")
probe.ready()
s, c, e = linuxcnc.stat(), linuxcnc.command(), linuxcnc.error_channel()
errors = []

def wait(cond, seconds):
    end = time.time() + seconds
    while time.time() < end:
        s.poll()
        if cond():
            return True
        m = e.poll()
        if m:
            errors.append(m[1])
        time.sleep(0.02)
    return False

out = {"rows": [], "errors": errors}
try:
    for _ in range(50):
        c.state(linuxcnc.STATE_ESTOP_RESET); c.wait_complete()
        c.state(linuxcnc.STATE_ON); c.wait_complete()
        if wait(lambda: s.task_state == linuxcnc.STATE_ON, 0.2):
            break
    c.mode(linuxcnc.MODE_MANUAL); c.wait_complete()
    c.home(-1); c.wait_complete()
    out["homed"] = wait(lambda: all(s.homed[:6]) and s.inpos, 20)
    out["home"] = {"position": list(s.position[:6]),
                   "pos_cmd": [hal.get_value(f"joint.{i}.pos-cmd") for i in range(6)]}
    c.mode(linuxcnc.MODE_MDI); c.wait_complete()
    for pose in json.load(open("poses.json")):
        c.mdi("G90 G0 " + " ".join(f"{k}{v!r}" for k, v in zip("XYZABC", pose)))
        c.wait_complete(60)
        done = wait(lambda: s.interp_state == linuxcnc.INTERP_IDLE and s.inpos, 30)
        out["rows"].append({"done": done, "position": list(s.position[:6]),
                            "pos_cmd": [hal.get_value(f"joint.{i}.pos-cmd") for i in range(6)],
                            "motor_pos_cmd": [hal.get_value(f"joint.{i}.motor-pos-cmd") for i in range(6)]})
except Exception as exc:
    out["exception"] = repr(exc)
json.dump(out, open("result.json", "w"))
'''


def linuxcnc_ini(hal_text):
    """An INI file for the exported machine: its HAL file and every ``#ini`` value of it, homing in place (sim loop-back).

    Only what a machine adds of its own is written here (velocities, the
    homing search, the sim's loop-back); the home pose, the joints' home
    offsets, homes and limits are the exported file's, as a user pastes them.
    """
    ini = ini_values(hal_text)
    lines = ["[EMC]", "VERSION = 1.1", "MACHINE = gcal-genhexkins-check",
             "[DISPLAY]", "DISPLAY = ./driver.py",
             "[TASK]", "TASK = milltask", "CYCLE_TIME = 0.010",
             "[RS274NGC]", "PARAMETER_FILE = sim.var",
             "[EMCMOT]", "EMCMOT = motmod", "COMM_TIMEOUT = 1.0", "SERVO_PERIOD = 1000000",
             "[HAL]", "HALFILE = core.hal", "HALFILE = robot.hal",
             "[TRAJ]", "COORDINATES = X Y Z A B C", "LINEAR_UNITS = mm", "ANGULAR_UNITS = degree",
             "MAX_LINEAR_VELOCITY = 2000", "MAX_LINEAR_ACCELERATION = 20000", "MAX_ANGULAR_VELOCITY = 2000"]
    lines += [f"{k} = {v}" for k, v in ini["TRAJ"].items()]
    lines += ["[EMCIO]", "EMCIO = io", "CYCLE_TIME = 0.100", "TOOL_TABLE = tool.tbl",
              "[KINS]", "KINEMATICS = genhexkins", "JOINTS = 6"]
    for i in range(6):
        # HOME_SEARCH_VEL = 0: the joint is at its home switch where it stands (the sim's motor at 0, q = 0);
        # it takes the exported HOME_OFFSET there and then moves to the exported HOME.
        lines += [f"[JOINT_{i}]", "TYPE = LINEAR", "MAX_VELOCITY = 2000", "MAX_ACCELERATION = 20000",
                  "HOME_SEARCH_VEL = 0", "HOME_SEQUENCE = 0"]
        lines += [f"{k} = {v}" for k, v in ini[f"JOINT_{i}"].items()]
    for axis in "XYZABC":
        lines += [f"[AXIS_{axis}]", "MIN_LIMIT = -100000", "MAX_LIMIT = 100000", "MAX_VELOCITY = 2000",
                  "MAX_ACCELERATION = 20000"]
    return "\n".join(lines) + "\n"


def _linuxcnc_runner():
    """``(command prefix, None)`` to run LinuxCNC, or ``(None, why not)``."""
    if shutil.which("linuxcnc") is None or not Path("/usr/bin/python3").exists():
        return None, "LinuxCNC is not installed (Debian package linuxcnc-uspace)"
    probe = subprocess.run(["/usr/bin/python3", "-c", "import linuxcnc, hal"], capture_output=True)
    if probe.returncode != 0:
        return None, "the system Python has no linuxcnc module"
    if os.geteuid() != 0:
        return [], None
    try:
        pwd.getpwnam(LINUXCNC_USER)
    except KeyError:
        return None, f"running as root and there is no user {LINUXCNC_USER!r} to run LinuxCNC under"
    return ["runuser", "-u", LINUXCNC_USER, "--"], None


def run_linuxcnc(hal_text, poses_units):
    """Run the exported machine in LinuxCNC; the driver's result dict."""
    prefix, why = _linuxcnc_runner()
    if prefix is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must test against LinuxCNC: {why}")
        pytest.skip(why)
    work = Path(tempfile.mkdtemp(prefix="gcal-linuxcnc-"))
    try:
        (work / "robot.hal").write_text(hal_text)
        (work / "core.hal").write_text(CORE_HAL)
        (work / "check.ini").write_text(linuxcnc_ini(hal_text))
        (work / "driver.py").write_text(DRIVER)
        (work / "driver.py").chmod(0o755)
        (work / "tool.tbl").write_text("")
        (work / "poses.json").write_text(json.dumps([list(map(float, p)) for p in poses_units]))
        if prefix:
            user = pwd.getpwnam(LINUXCNC_USER)
            for p in [work, *work.iterdir()]:
                os.chown(p, user.pw_uid, user.pw_gid)
        env = {"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "HOME": str(work), "LANG": "C.UTF-8"}
        # HOME: LinuxCNC keeps its tool table map and logs there (runuser would reset it).
        proc = subprocess.Popen([*prefix, "env", f"HOME={work}", "linuxcnc", "check.ini"], cwd=work, env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            log, _ = proc.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            log, _ = proc.communicate()
            pytest.fail("LinuxCNC did not finish in 180 s:\n" + log.decode(errors="replace")[-2000:])
        result = work / "result.json"
        assert result.exists(), "LinuxCNC ran no driver:\n" + log.decode(errors="replace")[-2000:] + \
            "".join(p.read_text(errors="replace")[-2000:] for p in work.glob("linuxcnc_*.txt"))
        return json.loads(result.read_text())
    finally:
        shutil.rmtree(work, ignore_errors=True)


def test_real_genhexkins_homes_on_the_exported_values_and_makes_five_moves(tmp_path):
    robot = calibrated_robot()
    hal_text = _export(tmp_path, "linuxcnc", "mm").read_text()
    ini = ini_values(hal_text)
    home_mm = [float(v) for v in ini["TRAJ"]["HOME"].split()]
    poses = sample_poses()[1:]                        # five moves away from the home pose
    poses_mm = [(*(1e3 * np.array(p[:3])), *p[3:]) for p in poses]
    out = run_linuxcnc(hal_text, poses_mm)
    assert "exception" not in out, out
    assert out["homed"] and not out["errors"], out
    # Homed: genhexkins' forward kinematics puts the platform at [TRAJ] HOME and every joint at its exported
    # HOME. Its forward kinematics is an iteration that stops at its own convergence criterion (here about
    # 1e-5 mm off), not at rounding: HOME_TOL = 1e-4 mm, far below a machine's resolution.
    np.testing.assert_allclose(out["home"]["position"], home_mm, rtol=0, atol=HOME_TOL)
    np.testing.assert_allclose(out["home"]["pos_cmd"], [float(ini[f"JOINT_{i}"]["HOME"]) for i in range(6)],
                               rtol=0, atol=HOME_TOL)
    assert len(out["rows"]) == len(poses) == 5
    worst = 0.0
    for pose, pose_mm, row in zip(poses, poses_mm, out["rows"]):
        assert row["done"], row
        np.testing.assert_allclose(row["position"], pose_mm, rtol=0, atol=1e-9)   # the move is complete
        R, t = _gcal_pose(pose)
        lengths, q = leg_lengths(R, t, robot)[0] * 1e3, readings(R, t, robot)[0] * 1e3
        np.testing.assert_allclose(row["pos_cmd"], lengths, rtol=0, atol=TOL)       # strut lengths, mm
        np.testing.assert_allclose(row["motor_pos_cmd"], q, rtol=0, atol=TOL)       # leg readings, mm
        worst = max(worst, float(np.abs(np.array(row["pos_cmd"]) - lengths).max()),
                    float(np.abs(np.array(row["motor_pos_cmd"]) - q).max()))
    print(f"largest difference between genhexkins and gcal: {worst:.3g} mm")


def test_missing_linuxcnc_fails_in_ci_and_skips_elsewhere(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI must test against LinuxCNC"):
        run_linuxcnc("", [])
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="not installed"):
        run_linuxcnc("", [])
