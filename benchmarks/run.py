"""Run every benchmark and print the tables: ``python -m benchmarks.run [--quick]``.

For each method (position; encoders, angle θ1 of U-joint 1) and size, the
same campaign goes through gcal and the baselines:

- identify: on the campaign at the nominal robot (poses by DKM, then the QR
  analysis). gcal: ``identify_problem(problem, initial_state(problem))``.
- calibrate: the full estimate. gcal: ``calibrate(problem)`` (identifiability
  of the design, LM, covariance); the baselines: their identify, their fit,
  their covariance.

Routes (see each module's docstring): ``gcal`` (``solver="schur"``),
``gcal-gtsam`` (``solver="gtsam"``: GTSAM eliminates the whole graph),
``numpy-schur`` (the bare batched numpy Schur step, no GTSAM),
``analytic`` (the paper's estimator, legs exact, analytic implicit-function
derivatives), ``scipy`` (sparse ``least_squares``), ``paper-batched`` and
``paper`` (the paper's finite-difference route, batched or one DKM per
configuration). The slow routes stop at :data:`LARGEST`.

Each size of each method runs in a fresh Python process (so no size inherits
another's memory), with BLAS pinned to one thread. Times are the best of 2
to 5 repeats (until 2 s is spent; one run above 10 s); memory is the peak
resident memory of the call above the resident set before it (Linux
``VmHWM``, reset before each call). Both the wall time and the process's CPU
time are recorded; ``--clock cpu`` puts the CPU time in the tables and the
targets, which other processes sharing the cores inflate far less. Every
ratio is baseline time / gcal time, measured in the same run on the same
data. Before timing,
:func:`check_agreement` runs all routes on exact data and stops if they do
not agree to 1e-8 m.
"""
import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

SIZES = (100, 1000, 5000, 20000, 100000)
QUICK_SIZES = (100, 1000)
# The finite-difference routes re-solve the DKM once per parameter per Jacobian (the
# per-configuration one about 40 ms per configuration and calibration); scipy's sparse
# trust region costs 4 ms per configuration, GTSAM's elimination of the whole graph
# about 1 ms (77 s at 100000 configurations): they stop here.
LARGEST = {"paper": 200, "paper-batched": 5000, "scipy": 5000, "gcal-gtsam": 20000}
AGREEMENT = 1e-8          # m (and rad): the estimates must agree this well on exact data
CHECK_SIZE = 200

TARGETS = {
    # analytic route time / gcal time, at least: gcal no slower than the legs-exact route while solving the
    # larger problem and running its checks (from 20000 configurations on; 0.8 at 1000)
    "analytic_ratio": {1000: 0.8, 20000: 1.0, 100000: 1.0},
    "schur_ratio": 2.0,             # gcal time / numpy-schur time, at every size, at most
    "growth_per_configuration": 1.3,  # (t(100000)/100000) / (t(1000)/1000), at most
    "calibrate_1000_seconds": 0.1,
    "calibrate_100000_seconds": 5.0,
    "calibrate_100000_mb": 700.0,
    "identify_100000_seconds": 3.0,
}
ROUTE_NAMES = ("gcal", "gcal-gtsam", "numpy-schur", "analytic", "scipy", "paper-batched", "paper")


def _routes():
    """``{name: (identify, calibrate)}``, imported in the worker only."""
    from benchmarks import numpy_schur, paper_analytic, paper_route, scipy_sparse
    from gcal.estimation.calibration import calibrate
    from gcal.estimation.graph import initial_state
    from gcal.estimation.identifiability import identify_problem

    def gcal_identify(case):
        p = case.problem
        return identify_problem(p, initial_state(p), method=case.spec.describe())

    def gcal_calibrate(case, solver=None):
        # No solver argument by default: the same harness measures trees from before it existed.
        return calibrate(case.problem, method=case.spec.describe(), **({"solver": solver} if solver else {}))

    return {
        "gcal": (gcal_identify, gcal_calibrate),
        "gcal-gtsam": (gcal_identify, lambda c: gcal_calibrate(c, "gtsam")),
        "numpy-schur": (numpy_schur.identify, numpy_schur.calibrate),
        "analytic": (paper_analytic.identify, paper_analytic.calibrate),
        "scipy": (scipy_sparse.identify, scipy_sparse.calibrate),
        "paper-batched": (lambda c: paper_route.identify(c, batched=True),
                          lambda c: paper_route.calibrate(c, batched=True)),
        "paper": (paper_route.identify, paper_route.calibrate),
    }


