"""Time of ``calibrate`` on position campaigns, this tree against another gcal tree, in one run.

    OPENBLAS_NUM_THREADS=1 python -m benchmarks.gauge --baseline /path/to/other/tree --sizes 1000,20000

Each (tree, size) runs in its own Python process (``PYTHONPATH`` set to the
tree), alternating trees, ``--repeat`` times; the median is reported with the
ratio of this tree to the baseline. Without ``--baseline`` only this tree runs.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

_CHILD = """
import json, time
import numpy as np
from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign
spec = MethodSpec("position")
rng = np.random.default_rng(0)
names = [n for n in spec.layout().names if n not in ("yB2", "zB2", "zB6")]
truth = perturb_robot(TABLE_1, spec.layout(), names, rng)
campaign, _, _ = simulate_campaign(truth, spec, {n}, rng, noise=Noise())
problem = Problem(TABLE_1, campaign, spec.layout(), Noise())
calibrate(problem, method="position")            # warm-up: imports, caches
t0 = time.perf_counter()
r = calibrate(problem, method="position")
print(json.dumps({{"seconds": time.perf_counter() - t0, "iterations": r.iterations, "rank": r.rank}}))
"""


def _run(tree: Path, n: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", _CHILD.format(n=n)], env=env, cwd="/tmp", capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", type=Path)
    p.add_argument("--sizes", default="1000,20000")
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    trees = {"this": HERE} | ({"baseline": a.baseline} if a.baseline else {})
    print("| n | tree | seconds (median) | iterations | rank |\n|---|---|---|---|---|")
    for n in (int(s) for s in a.sizes.split(",")):
        runs = {name: [] for name in trees}
        for _ in range(a.repeat):
            for name, tree in trees.items():
                runs[name].append(_run(tree, n))
        med = {name: statistics.median(r["seconds"] for r in rs) for name, rs in runs.items()}
        for name, rs in runs.items():
            print(f"| {n} | {name} | {med[name]:.3f} | {rs[0]['iterations']} | {rs[0]['rank']} |")
        if a.baseline:
            print(f"| {n} | this / baseline | {med['this'] / med['baseline']:.2f} | | |")


if __name__ == "__main__":
    main()
