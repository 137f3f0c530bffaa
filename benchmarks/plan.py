"""Planned against random configurations, and the speed of planning.

    python -m benchmarks.plan                 # plan vs random: 2 robots × 3 methods × 2 criteria
    python -m benchmarks.plan --timing        # pool sizes 2500…20000, 50 configurations, position
    python -m benchmarks.plan --montecarlo    # gcal montecarlo, 200 trials, --workers 1 against --workers 2
    python -m benchmarks.plan --heldout --pool 3000 --trials 5   # held-out accuracy: plans against random

For each robot (Table 1, robots/second_hexapod.toml), method (position,
encoders 1.1, locked U1,S4) and criterion (max-std, d), a plan of N
configurations (N = 30 for position, a quarter of the method's default
campaign size for the others) is made from a pool of candidates, and the
equivalent random campaign size is found: the smallest number of random
configurations from the same pool whose median (20 draws) largest predicted σ
is at most the plan's. The target is 4× N with max-std and 3× N with d.
Markdown tables on stdout.
"""
import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from gcal.io.methods import MethodSpec
from gcal.planning.plan import DEFAULT_POOL, make_plan
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot

ROOT = Path(__file__).resolve().parent.parent
METHODS = {"position": MethodSpec("position"), "encoders 1.1": MethodSpec("encoders", encoders=((1, 1),)),
           "locked U1,S4": MethodSpec("locked", locked=("U1", "S4"))}
TARGET = {"max-std": 4.0, "d": 3.0}


def planned_size(spec: MethodSpec) -> int:
    """30 for position, a quarter of the method's default campaign size for the others."""
    return 30 if spec.method == "position" else math.ceil(spec.default_configurations() / 4)


