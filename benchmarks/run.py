"""Run every benchmark of issue 4 and print the tables: ``python -m benchmarks.run [--quick]``.

For each method (position; encoders, angle θ1 of U-joint 1) and size, the
same campaign goes through gcal and the two baselines:

- identify: on the campaign at the nominal robot (poses by DKM, then the QR
  analysis). gcal: ``identify_problem(problem, initial_state(problem))``.
- calibrate: the full estimate. gcal: ``calibrate(problem)`` (identifiability
  of the design, LM, covariance); the baselines: their identify, their fit,
  their covariance.

Times are the best of 2 to 5 repeats (until 2 s is spent; one run above 10 s);
memory is the peak resident memory above the resident set before the call
(``VmHWM``, reset between calls). Every ratio is baseline time / gcal time,
measured in the same run on the same data. Before timing, :func:`check_agreement`
runs all routes on exact data and stops if they do not agree to 1e-8 m.
"""
import argparse
import json
import math
import os
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import scipy

from benchmarks import paper_route, scipy_sparse
from benchmarks.common import SPECS, make_case, resident_mb, timed
from gcal.calibrate import calibrate
from gcal.graph import initial_state
from gcal.identify import identify_problem
from gcal.paper import identify_method
from gcal.robot import TABLE_1

SIZES = (50, 200, 1000, 5000, 20000)
QUICK_SIZES = (50, 200, 1000)
# The paper's route, one DKM solve per configuration, costs about 40 ms per configuration
# and calibration (40 s at 1000 configurations): it runs up to 1000 configurations, where
# the 30x target is judged. Its batched variant runs up to 5000.
PAPER_MAX = 1000
PAPER_BATCHED_MAX = 5000
AGREEMENT = 1e-8          # m (and rad): the estimates must agree this well on exact data
CHECK_SIZE = 200

TARGETS = {
    "position_1000_seconds": 0.5,
    "identify_20000_seconds": 5.0,
    "identify_20000_mb": 2048.0,
    "paper_ratio_1000": 30.0,
    "growth_1000_5000": 6.0,
}


def gcal_identify(case):
    p = case.problem
    return identify_problem(p, initial_state(p), method=case.spec.describe())


def gcal_calibrate(case):
    return calibrate(case.problem, method=case.spec.describe())


ROUTES = {
    # name: (identify, calibrate, largest size)
    "gcal": (gcal_identify, gcal_calibrate, math.inf),
    "scipy": (scipy_sparse.identify, scipy_sparse.calibrate, math.inf),
    "paper": (paper_route.identify, paper_route.calibrate, PAPER_MAX),
    "paper-batched": (lambda c: paper_route.identify(c, batched=True),
                      lambda c: paper_route.calibrate(c, batched=True), PAPER_BATCHED_MAX),
}


def _max_diff(a, b, mask):
    return float(np.abs(a - b)[mask].max())


def check_agreement(methods, n=CHECK_SIZE, routes=tuple(ROUTES)):
    """All routes on the exact campaign of ``n`` configurations: same parameters freed, same estimate to 1e-8."""
    rows = []
    for method in methods:
        case = make_case(method, n, noisy=False)
        ref = gcal_calibrate(case)
        for name in routes:
            if name == "gcal":
                continue
            res = ROUTES[name][1](case)
            same_set = bool(np.array_equal(res.identifiable, ref.identifiable))
            diff = _max_diff(res.estimate, ref.estimate, ref.identifiable)
            rows.append({"method": method, "n": n, "route": name, "same_parameters": same_set,
                         "max_diff_to_gcal": diff, "gcal_max_diff_to_truth": _max_diff(ref.estimate, case.truth,
                                                                                        ref.identifiable)})
            if not same_set or not diff <= AGREEMENT:
                raise SystemExit(f"{name} disagrees with gcal on exact data ({method}, n={n}): "
                                 f"same parameters {same_set}, max difference {diff:.2e}")
    return rows


