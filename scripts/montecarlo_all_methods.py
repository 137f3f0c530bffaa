"""Monte-Carlo check of the reported σ on every method of the paper's table.

For each row: 200 trials (simulate a perturbed Table 1 robot, measure with the
default noise, calibrate) at the method's default campaign size, and the mean
NEES against its exact 99.9 % interval χ²(trials·b)/trials. The single
locked S-joint is left out: at its default size the problem is strongly
nonlinear and `calibrate` reports its linearized σ as not to be trusted
(``fit.linear`` false). Run from the repository root::

    OPENBLAS_NUM_THREADS=1 python scripts/montecarlo_all_methods.py [--trials 200] [--seed 0]
"""
import argparse
import time

from gcal.planning.monte_carlo import montecarlo
from gcal.analysis.paper import PAPER_ROWS
from gcal.model.robot import TABLE_1


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'method':<36}{'configs':>8}{'b':>4}{'mean NEES':>11}{'NEES/b':>8}  {'99.9 % interval':<17}{'verdict':<9}"
          f"{'time':>7}")
    for row in PAPER_ROWS:
        if row.spec.describe() == "locked S4":
            continue
        start = time.perf_counter()
        mc = montecarlo(TABLE_1, row.spec, args.trials, seed=args.seed)
        lo, hi = mc.nees_bounds_999
        b = len(mc.names)
        print(f"{mc.method:<36}{mc.n_configurations:>8}{b:>4}{mc.mean_nees:>11.2f}{mc.mean_nees / b:>8.3f}  "
              f"[{lo:6.2f}, {hi:6.2f}] {'inside' if mc.honest else 'OUTSIDE':<9}{time.perf_counter() - start:>6.0f}s",
              flush=True)


if __name__ == "__main__":
    main()