def plan_vs_random(pool: int, seed: int):
    robots = {"Table 1": TABLE_1, "second hexapod": load_robot(ROOT / "robots" / "second_hexapod.toml")}
    print(f"pool of {pool} candidates, seed {seed}\n")
    print("| robot | method | N | criterion | largest σ, plan | largest σ, N random | equivalent random | ratio "
          "| target | time |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for robot_name, robot in robots.items():
        for method, spec in METHODS.items():
            n = planned_size(spec)
            for criterion, target in TARGET.items():
                plan = make_plan(robot, spec, n, pool_size=pool, criterion=criterion, seed=seed)
                name, sigma = plan.largest
                eq = plan.equivalent_random
                ratio = eq / n if eq is not None else math.inf
                ok = "ok" if ratio >= target else "MISSED"
                print(f"| {robot_name} | {method} | {n} | {criterion} | {sigma * 1e6:.1f} µm ({name}) | "
                      f"{plan.random_std * 1e6:.1f} µm | {eq if eq is not None else f'> pool'} | {ratio:.2f}× | "
                      f"{target:g}× {ok} | {plan.seconds:.1f} s |", flush=True)
                rows.append(ratio >= target)
    print(f"\n{sum(rows)} of {len(rows)} reach their target")


def timing(sizes, n: int, seed: int, workers: int):
    spec = METHODS["position"]
    print(f"position, {n} planned configurations, criterion d, workers {workers}\n")
    print("| pool | wall time | CPU time | CPU per 1000 candidates | exchange passes | scans of the pool |")
    print("|---|---|---|---|---|---|")
    for pool in sizes:
        start, cpu = time.perf_counter(), time.process_time()
        plan = make_plan(TABLE_1, spec, n, pool_size=pool, criterion="d", seed=seed, workers=workers, compare=False)
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        print(f"| {pool} | {seconds:.2f} s | {cpu:.2f} s | {1000 * cpu / pool:.3f} s | {plan.passes} | "
              f"{n * (plan.passes + 1)} |", flush=True)


def _spin(seconds: float) -> float:
    """Burn ``seconds`` of CPU in pure Python; returns the wall time it took."""
    start, cpu, x = time.perf_counter(), time.process_time(), 0
    while time.process_time() - cpu < seconds:
        x += 1
    return time.perf_counter() - start


def machine_ceiling(seconds: float = 3.0) -> float:
    """Speed-up the machine allows right now: one CPU-bound process against two (pure Python, no gcal)."""
    from multiprocessing import get_context
    one = _spin(seconds)
    start = time.perf_counter()
    with get_context("fork").Pool(2) as pool:
        pool.map(_spin, [seconds, seconds])
    return 2 * one / (time.perf_counter() - start)


def _machine_busy() -> float | None:
    """CPU seconds all processes of the machine have used since boot (Linux ``/proc/stat``), or None."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(x) for x in f.readline().split()[1:8]]
    except OSError:
        return None
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")      # all but idle and iowait


def montecarlo_speedup(trials: int, repeats: int):
    """Wall time of the whole ``gcal montecarlo`` command with 1 and 2 workers, alternated; outputs compared.

    Per pair it prints what could spoil the ratio: the 1-minute load average and the "ceiling" (a
    pure-Python loop, 2 processes against 1) just before, and the CPU that other processes used
    during each run (the machine's busy time from /proc/stat less the command's own CPU).
    """
    import resource
    import subprocess
    import sys
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    base = [sys.executable, "-m", "gcal", "montecarlo", "--method", "position", "--trials", str(trials)]
    times, cpu, others, outputs = {1: [], 2: []}, {1: [], 2: []}, {1: [], 2: []}, {}
    print(f"gcal montecarlo --method position --trials {trials}, {repeats} pairs, 1 then 2 workers\n")
    print("| pair | load average | ceiling | wall, 1 / 2 workers | speed-up | CPU of the command, 1 / 2 | "
          "CPU of other processes meanwhile, 1 / 2 |")
    print("|---|---|---|---|---|---|---|")
    for pair in range(repeats):
        load, ceiling = os.getloadavg()[0], machine_ceiling()
        for workers in (1, 2):
            before, busy = resource.getrusage(resource.RUSAGE_CHILDREN), _machine_busy()
            start = time.perf_counter()
            out = subprocess.run(base + ["--workers", str(workers)], env=env, check=True, capture_output=True,
                                 text=True).stdout
            times[workers].append(time.perf_counter() - start)
            after, busy_after = resource.getrusage(resource.RUSAGE_CHILDREN), _machine_busy()
            cpu[workers].append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            others[workers].append(busy_after - busy - cpu[workers][-1] if busy is not None else float("nan"))
            if outputs.setdefault(workers, out) != out:
                raise SystemExit("montecarlo output changed between repeats")
        print(f"| {pair + 1} | {load:.2f} | {ceiling:.2f}× | {times[1][-1]:.2f} / {times[2][-1]:.2f} s | "
              f"{times[1][-1] / times[2][-1]:.2f}× | {cpu[1][-1]:.2f} / {cpu[2][-1]:.2f} s | "
              f"{others[1][-1]:.2f} / {others[2][-1]:.2f} s |", flush=True)
    print(f"\nspeed-up (best against best): {min(times[1]) / min(times[2]):.2f}×; "
          f"median: {np.median(times[1]) / np.median(times[2]):.2f}×; outputs identical: {outputs[1] == outputs[2]}")


def heldout(pool: int, trials: int, seed: int, n: int = 30, factor: int = 3):
    """Held-out positioning accuracy of a plan of ``n`` against ``n`` and ``factor·n`` random configurations.

    Table 1, position method. One pool of candidates (seed ``seed``); the plans
    are made on the nominal robot. Per trial: a true robot (perturbed on the
    identifiable parameters), the planned campaign measured where the plan's
    leg readings take the true robot, random campaigns of ``n`` and
    ``factor·n`` candidates, and ``hold`` held-out candidates, all three drawn
    without overlap from the candidates the plans did not choose, so the
    held-out poses come from the same pool as the random campaigns. Campaigns
    carry the default noise; held-out positions are exact (the error is the
    model's alone). Also the predicted RMS ``√tr(W·Σ)`` (``W`` the mean of
    ``J_xᵀJ_x`` over workspace poses, docs/planning.md) and where the poses lie:
    the mean rank (0…1) of their distance from the pool's centre.
    """
    from gcal.analysis.accuracy import accuracy
    from gcal.estimation.calibration import calibrate
    from gcal.estimation.graph import Problem
    from gcal.io.noise import Noise
    from gcal.analysis.design import identify_method
    from gcal.planning.plan import Candidates, candidate_information, commanded_poses, geometry_covariance, sample_candidates
    from gcal.simulation.simulator import measure, perturb_robot
    spec, noise, hold = METHODS["position"], Noise(), 300
    candidates = sample_candidates(TABLE_1, spec, pool, np.random.default_rng(seed))
    ident = identify_method(TABLE_1, spec)
    info = candidate_information(TABLE_1, spec, candidates, ident.identifiable, noise)
    radius = np.linalg.norm(candidates.world_t_ee - candidates.world_t_ee.mean(axis=0), axis=1)
    rank = np.argsort(np.argsort(radius)) / (candidates.n - 1)
    plans = {c: make_plan(TABLE_1, spec, n, candidates=candidates, criterion=c, seed=seed, compare=False)
             for c in ("d", "a", "max-std", "i")}
    chosen = np.unique(np.concatenate([p.rows for p in plans.values()]))
    others = np.setdiff1d(np.arange(candidates.n), chosen)

    def predicted(rows):
        cov = geometry_covariance(info, rows)
        return math.sqrt(float(np.sum(info.position_weight * cov)))

    names = [f"plan {c}, {n}" for c in plans] + [f"random {n}", f"random {factor * n}"]
    rms, pred, where = {k: [] for k in names}, {k: [] for k in names}, {k: [] for k in names}
    for trial in range(trials):
        rng = np.random.default_rng([seed, 7, trial])
        true = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
        draw = rng.permutation(others)
        held_rows, campaigns = draw[:hold], {}
        for c, plan in plans.items():
            planned = Candidates(plan.world_R_ee, plan.world_t_ee, plan.lock, plan.lock_set, "plan")
            campaigns[f"plan {c}, {n}"] = (plan.rows, commanded_poses(true, TABLE_1, planned, plan.q))
        for k, size in ((f"random {n}", n), (f"random {factor * n}", factor * n)):
            rows = draw[hold:hold + size]
            campaigns[k] = (rows, (candidates.world_R_ee[rows], candidates.world_t_ee[rows]))
        held = measure(true, spec, candidates.world_R_ee[held_rows], candidates.world_t_ee[held_rows])
        for k, (rows, (R, t)) in campaigns.items():
            result = calibrate(Problem(TABLE_1, measure(true, spec, R, t, rng, noise), spec.layout(), noise),
                               method="position")
            rms[k].append(accuracy(result.robot, held).position.rms)
            pred[k].append(predicted(rows))
            where[k].append(float(np.mean(rank[rows])))
    print(f"Table 1, position, pool of {pool} (seed {seed}), {trials} trials, {hold} held-out candidates "
          f"of the same pool measured exactly\n")
    print("| campaign | held-out RMS, mean of trials | per trial | predicted RMS √tr(WΣ) | "
          "mean distance rank from the pool's centre |")
    print("|---|---|---|---|---|")
    for k in names:
        print(f"| {k} | {np.mean(rms[k]) * 1e6:.1f} µm | {', '.join(f'{x * 1e6:.1f}' for x in rms[k])} | "
              f"{np.mean(pred[k]) * 1e6:.1f} µm | {np.mean(where[k]):.2f} |", flush=True)
    print(f"\n(a random campaign's distance rank is about 0.50; the held-out candidates': "
          f"{float(np.mean(rank[held_rows])):.2f} in the last trial)")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pool", type=int, default=DEFAULT_POOL)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timing", action="store_true", help="time planning against the pool size instead")
    p.add_argument("--sizes", default="2500,5000,10000,20000")
    p.add_argument("--configs", type=int, default=50)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--montecarlo", action="store_true", help="montecarlo speed-up with 2 workers instead")
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--heldout", action="store_true",
                   help="held-out accuracy of plans against random campaigns instead (--trials 5, --pool 3000)")
    args = p.parse_args()
    if args.heldout:
        heldout(args.pool, args.trials, args.seed)
    elif args.montecarlo:
        montecarlo_speedup(args.trials, args.repeats)
    elif args.timing:
        timing([int(s) for s in args.sizes.split(",")], args.configs, args.seed, args.workers)
    else:
        plan_vs_random(args.pool, args.seed)


if __name__ == "__main__":
    main()