def gcal_calibrate(case):
    return _routes()["gcal"][1](case)


def gcal_identify(case):
    return _routes()["gcal"][0](case)


def _max_diff(a, b, mask):
    return float(np.abs(a - b)[mask].max())


def check_agreement(methods, n=CHECK_SIZE, routes=ROUTE_NAMES):
    """All routes on the exact campaign of ``n`` configurations: same parameters freed, same estimate to 1e-8."""
    from benchmarks.common import make_case
    table = _routes()
    rows = []
    for method in methods:
        case = make_case(method, n, noisy=False)
        ref = gcal_calibrate(case)
        for name in routes:
            if name == "gcal":
                continue
            res = table[name][1](case)
            same_set = bool(np.array_equal(res.identifiable, ref.identifiable))
            diff = _max_diff(res.estimate, ref.estimate, ref.identifiable)
            rows.append({"method": method, "n": n, "route": name, "same_parameters": same_set,
                         "max_diff_to_gcal": diff, "gcal_max_diff_to_truth": _max_diff(ref.estimate, case.truth,
                                                                                        ref.identifiable)})
            if not same_set or not diff <= AGREEMENT:
                raise SystemExit(f"{name} disagrees with gcal on exact data ({method}, n={n}): "
                                 f"same parameters {same_set}, max difference {diff:.2e}")
    return rows


def worker(method, n, routes):
    """One method and size in this process: ``{route: {identify_s, identify_mb, …}}`` as a JSON line on stdout."""
    from threadpoolctl import threadpool_limits

    from benchmarks.common import make_case, timed
    threadpool_limits(1, user_api="blas")
    table = _routes()
    case = make_case(method, n)
    row = {"method": method, "n": n}
    estimates = {}
    for name in routes:
        if n > LARGEST.get(name, math.inf):
            continue
        identify, calibrate_fn = table[name]
        ident = timed(lambda: identify(case))
        cal = timed(lambda: calibrate_fn(case))
        row[name] = {"identify_s": ident.seconds, "identify_mb": ident.peak_mb, "rank": ident.value.rank,
                     "calibrate_s": cal.seconds, "calibrate_mb": cal.peak_mb,
                     "identify_cpu_s": ident.cpu_seconds, "calibrate_cpu_s": cal.cpu_seconds,
                     "iterations": cal.value.iterations, "load": os.getloadavg()[0]}
        estimates[name] = (cal.value.estimate, cal.value.identifiable)
        print(f"  {method:9s} {n:6d} {name:13s} identify {ident.seconds:8.3f} s {ident.peak_mb:7.1f} MB   "
              f"calibrate {cal.seconds:8.3f} s (CPU {cal.cpu_seconds:.3f} s) {cal.peak_mb:7.1f} MB  "
              f"{cal.value.iterations:3d} it   "
              f"load {row[name]['load']:.2f}", file=sys.stderr, flush=True)
    if "gcal" in estimates:
        g, free = estimates["gcal"]
        row["diff_to_gcal"] = {name: _max_diff(e, g, free) for name, (e, _) in estimates.items() if name != "gcal"}
    print(json.dumps(row), flush=True)


def run(methods, sizes, routes):
    """Every method and size, each in a fresh process."""
    results = []
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    for method in methods:
        for n in sizes:
            out = subprocess.run([sys.executable, "-m", "benchmarks.run", "--worker", method, str(n),
                                  "--routes", ",".join(routes)], env=env, stdout=subprocess.PIPE, text=True,
                                 check=True)
            results.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return results


# --- tables -------------------------------------------------------------------------------------

def number_text(x, digits=3):
    if x is None:
        return "—"
    return f"{x:.{digits}f}" if abs(x) < 100 else f"{x:.0f}"


def _ratio(row, name, key, over="gcal"):
    if name not in row or over not in row:
        return None
    return row[name][key] / row[over][key]


