"""Every gcal command finishes a killed commit before it reads anything, whatever it reads or writes.

The killed commits are made for real: a child process commits an output
unit with the commit's test hook slowing the renames, and is killed with
SIGKILL right after the commit point (its journal in place) or while it
stages (before the journal exists).
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcal.factors.registry import geometry_vector
from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.io.journal import recover
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml

ROOT = Path(__file__).resolve().parent.parent

_COMMIT = """
import sys, time
from pathlib import Path
from gcal.io.files import OutputUnit
out, robot_out, plots, tag, stall = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4], sys.argv[5]
robot = open(sys.argv[6]).read()
unit = OutputUnit()
unit.expect_file("--out", out)
unit.expect_file("--robot-out", robot_out)
unit.expect_dir("--plots", plots)
unit.add_text("--out", tag + " R")
unit.add_text("--robot-out", robot)
def fill(d):
    (d / "f.png").write_text(tag + " plot")
    if stall == "staging":
        print("staging", flush=True)
        time.sleep(60)
unit.add_dir("--plots", fill)
unit.commit()
"""


def _env(**extra):
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1", **extra}


def _robot_file(path: Path, name: str) -> Path:
    robot = TABLE_1.with_vector(TABLE_1.layout(), geometry_vector(TABLE_1, TABLE_1.layout()), name=name)
    path.write_text(robot_toml(robot))
    return path


def _hidden(*dirs):
    return sorted(str(p) for d in dirs if d.is_dir() for p in d.iterdir() if p.name.startswith("."))


def _state(out, robot_out, plots):
    return (out.read_text() if out.exists() else None, load_robot(robot_out).name if robot_out.exists() else None,
            (plots / "f.png").read_text() if (plots / "f.png").exists() else None)


def killed_commit(tmp_path, out, robot_out, plots, when):
    """Write an old set, then kill a commit of a new set ``when`` = "applying" (after the commit point) or "staging"."""
    for p in (out, robot_out, plots):
        p.parent.mkdir(parents=True, exist_ok=True)
    old_robot, new_robot = _robot_file(tmp_path / "old.toml", "old"), _robot_file(tmp_path / "new.toml", "new")
    subprocess.run([sys.executable, "-c", _COMMIT, out, robot_out, plots, "old", "no", old_robot], env=_env(),
                   check=True, timeout=60)
    proc = subprocess.Popen([sys.executable, "-c", _COMMIT, out, robot_out, plots, "new", when, new_robot],
                            env=_env(GCAL_TEST_COMMIT_DELAY="2"), stdout=subprocess.PIPE, text=True)
    dirs = {out.parent, robot_out.parent, plots.parent}
    deadline = time.monotonic() + 60
    if when == "staging":
        assert proc.stdout.readline().strip() == "staging"
    else:
        while not any(n.endswith(".journal") for d in dirs for n in os.listdir(d)):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.005)
        time.sleep(0.5)              # after the commit point, in the middle of the slowed renames
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    return _state(out, robot_out, plots)


def test_export_of_a_robot_file_after_a_kill_mid_commit_gives_the_new_geometry(tmp_path, capsys):
    out, robot_out, plots = tmp_path / "run" / "R.json", tmp_path / "run" / "robot.toml", tmp_path / "run" / "plots"
    raw = killed_commit(tmp_path, out, robot_out, plots, "applying")
    assert raw != ("new R", "new", "new plot") and raw != ("old R", "old", "old plot")     # the kill left a mix
    assert main(["export", str(robot_out), "--format", "json", "--out", str(tmp_path / "elsewhere.json")]) == 0
    assert _state(out, robot_out, plots) == ("new R", "new", "new plot")
    assert json.loads((tmp_path / "elsewhere.json").read_text())["robot"] == "new"
    assert _hidden(out.parent) == []
    capsys.readouterr()


def test_outputs_split_over_two_directories_are_finished_from_either(tmp_path, capsys):
    out, robot_out, plots = tmp_path / "a" / "R.json", tmp_path / "b" / "robot.toml", tmp_path / "a" / "plots"
    killed_commit(tmp_path, out, robot_out, plots, "applying")
    # a command that reads only b/ (the journal lies in a/, b/ holds its reference)
    assert main(["identify", "--method", "position", "--robot", str(robot_out), "--configs", "60"]) == 0
    assert _state(out, robot_out, plots) == ("new R", "new", "new plot")
    assert _hidden(tmp_path / "a", tmp_path / "b") == []
    capsys.readouterr()


def test_a_moved_directory_keeps_its_journal_valid(tmp_path):
    out, robot_out, plots = tmp_path / "run" / "R.json", tmp_path / "run" / "robot.toml", tmp_path / "run" / "plots"
    killed_commit(tmp_path, out, robot_out, plots, "applying")
    moved = tmp_path / "moved"
    shutil.move(tmp_path / "run", moved)
    recover([moved])
    assert _state(moved / "R.json", moved / "robot.toml", moved / "plots") == ("new R", "new", "new plot")
    assert _hidden(moved) == []


def test_a_journal_whose_other_directory_was_moved_away_is_refused_naming_it(tmp_path, capsys):
    out, robot_out, plots = tmp_path / "a" / "R.json", tmp_path / "b" / "robot.toml", tmp_path / "a" / "plots"
    killed_commit(tmp_path, out, robot_out, plots, "applying")
    journal_dirs = [d for d in (tmp_path / "a", tmp_path / "b") if any(n.endswith(".journal") for n in os.listdir(d))]
    assert journal_dirs == [tmp_path / "a"]
    shutil.move(tmp_path / "a", tmp_path / "a2")       # b/ keeps a reference to a journal that is gone
    before = _hidden(tmp_path / "b")
    code = main(["export", str(robot_out), "--format", "json", "--out", str(tmp_path / "e.json")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert ".ref" in err and "was a directory moved?" in err and str(tmp_path / "b") in err
    assert not (tmp_path / "e.json").exists() and _hidden(tmp_path / "b") == before
    with pytest.raises(GcalInputError, match="does not exist"):          # and from a2/: b/ is where it was
        shutil.move(tmp_path / "b", tmp_path / "b2")
        recover([tmp_path / "a2"])


def test_an_unreadable_journal_is_refused_naming_it(tmp_path, capsys):
    _robot_file(tmp_path / "r.toml", "r")
    bad = tmp_path / ".gcal-0123abcd.journal"
    bad.write_text("{not json")
    code = main(["export", str(tmp_path / "r.toml"), "--format", "json", "--out", str(tmp_path / "e.json")])
    err = capsys.readouterr().err
    assert code == 2 and str(bad) in err and "cannot be read" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "e.json").exists()


def test_a_kill_while_staging_leaves_the_old_set_and_the_next_command_in_that_directory_removes_the_rest(
        tmp_path, capsys):
    out, robot_out, plots = tmp_path / "a" / "R.json", tmp_path / "b" / "robot.toml", tmp_path / "a" / "plots"
    assert killed_commit(tmp_path, out, robot_out, plots, "staging") == ("old R", "old", "old plot")
    assert _hidden(tmp_path / "a") and _hidden(tmp_path / "b")          # the staged files, hidden
    # a command that only reads a robot file in a/ cleans a/; one that reads b/robot.toml cleans b/
    (tmp_path / "a" / "r.toml").write_text(robot_toml(TABLE_1))
    assert main(["identify", "--method", "position", "--robot", str(tmp_path / "a" / "r.toml"), "--configs", "60"]) == 0
    assert _hidden(tmp_path / "a") == [] and _hidden(tmp_path / "b")
    assert main(["identify", "--method", "position", "--robot", str(robot_out), "--configs", "60"]) == 0
    assert _hidden(tmp_path / "b") == []
    assert _state(out, robot_out, plots) == ("old R", "old", "old plot")
    capsys.readouterr()


def test_an_output_name_of_255_bytes_is_written(tmp_path, capsys):
    name = "c" * 251 + ".csv"
    assert len(name.encode()) == 255
    assert main(["simulate", "--method", "position", "--configs", "30", "--out", str(tmp_path / name),
                 "--truth", str(tmp_path / "t.toml")]) == 0
    assert (tmp_path / name).stat().st_size > 0 and _hidden(tmp_path) == []
    capsys.readouterr()