def run(methods, sizes, routes, log=print):
    results = []
    for method in methods:
        for n in sizes:
            case = make_case(method, n)
            row = {"method": method, "n": n}
            estimates = {}
            for name in routes:
                identify, calibrate_fn, largest = ROUTES[name]
                if n > largest:
                    continue
                ident = timed(lambda: identify(case))
                cal = timed(lambda: calibrate_fn(case))
                row[name] = {"identify_s": ident.seconds, "identify_mb": ident.peak_mb, "rank": ident.value.rank,
                             "calibrate_s": cal.seconds, "calibrate_mb": cal.peak_mb,
                             "iterations": cal.value.iterations}
                estimates[name] = (cal.value.estimate, cal.value.identifiable)
                row[name]["load"] = os.getloadavg()[0]
                log(f"  {method:9s} {n:6d} {name:14s} identify {ident.seconds:8.3f} s {ident.peak_mb:7.1f} MB   "
                    f"calibrate {cal.seconds:8.3f} s {cal.peak_mb:7.1f} MB  {cal.value.iterations:3d} it   "
                    f"load {row[name]['load']:.2f}")
            if "gcal" in estimates:
                g, free = estimates["gcal"]
                row["diff_to_gcal"] = {name: _max_diff(e, g, free)
                                       for name, (e, _) in estimates.items() if name != "gcal"}
            results.append(row)
    return results


def identify_method_20000(methods):
    out = {}
    for method in methods:
        m = timed(lambda: identify_method(TABLE_1, SPECS[method], 20000), max_repeats=1)
        out[method] = {"seconds": m.seconds, "mb": m.peak_mb, "rank": m.value.rank}
    return out


# --- tables -------------------------------------------------------------------------------------

def _fmt(x, digits=3):
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    return f"{x:.{digits}f}" if abs(x) < 100 else f"{x:.0f}"


def _ratio(row, name, key):
    if name not in row or "gcal" not in row:
        return None
    return row[name][key] / row["gcal"][key]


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
                cells += ["skipped", "—"] + ["—"] * ((phase == "calibrate") + (name != "gcal"))
                continue
            cells += [_fmt(r[s]), _fmt(r[mb], 1)] + ([str(r["iterations"])] if phase == "calibrate" else [])
            if name != "gcal":
                cells.append(_fmt(_ratio(row, name, s), 1) + "×")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def growth(results, route="gcal", phase="calibrate"):
    out = {}
    for method in sorted({r["method"] for r in results}):
        t = {r["n"]: r[route][f"{phase}_s"] for r in results if r["method"] == method and route in r}
        if 1000 in t and 5000 in t:
            out[method] = t[5000] / t[1000]
    return out


def targets(results, ident20k):
    """``[(target, measured, pass)]`` for the targets of issue 4 that this run measured."""
    out = []
    by = {(r["method"], r["n"]): r for r in results}
    r = by.get(("position", 1000))
    if r and "gcal" in r:
        t = r["gcal"]["calibrate_s"]
        out.append(("position, 1000 configurations: full calibrate < 0.5 s", f"{t:.3f} s",
                    t < TARGETS["position_1000_seconds"]))
    for method in sorted({r["method"] for r in results}):
        r = by.get((method, 20000))
        if r and "gcal" in r:
            t, mb = r["gcal"]["identify_s"], r["gcal"]["identify_mb"]
            out.append((f"{method}, 20000 configurations: identify < 5 s and < 2 GB", f"{t:.3f} s, {mb:.0f} MB",
                        t < TARGETS["identify_20000_seconds"] and mb < TARGETS["identify_20000_mb"]))
        if method in ident20k:
            m = ident20k[method]
            out.append((f"{method}, 20000 configurations: identify_method (simulation + identify) < 5 s and < 2 GB",
                        f"{m['seconds']:.3f} s, {m['mb']:.0f} MB",
                        m["seconds"] < TARGETS["identify_20000_seconds"] and m["mb"] < TARGETS["identify_20000_mb"]))
        rows = [r for r in results if r["method"] == method and "scipy" in r and "gcal" in r]
        if rows:
            worst = min(rows, key=lambda r: _ratio(r, "scipy", "calibrate_s"))
            ratio = _ratio(worst, "scipy", "calibrate_s")
            out.append((f"{method}: calibrate no slower than scipy sparse at every size",
                        f"worst scipy/gcal {ratio:.2f}× at n={worst['n']}", ratio >= 1.0))
        r = by.get((method, 1000))
        for name, label in (("paper", "paper's route (DKM per configuration)"),
                            ("paper-batched", "paper's route with batched DKM (stronger than the issue's baseline)")):
            if r and name in r and "gcal" in r:
                ratio = _ratio(r, name, "calibrate_s")
                out.append((f"{method}, 1000 configurations: calibrate ≥ 30× faster than the {label}",
                            f"{ratio:.1f}×", ratio >= TARGETS["paper_ratio_1000"]))
        for phase in ("calibrate", "identify"):
            g = growth(results, phase=phase).get(method)
            if g is not None:
                out.append((f"{method}: {phase} time 1000 → 5000 configurations ≤ 6×", f"{g:.2f}×",
                            g <= TARGETS["growth_1000_5000"]))
    return out