def table(results, phase, routes):
    """Markdown table of one phase ("identify" or "calibrate")."""
    s, mb = f"{phase}_s", f"{phase}_mb"
    head = ["method", "n"]
    for name in routes:
        head += [f"{name} s", f"{name} MB"] + (["it"] if phase == "calibrate" else [])
        if name != "gcal":
            head.append(f"{name}/gcal")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in results:
        cells = [row["method"], str(row["n"])]
        for name in routes:
            r = row.get(name)
            if r is None:
                cells += ["—", "—"] + ["—"] * ((phase == "calibrate") + (name != "gcal"))
                continue
            cells += [number_text(r[s]), number_text(r[mb], 1)] + ([str(r["iterations"])] if phase == "calibrate" else [])
            if name != "gcal":
                cells.append(number_text(_ratio(row, name, s), 2) + "×")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets(results):
    """``[(target, measured, pass)]`` for the targets this run measured."""
    out = []
    by = {(r["method"], r["n"]): r for r in results}
    for method in sorted({r["method"] for r in results}):
        for n, least in TARGETS["analytic_ratio"].items():
            r = by.get((method, n))
            ratio = r and _ratio(r, "analytic", "calibrate_s")
            if ratio is not None:
                out.append((f"{method}, {n}: calibrate ≥ {least}× the speed of the analytic legs-exact route "
                            "(its time / gcal's)", f"{ratio:.2f}×", ratio >= least))
        rows = [r for r in results if r["method"] == method and "numpy-schur" in r and "gcal" in r]
        if rows:
            worst = max(rows, key=lambda r: _ratio(r, "gcal", "calibrate_s", over="numpy-schur"))
            ratio = _ratio(worst, "gcal", "calibrate_s", over="numpy-schur")
            out.append((f"{method}: calibrate within {TARGETS['schur_ratio']}× of the numpy Schur route at every size",
                        f"worst gcal/numpy-schur {ratio:.2f}× at n={worst['n']}", ratio <= TARGETS["schur_ratio"]))
        small, large = by.get((method, 1000)), by.get((method, 100000))
        if small and large and "gcal" in small and "gcal" in large:
            growth = (large["gcal"]["calibrate_s"] / 100000) / (small["gcal"]["calibrate_s"] / 1000)
            out.append((f"{method}: calibrate time per configuration at 100000 ≤ "
                        f"{TARGETS['growth_per_configuration']}× that at 1000", f"{growth:.2f}×",
                        growth <= TARGETS["growth_per_configuration"]))
        if small and "gcal" in small:
            t = small["gcal"]["calibrate_s"]
            out.append((f"{method}, 1000: calibrate < {TARGETS['calibrate_1000_seconds']} s", f"{t:.3f} s",
                        t < TARGETS["calibrate_1000_seconds"]))
        if large and "gcal" in large:
            t, mb = large["gcal"]["calibrate_s"], large["gcal"]["calibrate_mb"]
            out.append((f"{method}, 100000: calibrate < {TARGETS['calibrate_100000_seconds']:g} s and "
                        f"< {TARGETS['calibrate_100000_mb']:g} MB", f"{t:.2f} s, {mb:.0f} MB",
                        t < TARGETS["calibrate_100000_seconds"] and mb < TARGETS["calibrate_100000_mb"]))
            t = large["gcal"]["identify_s"]
            out.append((f"{method}, 100000: identify < {TARGETS['identify_100000_seconds']:g} s", f"{t:.2f} s",
                        t < TARGETS["identify_100000_seconds"]))
    return out


def on_clock(results, clock):
    """``results`` with the times of ``clock`` (``"wall"`` or ``"cpu"``) in the ``*_s`` fields the tables read."""
    if clock == "wall":
        return results
    out = []
    for row in results:
        row = dict(row)
        for name in ROUTE_NAMES:
            if name in row:
                r = row[name] = dict(row[name])
                r["identify_s"], r["calibrate_s"] = r["identify_cpu_s"], r["calibrate_cpu_s"]
        out.append(row)
    return out


