"""A kill at any instant leaves the outputs of ``gcal calibrate`` all old or all new, as any gcal command sees them.

``gcal calibrate --holdout 0.2 --plots D --report --out R --robot-out T`` is
killed with SIGKILL at seeded random moments, over the complete outputs of a
previous run on another campaign: anywhere in the run, a random delay after
its first hidden temporary appears, and (with the commit's test hook slowing
the renames) between the renames. After each kill the test runs
``gcal export T --format linuxcnc`` into another directory, which recovers
the directory of T before it reads it; then the outputs must be exactly those
of one complete run, the old campaign's or the new one's, the exported
geometry must be T's, and no hidden name may be left. The guarantee is
stated in :mod:`gcal.io.files` and docs/bad-input.md.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcal.cli import main
from gcal.io.files import recover
from gcal.io.robot_file import load_robot

ROOT = Path(__file__).resolve().parent.parent
KILLS = 20
OUTPUTS = ("R.json", "T.toml", "D")


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


def _argv(campaign: Path, work: Path):
    return [sys.executable, "-m", "gcal", "calibrate", "--data", str(campaign), "--holdout", "0.2",
            "--plots", str(work / "D"), "--report", "--out", str(work / "R.json"), "--robot-out", str(work / "T.toml")]


def outputs(work: Path) -> dict:
    """``{relative path: bytes}`` of the visible outputs, the report's run time and date blanked."""
    found = {}
    for name in ("R.json", "T.toml"):
        if (work / name).exists():
            found[name] = (work / name).read_bytes()
    if (work / "D").is_dir():
        for p in sorted((work / "D").iterdir()):
            data = p.read_bytes()
            if p.name == "report.html":
                data = re.sub(rb"iterations in [0-9.]+ s", b"iterations in - s", data)
                data = re.sub(rb"[0-9]{4}-[0-9]{2}-[0-9]{2} [0-9]{2}:[0-9]{2}:[0-9]{2} UTC", b"- UTC", data)
            found[f"D/{p.name}"] = data
    return found


def hidden(work: Path) -> list[str]:
    names = [n for n in os.listdir(work) if n.startswith(".")]
    if (work / "D").is_dir():
        names += ["D/" + n for n in os.listdir(work / "D") if n.startswith(".")]
    return names


