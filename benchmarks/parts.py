"""The parts of a calibration outside its LM loop, timed alone: ``python -m benchmarks.parts METHOD N``.

Prints one JSON line: the DKM of the start (``initial_state``), identify
(``initial_state`` then ``identify_problem``), and the gauge
(``campaign_gauge`` at that start: its first call, then the best of five
repeated calls), in seconds, best of three unless said. ``METHOD`` is
``position`` or ``encoders`` (the campaigns of :func:`benchmarks.common.make_case`)
or ``locked`` (joints U1 and S4 of the Table 1 robot, seed 0, default noise).
Run it from a tree's root with ``PYTHONPATH`` set to that tree to time
another tree (as ``benchmarks/gauge.py`` does), e.g.
``OPENBLAS_NUM_THREADS=1 python -m benchmarks.parts position 1000``.
"""
import argparse
import json
import time

import numpy as np

from benchmarks.common import make_case
from gcal.estimation.gauge import campaign_gauge
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import identify_problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import simulate_campaign


def problem_of(method: str, n: int):
    """``(problem, method label)`` of the campaign timed."""
    if method == "locked":
        spec = MethodSpec("locked", locked=("U1", "S4"))
        campaign, _, _ = simulate_campaign(TABLE_1, spec, n, np.random.default_rng(0), noise=Noise())
        return Problem(TABLE_1, campaign, spec.layout(), Noise()), spec.describe()
    case = make_case(method, n)
    return case.problem, case.spec.describe()


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("method", choices=("position", "encoders", "locked"))
    ap.add_argument("n", type=int, help="configurations")
    args = ap.parse_args(argv)
    problem, label = problem_of(args.method, args.n)
    state = initial_state(problem)
    gauge = lambda: campaign_gauge(problem, state, method=label, order=None, gauge=None)   # noqa: E731
    start = time.perf_counter()
    rank = gauge().rank
    first = time.perf_counter() - start
    out = {"method": args.method, "n": args.n, "rank": rank,
           "dkm_s": best(lambda: initial_state(problem), 3),
           "identify_s": best(lambda: identify_problem(problem, initial_state(problem), method=label), 3),
           "gauge_first_s": first, "gauge_s": best(gauge, 5)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