def report(results, agreement, routes, seconds, clock="wall"):
    import scipy
    results = on_clock(results, clock)
    what = ("wall time" if clock == "wall" else
            "CPU time of the benchmarking process (what other processes on the cores do not inflate as much)")
    parts = [f"Machine: {platform.machine()}, {platform_cores()} cores, Python {platform.python_version()}, "
             f"numpy {np.__version__}, scipy {scipy.__version__}, gtsam {version('gtsam')}; BLAS one thread; "
             f"total run {seconds:.0f} s. Times: best {what} over the repeats.",
             f"1-minute load average after each route and size: {load_range(results)} (this run alone keeps it "
             "near 1; more means other processes shared the 2 cores).", ""]
    if agreement:
        parts += ["Agreement on exact data (all routes, same parameters freed):", "",
                  "| method | n | route | same parameters | max abs. difference to gcal "
                  "| gcal's max abs. difference to the truth |",
                  "|---|---|---|---|---|---|"]
        for a in agreement:
            parts.append(f"| {a['method']} | {a['n']} | {a['route']} | {a['same_parameters']} | "
                         f"{a['max_diff_to_gcal']:.1e} | {a['gcal_max_diff_to_truth']:.1e} |")
    parts += ["", "Identify (s, peak MB above the start, ratios = route time / gcal time):", "",
              table(results, "identify", routes), "",
              "Calibrate (s, peak MB, iterations = LM iterations or Jacobian evaluations):", "",
              table(results, "calibrate", routes), ""]
    diffs = [r for r in results if r.get("diff_to_gcal")]
    others = [n for n in routes if n != "gcal"]
    if diffs:
        parts += ["Estimates on the noisy campaigns, max abs. difference to gcal over the identifiable parameters "
                  "(gcal-gtsam, numpy-schur and scipy solve the same problem; analytic and paper treat the legs "
                  "as exact):", "",
                  "| method | n | " + " | ".join(others) + " |", "|---|---|" + "---|" * len(others)]
        for r in diffs:
            d = r["diff_to_gcal"]
            parts.append(f"| {r['method']} | {r['n']} | " + " | ".join(f"{d[n]:.1e}" if n in d else "—"
                                                                      for n in others) + " |")
        parts.append("")
    parts += ["Targets:", "", "| target | measured | |", "|---|---|---|"]
    for name, value, ok in targets(results):
        parts.append(f"| {name} | {value} | {'pass' if ok else 'FAIL'} |")
    return "\n".join(parts)


def load_range(results):
    loads = [r[name]["load"] for r in results for name in ROUTE_NAMES if name in r]
    return f"{min(loads):.2f}–{max(loads):.2f}" if loads else "—"


def platform_cores():
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"sizes {', '.join(map(str, QUICK_SIZES))} only")
    ap.add_argument("--sizes", type=lambda s: tuple(int(x) for x in s.split(",")), help="e.g. 100,1000")
    ap.add_argument("--methods", type=lambda s: tuple(s.split(",")), default=("position", "encoders"),
                    help="position,encoders")
    ap.add_argument("--routes", type=lambda s: tuple(s.split(",")), default=ROUTE_NAMES, help=",".join(ROUTE_NAMES))
    ap.add_argument("--no-check", action="store_true", help="skip the agreement check on exact data")
    ap.add_argument("--json", type=Path, help="also write the raw numbers here")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="the time the tables and targets use: wall (default) or this process's CPU time")
    ap.add_argument("--process", action="store_true",
                    help="also time `gcal calibrate` as a whole process at the sizes among 1000,100000, beside the "
                         "import floor and the same calibration in-process (benchmarks/process.py)")
    ap.add_argument("--worker", nargs=2, metavar=("METHOD", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    unknown = [r for r in args.routes if r not in ROUTE_NAMES] + [m for m in args.methods
                                                                   if m not in ("position", "encoders")]
    if unknown:
        ap.error(f"unknown route or method: {', '.join(unknown)}")
    if args.worker:
        worker(args.worker[0], int(args.worker[1]), args.routes)
        return
    sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)
    start = time.perf_counter()
    if not args.no_check:
        from threadpoolctl import threadpool_limits
        with threadpool_limits(1, user_api="blas"):
            agreement = check_agreement(args.methods, routes=args.routes)
    else:
        agreement = []
    results = run(args.methods, sizes, args.routes)
    whole = [n for n in sizes if n in (1000, 100000)] if args.process else []
    if whole:
        from benchmarks import process
        processes = process.measure(whole, repeats=3)
    seconds = time.perf_counter() - start
    print(report(results, agreement, args.routes, seconds, args.clock))
    if whole:
        print("\n`gcal calibrate` as a process (position campaign, `--frame base`):\n\n" + process.report(processes))
    if args.json:
        args.json.write_text(json.dumps({"agreement": agreement, "results": results, "seconds": seconds}, indent=1))


if __name__ == "__main__":
    main()