def report(results, agreement, ident20k, routes, seconds, resting_mb):
    parts = [f"Machine: {platform.machine()}, {platform_cores()} cores, Python {platform.python_version()}, "
             f"numpy {np.__version__}, scipy {scipy.__version__}, gtsam {version('gtsam')}; "
             f"resident memory of the process at rest {resting_mb:.0f} MB; total run {seconds:.0f} s.",
             f"1-minute load average after each route and size: {load_range(results)} (this run alone keeps it "
             "near 1-1.4; more means another process shared the 2 cores).", ""]
    parts += ["Agreement on exact data (all routes, same parameters freed):", "",
              "| method | n | route | same parameters | max abs. difference to gcal "
              "| gcal's max abs. difference to the truth |",
              "|---|---|---|---|---|---|"]
    for a in agreement:
        parts.append(f"| {a['method']} | {a['n']} | {a['route']} | {a['same_parameters']} | "
                     f"{a['max_diff_to_gcal']:.1e} | {a['gcal_max_diff_to_truth']:.1e} |")
    parts += ["", "Identify (s, peak MB above the start, ratios = baseline time / gcal time):", "",
              table(results, "identify", routes), "",
              "Calibrate (s, peak MB, iterations = LM iterations or Jacobian evaluations):", "",
              table(results, "calibrate", routes), ""]
    diffs = [r for r in results if r.get("diff_to_gcal")]
    if diffs:
        parts += ["Estimates on the noisy campaigns, max abs. difference to gcal over the identifiable parameters "
                  "(scipy solves the same problem; the paper's route treats the legs as exact):", "",
                  "| method | n | " + " | ".join(n for n in routes if n != "gcal") + " |",
                  "|---|---|" + "---|" * (len(routes) - 1)]
        for r in diffs:
            d = r["diff_to_gcal"]
            cells = [f"{d[n]:.1e}" if n in d else "—" for n in routes if n != "gcal"]
            parts.append(f"| {r['method']} | {r['n']} | " + " | ".join(cells) + " |")
        parts.append("")
    for phase in ("identify", "calibrate"):
        g = growth(results, phase=phase)
        if g:
            parts.append(f"gcal {phase} growth 1000 → 5000: " + ", ".join(f"{m} {v:.2f}×" for m, v in g.items()))
    parts += ["", "Targets (issue 4):", "", "| target | measured | |", "|---|---|---|"]
    for name, value, ok in targets(results, ident20k):
        parts.append(f"| {name} | {value} | {'pass' if ok else 'FAIL'} |")
    return "\n".join(parts)


def load_range(results):
    loads = [r[name]["load"] for r in results for name in ROUTES if name in r]
    return f"{min(loads):.2f}–{max(loads):.2f}" if loads else "—"


def platform_cores():
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="sizes 50, 200, 1000 only")
    ap.add_argument("--sizes", type=lambda s: tuple(int(x) for x in s.split(",")), help="e.g. 50,1000")
    ap.add_argument("--methods", type=lambda s: tuple(s.split(",")), default=tuple(SPECS), help="position,encoders")
    ap.add_argument("--routes", type=lambda s: tuple(s.split(",")), default=tuple(ROUTES),
                    help="gcal,scipy,paper,paper-batched")
    ap.add_argument("--no-check", action="store_true", help="skip the agreement check on exact data")
    ap.add_argument("--json", type=Path, help="also write the raw numbers here")
    args = ap.parse_args(argv)
    unknown = [r for r in args.routes if r not in ROUTES] + [m for m in args.methods if m not in SPECS]
    if unknown:
        ap.error(f"unknown route or method: {', '.join(unknown)}")
    sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)
    start, resting = time.perf_counter(), resident_mb()
    agreement = [] if args.no_check else check_agreement(args.methods, routes=args.routes)
    log = lambda s: print(s, file=sys.stderr, flush=True)   # progress on stderr, tables on stdout
    results = run(args.methods, sizes, args.routes, log=log)
    ident20k = identify_method_20000(args.methods) if 20000 in sizes and "gcal" in args.routes else {}
    seconds = time.perf_counter() - start
    print(report(results, agreement, ident20k, args.routes, seconds, resting))
    if args.json:
        args.json.write_text(json.dumps({"agreement": agreement, "results": results, "identify_method_20000": ident20k,
                                         "seconds": seconds}, indent=1))


if __name__ == "__main__":
    main()
