"""A kill at any instant leaves the campaign that ``gcal import tracker`` writes all old or all new.

As for ``gcal calibrate`` (tests/test_faults.py): the import is killed with SIGKILL
at 16 seeded random moments, over the complete output of a previous run on
other exports. Half of the kills fall anywhere in the run, half a random
delay after the commit's first hidden temporary appears. After each kill
(and the recovery every gcal commit starts with, where a journal was left)
the campaign is byte for byte one complete run's, and only hidden names may
be left beside it; the next complete run removes them.
"""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gcal.io.files import recover
from gcal.model.robot import TABLE_1
from gcal.tracker_samples import leica_export, readings_csv, simulate_tracker_campaign
from tests.test_faults import _env, hidden

KILLS = 16


def _argv(export, readings, work):
    return [sys.executable, "-m", "gcal", "import", "tracker", "--points", str(export), "--readings", str(readings),
            "--out", str(work / "campaign.csv")]


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    d = tmp_path_factory.mktemp("exports")
    out = []
    for seed in (1, 2):
        campaign, _ = simulate_tracker_campaign(TABLE_1, 400, seed=seed)
        (d / f"leica{seed}.csv").write_text(leica_export(campaign), encoding="utf-8")
        (d / f"readings{seed}.csv").write_text(readings_csv(campaign))
        out.append((d / f"leica{seed}.csv", d / f"readings{seed}.csv"))
    return out


def _complete(pair, work) -> tuple[bytes, float]:
    start = time.perf_counter()
    proc = subprocess.run(_argv(*pair, work), env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return (work / "campaign.csv").read_bytes(), time.perf_counter() - start


@pytest.mark.slow     # about 20 s: some 20 runs of gcal import
def test_sigkill_during_an_import_leaves_the_old_campaign_or_the_new_one(exports, tmp_path):
    a, b = exports
    work = tmp_path / "work"
    work.mkdir()
    reference = {}
    for pair in (b, a):
        reference[pair], duration = _complete(pair, work)
    assert reference[a] != reference[b]
    state, rng = a, np.random.default_rng(20261221)
    seen = {"old": 0, "new": 0, "left temporaries": 0}
    for i in range(KILLS):
        new = b if state == a else a
        proc = subprocess.Popen(_argv(*new, work), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if i % 2 == 0:
            time.sleep(rng.uniform(0.0, 1.3 * duration))
        else:
            deadline = time.monotonic() + 60
            while not hidden(work) and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.0005)
            time.sleep(rng.uniform(0.0, 0.02))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        left = hidden(work)
        assert sorted(n for n in os.listdir(work) if not n.startswith(".")) == ["campaign.csv"]
        seen["left temporaries"] += bool(left)
        if any(n.endswith(".journal") for n in left):
            recover([work / "campaign.csv"])
        outcome = {reference[state]: "old", reference[new]: "new"}.get((work / "campaign.csv").read_bytes())
        assert outcome is not None, f"kill {i}: the campaign is neither the old nor the new one"
        seen[outcome] += 1
        state = new if outcome == "new" else state
    assert seen["old"], seen
    _complete(b if state == a else a, work)
    assert hidden(work) == []
    print(seen)
