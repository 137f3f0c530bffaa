"""The base-motion check: a ``--frame base`` calibration of measurements taken in another frame exits 3."""
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from gcal.estimation.base_motion import MAX_BASE_MOTION, base_motion
from gcal.cli import main
from gcal.estimation.frame import pose_from_spec
from gcal.model.robot import TABLE_1

# Rigid motions of a metre-sized base: float64 rounding is ~1e-16 m per coordinate; 1e-12 leaves room.
ATOL = 1e-12


def _moved(R, t, extra=None):
    base = TABLE_1.base @ R.T + t + (0.0 if extra is None else extra)
    return replace(TABLE_1, base=base)


def test_base_motion_recovers_a_rigid_motion_of_the_base():
    R, t = pose_from_spec("2.5,0,0,0,0,40")
    motion = base_motion(TABLE_1, _moved(R, t))
    np.testing.assert_allclose(motion.rotation, R, atol=ATOL)
    np.testing.assert_allclose(motion.translation, t, atol=ATOL)
    assert math.degrees(motion.angle) == pytest.approx(40.0, abs=1e-9)
    expected = np.max(np.linalg.norm(TABLE_1.base @ R.T + t - TABLE_1.base, axis=1))
    assert motion.largest == pytest.approx(expected, abs=ATOL)
    span = max(np.linalg.norm(a - b) for a in TABLE_1.base for b in TABLE_1.base)
    assert motion.span == pytest.approx(span, abs=ATOL)


def test_joint_errors_alone_hardly_move_the_base():
    rng = np.random.default_rng(5)
    errors = rng.normal(0.0, 1e-3, TABLE_1.base.shape)          # 1 mm joint errors
    motion = base_motion(TABLE_1, _moved(np.eye(3), np.zeros(3), errors))
    assert motion.largest < 5e-3 < MAX_BASE_MOTION * motion.span


@pytest.fixture(scope="module")
def tracker_campaign(tmp_path_factory):
    """80 positions measured by a tracker 2.5 m from the base and turned 40° about z."""
    out = tmp_path_factory.mktemp("tracker") / "tracker.csv"
    assert main(["simulate", "--method", "position", "--configs", "80", "--seed", "3",
                 "--instrument-frame", "2.5,0,0,0,0,40", "--out", str(out)]) == 0
    return out


def test_frame_base_on_tracker_data_exits_3_and_names_the_frame(tracker_campaign, tmp_path, capsys):
    robot_out = tmp_path / "calibrated.toml"
    capsys.readouterr()
    code = main(["calibrate", "--data", str(tracker_campaign), "--frame", "base", "--robot-out", str(robot_out)])
    err = capsys.readouterr().err.strip()
    assert code == 3, err
    assert len(err.splitlines()) == 1
    # The base moves by the tracker's 2.5 m and turns by its 40°, give or take the joint errors' millimetres.
    found = re.search(r"the measurements look like they are in another frame \(the base would move ([\d.]+) m "
                      r"and turn ([\d.]+)°\)", err)
    assert found, err
    assert float(found.group(1)) == pytest.approx(2.5, abs=0.01) and float(found.group(2)) == pytest.approx(40, abs=0.2)
    assert err.endswith(f"use --frame estimate; {robot_out} not written (--force writes it)")
    assert not robot_out.exists()


def test_frame_estimate_on_tracker_data_exits_0(tracker_campaign, tmp_path, capsys):
    robot_out = tmp_path / "calibrated.toml"
    code = main(["calibrate", "--data", str(tracker_campaign), "--frame", "estimate", "--robot-out", str(robot_out)])
    assert code == 0, capsys.readouterr().err
    assert robot_out.exists()
