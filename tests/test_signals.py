"""SIGTERM and SIGINT between the renames of a commit, and during the exit: one line, 143 or 130, never a mix.

``gcal simulate --out DIR/c.csv --truth DIR/t.toml`` runs over the outputs
of an earlier run with another seed, its renames slowed by the commit's test
hook (``GCAL_TEST_COMMIT_DELAY``), and with two BLAS threads, so that the
process has threads besides the main one when the signal comes. The signal
is sent at a seeded random moment after the journal appears (the commit
point), while the renames go on. Each trial must end with status 143 or 130,
exactly one line on stderr, and both outputs new.

TRIALS per signal (default 10; ``GCAL_SIGNAL_TRIALS=50`` for the full
measurement, about three minutes on a loaded two-core machine).
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
TRIALS = int(os.environ.get("GCAL_SIGNAL_TRIALS", "10"))
DELAY = 0.2           # seconds after each rename (the test hook)


def _env(**extra):
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "2", **extra}


def _argv(work: Path, seed: int):
    return [sys.executable, "-m", "gcal", "simulate", "--method", "position", "--configs", "30", "--seed", str(seed),
            "--out", str(work / "c.csv"), "--truth", str(work / "t.toml")]


def _outputs(work: Path):
    return tuple((work / n).read_bytes() for n in ("c.csv", "t.toml"))


def _threads(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """The outputs of complete runs with seeds 1 and 2."""
    work = tmp_path_factory.mktemp("reference")
    refs = {}
    for seed in (1, 2):
        subprocess.run(_argv(work, seed), env=_env(), check=True, capture_output=True, timeout=120)
        refs[seed] = _outputs(work)
    assert refs[1][0] != refs[2][0] and refs[1][1] != refs[2][1]
    return refs


@pytest.mark.slow     # 2 × TRIALS runs of gcal simulate, 20 to 60 s
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_between_the_renames_gives_one_line_its_status_and_all_new_outputs(references, tmp_path, signum):
    work = tmp_path / "work"
    work.mkdir()
    subprocess.run(_argv(work, 1), env=_env(), check=True, capture_output=True, timeout=120)
    rng = np.random.default_rng(20261221 + signum)
    state, counts, threads = 1, {"new": 0, "old": 0, "mixed": 0}, []
    for trial in range(TRIALS):
        new = 3 - state
        proc = subprocess.Popen(_argv(work, new), env=_env(GCAL_TEST_COMMIT_DELAY=str(DELAY)),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while not any(n.endswith(".journal") for n in os.listdir(work)):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.002)
        threads.append(_threads(proc.pid))
        time.sleep(rng.uniform(0.0, 2 * DELAY))          # two renames, DELAY after each
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
        after = _outputs(work)
        outcome = "new" if after == references[new] else "old" if after == references[state] else "mixed"
        counts[outcome] += 1
        assert outcome != "mixed", f"trial {trial}: a mix of old and new outputs"
        assert proc.returncode == {signal.SIGTERM: 143, signal.SIGINT: 130}[signum], (trial, proc.returncode, err)
        assert err.splitlines() == [{signal.SIGTERM: "gcal: terminated", signal.SIGINT: "gcal: interrupted"}[signum]]
        assert not [n for n in os.listdir(work) if n.startswith(".")]
        state = new if outcome == "new" else state
    print(f"{signal.Signals(signum).name}: {counts} in {TRIALS} trials; threads at the commit point {set(threads)}")
    assert counts["new"] == TRIALS                        # sent after the commit point: always finished
    assert min(threads) > 1                               # the process had other threads to take the signal


@pytest.mark.slow
def test_ctrl_c_at_any_moment_of_the_exit_is_one_line_and_130(tmp_path):
    """SIGINT at seeded random moments after the first output line: 130 and one line, or 0 if it came too late."""
    rng = np.random.default_rng(7)
    codes = []
    for trial in range(TRIALS):
        proc = subprocess.Popen(_argv(tmp_path, trial), env=_env(PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        assert proc.stdout.readline(), proc.stderr.read()        # "wrote c.csv": the outputs are committed
        time.sleep(rng.uniform(0.0, 0.02))
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        codes.append(proc.returncode)
        assert proc.returncode in (0, 130), (trial, proc.returncode, err)
        assert err.splitlines() == (["gcal: interrupted"] if proc.returncode == 130 else []), err
    print("exit statuses:", codes)


_SLOW_EXIT = """
import atexit, sys, time
from gcal.cli import run
atexit.register(lambda: (print("exiting", flush=True), time.sleep(30)))   # a slow library clean-up at the exit
sys.argv = ["gcal"] + sys.argv[1:]
run()
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_the_exit_handlers_run_is_one_line_and_its_status(tmp_path, signum):
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_EXIT, *_argv(tmp_path, 1)[3:]], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.strip() == "exiting":
            break
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == {signal.SIGINT: 130, signal.SIGTERM: 143}[signum]
    assert err.splitlines() == [{signal.SIGINT: "gcal: interrupted", signal.SIGTERM: "gcal: terminated"}[signum]]
    assert (tmp_path / "c.csv").exists() and (tmp_path / "t.toml").exists()
