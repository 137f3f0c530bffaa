"""NEES of tracker campaigns whose per-point σ varies 6×, through a Leica-style export and ``gcal import tracker``.

Each trial: a position campaign of the Table 1 robot measured in a tracker's
frame 2 m and 30° away, each point's σ drawn log-uniformly in 2…12 µm
(:func:`gcal.tracker_samples.simulate_tracker_campaign`), written as a
Leica-style export in mm with ``U(95) = 2σ`` and a readings file, imported
with ``gcal import tracker``, calibrated (tracker frame estimated). The NEES
``eᵀ P⁻¹ e`` is taken over the identifiable geometry parameters (their
marginal covariance ``P``; the frame's own chart coordinates left out). It is
computed three ways on the same imported campaigns: weighted by the σ
columns; with the σ columns dropped (``--noise position`` at its default
10 µm for every point); and dropped with one σ equal to the RMS of the
points' σ. It also prints the RMS error of the geometry estimates against
the truth. Run from the repository root::

    OPENBLAS_NUM_THREADS=1 python scripts/nees_tracker_import.py [--trials 200] [--configs 100] [--seed 0]
"""
import argparse
import tempfile
import time
from contextlib import redirect_stdout
from dataclasses import replace
from io import StringIO
from pathlib import Path

import numpy as np

from gcal.api import calibrate
from gcal.io.campaign import read_campaign
from gcal.cli import main as gcal
from gcal.planning.monte_carlo import geometry_nees, mean_nees_interval
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.tracker_samples import leica_export, readings_csv, simulate_tracker_campaign


def trial(k: int, n: int, seed: int, work: Path):
    campaign, truth = simulate_tracker_campaign(TABLE_1, n, seed=seed * 100000 + k)
    (work / "leica.csv").write_text(leica_export(campaign), encoding="utf-8")
    (work / "readings.csv").write_text(readings_csv(campaign))
    with redirect_stdout(StringIO()):
        code = gcal(["import", "tracker", "--points", str(work / "leica.csv"), "--readings",
                     str(work / "readings.csv"), "--out", str(work / "campaign.csv")])
    assert code == 0
    imported = read_campaign(work / "campaign.csv")
    sigma = imported.sigmas["sigma_px"]
    rms = float(np.sqrt(np.mean(sigma**2)))
    runs = {"weighted by the σ columns": calibrate(imported),
            "σ columns dropped, --noise default": calibrate(replace(imported, sigmas={})),
            "σ columns dropped, one σ = RMS": calibrate(replace(imported, sigmas={}), noise=Noise(position=rms))}
    return {label: geometry_nees(c.result, c.problem.layout, truth) for label, c in runs.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--configs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    outcomes = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.trials):
            outcomes.append(trial(k, args.configs, args.seed, Path(d)))
    b = outcomes[0]["weighted by the σ columns"][1].size
    lo, hi = mean_nees_interval(args.trials, b, 0.999)
    print(f"{args.trials} trials, {args.configs} configurations, b = {b} geometry parameters; "
          f"99.9 % interval of the mean NEES [{lo:.2f}, {hi:.2f}]")
    for label in outcomes[0]:
        mean = float(np.mean([o[label][0] for o in outcomes]))
        mse = float(np.mean([o[label][1] ** 2 for o in outcomes]))
        print(f"  {label:<38} mean NEES {mean:7.2f}  {'inside ' if lo <= mean <= hi else 'OUTSIDE'}  "
              f"RMS error of the geometry {1e6 * np.sqrt(mse):6.1f} µm")
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