def complete_run(campaign: Path, work: Path) -> float:
    start = time.perf_counter()
    proc = subprocess.run(_argv(campaign, work), env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return time.perf_counter() - start


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaigns")
    for seed in (1, 2):
        assert main(["simulate", "--method", "position", "--configs", "30", "--seed", str(seed),
                     "--out", str(d / f"c{seed}.csv")]) == 0
    return d / "c1.csv", d / "c2.csv"


def export_and_check(work: Path, export_dir: Path) -> None:
    """``gcal export T`` (which first recovers T's directory): exits 0, and its geometry is T's as it now stands."""
    hal = export_dir / "T.hal"
    assert main(["export", str(work / "T.toml"), "--format", "linuxcnc", "--units", "m", "--out", str(hal)]) == 0
    robot = load_robot(work / "T.toml")
    values = dict(line.split()[1:] for line in hal.read_text().splitlines() if line.startswith("setp"))
    for i in range(robot.n_legs):
        for label, point in (("base", robot.base[i]), ("platform", robot.platform[i])):
            for axis, v in zip("xyz", point):
                assert float(values[f"genhexkins.{label}.{i}.{axis}"]) == v


def classify(after: dict, old: dict, new: dict, what: str) -> str:
    if after == old:
        return "old"
    if after == new:
        return "new"
    mixed = {k: ("old" if v == old.get(k) else "new" if v == new.get(k) else "?") for k, v in after.items()}
    pytest.fail(f"{what}: a mix of old and new outputs: {mixed}")


def two_runs(campaigns, tmp_path):
    """``(work, export_dir, {campaign: outputs}, duration)``: complete runs on b, then a, into ``work``."""
    a, b = campaigns
    work, export_dir = tmp_path / "work", tmp_path / "export"
    work.mkdir()
    export_dir.mkdir()
    reference = {}
    for campaign in (b, a):                      # what each complete run writes (the report names its paths)
        duration = complete_run(campaign, work)
        reference[campaign] = outputs(work)
    assert all(reference[a][k] != reference[b][k] for k in reference[a])   # every file tells the runs apart
    return work, export_dir, reference, duration


@pytest.mark.slow     # one to three minutes: some 25 runs of gcal calibrate
def test_sigkill_at_random_moments_leaves_all_old_or_all_new(campaigns, tmp_path, capsys):
    a, b = campaigns
    work, export_dir, reference, duration = two_runs(campaigns, tmp_path)
    state = a
    rng = np.random.default_rng(20261214)
    seen = {"old": 0, "new": 0, "left temporaries": 0, "journal": 0}
    for i in range(KILLS):
        new = b if state == a else a
        proc = subprocess.Popen(_argv(new, work), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if i % 2 == 0:                           # anywhere in the run
            time.sleep(rng.uniform(0.0, 1.3 * duration))
        else:                                    # during the commit: after its first hidden temporary appears
            deadline = time.monotonic() + 60
            while not hidden(work) and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.001)
            time.sleep(rng.uniform(0.0, 2.0))    # the figures take about a second to draw
        proc.send_signal(signal.SIGKILL)
        proc.wait()

        left = hidden(work)
        journal = any(n.endswith(".journal") for n in left)
        visible = sorted(n for n in os.listdir(work) if not n.startswith("."))
        assert set(visible) <= set(OUTPUTS), visible             # nothing but hidden names beside the outputs
        assert journal or len(visible) == len(OUTPUTS), visible
        seen["left temporaries"] += bool(left)
        seen["journal"] += journal
        export_and_check(work, export_dir)       # the next gcal command, reading T: it recovers first
        assert hidden(work) == [], hidden(work)  # nothing the kill left outlives that command
        outcome = classify(outputs(work), reference[state], reference[new], f"kill {i}")
        seen[outcome] += 1
        state = new if outcome == "new" else state
    capsys.readouterr()
    # Kills during the staging must have happened (hidden temporaries left, old outputs kept); kills after the
    # commit point are aimed at in the test below, and covered step by step by the one after it.
    assert seen["old"] and seen["left temporaries"], seen
    print(seen)


@pytest.mark.slow     # one to two minutes: 12 runs of gcal calibrate
def test_sigkill_between_the_renames_and_export_gives_the_new_geometry(campaigns, tmp_path, capsys):
    """Kills after the commit point, while the renames are slowed by the test hook: export sees the new set."""
    a, b = campaigns
    work, export_dir, reference, _ = two_runs(campaigns, tmp_path)
    state, rng, mixed_raw = a, np.random.default_rng(20261221), 0
    for i in range(KILLS // 2):
        new = b if state == a else a
        proc = subprocess.Popen(_argv(new, work), env={**_env(), "GCAL_TEST_COMMIT_DELAY": "0.1"},
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        while not any(n.endswith(".journal") for n in os.listdir(work)):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.001)
        time.sleep(rng.uniform(0.0, 0.35))       # three renames (four with the plots' old directory), 0.1 s apart
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        raw = outputs(work)
        mixed_raw += raw not in (reference[state], reference[new])
        export_and_check(work, export_dir)
        assert classify(outputs(work), reference[state], reference[new], f"kill {i}") == "new"
        assert hidden(work) == []
        state = new
    capsys.readouterr()
    print(f"{KILLS // 2} kills between the renames, {mixed_raw} left a mix on disk, 0 seen by gcal export")
    assert mixed_raw > 0                        # the kills did land between the renames


# --- every step of a commit --------------------------------------------------------------------------

_STEP_KILLER = """
import os, shutil, signal, sys
from pathlib import Path
import gcal.io.files as io_util
import gcal.io.journal as journal

work, kill_at = Path(sys.argv[1]), int(sys.argv[2])
calls = [0]

def killing(f):
    def step(*args, **kw):
        calls[0] += 1
        if calls[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        return f(*args, **kw)
    return step

for name in ("replace", "rename", "unlink", "fsync", "mkdir", "open", "write"):
    setattr(io_util.os, name, killing(getattr(os, name)))
journal.shutil.rmtree = killing(shutil.rmtree)

def fill(d):
    for k in range(3):
        (d / f"f{k}.png").write_bytes(b"new %d" % k)

unit = io_util.OutputUnit()
unit.expect_file("--out", work / "R.json")
unit.expect_file("--robot-out", work / "T.toml")
unit.expect_dir("--plots", work / "D")
unit.add_text("--out", "new R")
unit.add_text("--robot-out", "new T")
unit.add_dir("--plots", fill)
unit.commit()
"""

OLD = {"R.json": b"old R", "T.toml": b"old T", "D/f0.png": b"old 0", "D/f1.png": b"old 1", "D/f2.png": b"old 2"}
NEW = {"R.json": b"new R", "T.toml": b"new T", "D/f0.png": b"new 0", "D/f1.png": b"new 1", "D/f2.png": b"new 2"}


def _files(work: Path) -> dict:
    found = {n: (work / n).read_bytes() for n in ("R.json", "T.toml") if (work / n).exists()}
    if (work / "D").is_dir():
        found |= {f"D/{p.name}": p.read_bytes() for p in (work / "D").iterdir() if not p.name.startswith(".")}
    return found


def test_a_kill_at_every_step_of_a_commit_is_rolled_back_or_forward(tmp_path):
    """SIGKILL at the k-th file-system call of a commit, for every k: old or new after recovery, never a mix."""
    outcomes = []
    for k in range(1, 200):
        work = tmp_path / f"k{k}"
        (work / "D").mkdir(parents=True)
        for name, data in OLD.items():
            (work / name).write_bytes(data)
        proc = subprocess.run([sys.executable, "-c", _STEP_KILLER, str(work), str(k)], env=_env(),
                              capture_output=True, text=True, timeout=60)
        left = hidden(work)
        journal = any(n.endswith(".journal") for n in left)
        raw = _files(work)
        assert journal or raw in (OLD, NEW), (k, raw, left)
        recover([work / n for n in OUTPUTS])
        after = _files(work)
        assert after in (OLD, NEW), (k, after)
        assert hidden(work) == [], (k, hidden(work))
        outcomes.append(("old" if after == OLD else "new", journal))
        if proc.returncode == 0:
            break
        assert proc.returncode == -signal.SIGKILL, proc.stderr
    else:
        pytest.fail("the commit never finished")
    print(f"{len(outcomes)} kill points:", outcomes)
    assert outcomes[-1] == ("new", False)
    assert ("old", False) in outcomes and ("new", True) in outcomes   # killed before, and after, the commit point


_COMMITTER = """
import sys
from pathlib import Path
from gcal.io.files import OutputUnit

work, tag = Path(sys.argv[1]), sys.argv[2].encode()
for k in range(15):
    unit = OutputUnit()
    unit.expect_file("--out", work / "R.json")
    unit.expect_file("--robot-out", work / "T.toml")
    unit.expect_dir("--plots", work / "D")
    unit.add_bytes("--out", tag + b" R")
    unit.add_bytes("--robot-out", tag + b" T")
    unit.add_dir("--plots", lambda d: [(d / f"f{i}.png").write_bytes(tag + b" %d" % i) for i in range(3)])
    unit.commit()
"""


def test_two_runs_committing_the_same_outputs_at_once_leave_one_complete_set(tmp_path):
    """The directory lock makes concurrent commits take turns: the last one's set wins whole."""
    procs = [subprocess.Popen([sys.executable, "-c", _COMMITTER, str(tmp_path), tag], env=_env(),
                              stderr=subprocess.PIPE, text=True) for tag in ("a", "b")]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read()
    files = _files(tmp_path)
    tags = {v.split()[0] for v in files.values()}
    assert len(files) == 5 and len(tags) == 1, files
    assert hidden(tmp_path) == []
