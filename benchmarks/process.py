"""What a user waits for: ``gcal calibrate`` as a whole process, beside the same work in-process.

``python -m benchmarks.process [--sizes 1000,100000] [--repeats 3]``

For each size the benchmark campaign (:func:`benchmarks.common.make_case`,
position, seed 0) is written to a CSV file, then measured in one run:

- **floor**: ``python -c "import numpy, gtsam"``, the start-up no gcal command can go below;
- **process**: ``python -m gcal calibrate --data FILE --frame base --out r.json``, wall and CPU time of the
  process;
- **read**: :func:`gcal.io.campaign.read_campaign` of the file, in-process, against ``numpy.loadtxt`` of it;
- **in-process**: the calibration the command runs (:meth:`gcal.api.CalibrationSetup.run` on the file's
  campaign, the same options), best of the repeats, in a fresh process with everything imported.

Before timing, gcal's modules are compiled to bytecode (``compileall``, as
``pip install`` does for an installed package): with
``PYTHONDONTWRITEBYTECODE`` set, or an editable install in a read-only tree,
every process would otherwise compile all of gcal from source (about
0.3 s of CPU on this machine), while numpy and GTSAM, installed by pip,
load compiled. Every process gets ``OPENBLAS_NUM_THREADS=1``. Processes are timed best of
``--repeats`` (the machine is shared; the best is the least disturbed); the
in-process times are best of 2–5 calls (:func:`benchmarks.common.timed`).
The ratios are taken within this one run.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGETS = {"process_1000": 1.5,      # process / (floor + in-process calibrate), at 1000, at most
           "process_100000": 1.15,   # process / in-process calibrate, at 100000, at most
           "read_100000_seconds": 0.3}
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


def best_run(argv, repeats: int, cwd) -> tuple[float, float]:
    """Best wall time and best CPU time (user + system) of ``argv`` run as a process ``repeats`` times.

    The command must exit 0 or 3 (a result written, trusted or not).
    """
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        done = subprocess.run(argv, cwd=cwd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        elapsed = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode not in (0, 3):
            raise SystemExit(f"{' '.join(map(str, argv))} failed ({done.returncode}): {done.stderr.strip()}")
        best = min(best, elapsed)
        best_cpu = min(best_cpu, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return best, best_cpu


def write_campaign_file(n: int, directory: Path) -> Path:
    from benchmarks.common import make_case
    from gcal.io.campaign import write_campaign
    path = directory / f"position_{n}.csv"
    write_campaign(make_case("position", n).problem.campaign, path)
    return path


def in_process(path: str) -> dict:
    """In this process: the read against numpy.loadtxt, and the calibration of the command (``--frame base``)."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from benchmarks.common import timed
    from gcal.api import setup_calibration
    from gcal.io.campaign import read_campaign
    threadpool_limits(1, user_api="blas")
    read = timed(lambda: read_campaign(path))
    loadtxt = timed(lambda: np.loadtxt(path, delimiter=",", skiprows=1))
    setup = setup_calibration(read.value, None, frame="base")
    run = timed(setup.run)
    return {"read_s": read.seconds, "loadtxt_s": loadtxt.seconds, "calibrate_s": run.seconds,
            "calibrate_cpu_s": run.cpu_seconds, "calibrate_mb": run.peak_mb}


def compile_gcal() -> None:
    """Bytecode for gcal's modules beside their sources, as ``pip install`` writes for an installed package."""
    import gcal
    import gcal.factors
    for package in (gcal, gcal.factors):
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(Path(package.__file__).parent)], env=ENV,
                       stdout=subprocess.DEVNULL, check=True)


def measure(sizes, repeats: int) -> list[dict]:
    compile_gcal()
    rows = []
    with tempfile.TemporaryDirectory(prefix="gcal-bench-") as tmp:
        tmp = Path(tmp)
        for n in sizes:
            path = write_campaign_file(n, tmp)
            print(f"  {n}: campaign written", file=sys.stderr, flush=True)
            inner = subprocess.run([sys.executable, "-m", "benchmarks.process", "--in-process", str(path)], env=ENV,
                                   stdout=subprocess.PIPE, text=True, check=True)
            row = {"n": n, **json.loads(inner.stdout.strip().splitlines()[-1])}
            row["floor_s"], row["floor_cpu_s"] = best_run([sys.executable, "-c", "import numpy, gtsam"],
                                                          max(repeats, 3), tmp)
            row["process_s"], row["process_cpu_s"] = best_run(
                [sys.executable, "-m", "gcal", "calibrate", "--data", str(path), "--frame", "base", "--out", "r.json"],
                repeats, tmp)
            row["load"] = os.getloadavg()[0]
            print(f"  {n}: {row}", file=sys.stderr, flush=True)
            rows.append(row)
    return rows


def report(rows) -> str:
    lines = ["Wall time (CPU time in brackets), seconds; ratios of wall times (of CPU times in brackets).", "",
             "| n | floor | process | in-process calibrate | MB | process / (floor + calibrate) "
             "| process / calibrate | read | numpy.loadtxt | read / loadtxt | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ratio = r["process_s"] / (r["floor_s"] + r["calibrate_s"])
        ratio_cpu = r["process_cpu_s"] / (r["floor_cpu_s"] + r["calibrate_cpu_s"])
        lines.append(f"| {r['n']} | {r['floor_s']:.3f} ({r['floor_cpu_s']:.3f}) | {r['process_s']:.3f} "
                     f"({r['process_cpu_s']:.3f}) | {r['calibrate_s']:.3f} ({r['calibrate_cpu_s']:.3f}) | "
                     f"{r['calibrate_mb']:.0f} | {ratio:.2f}× ({ratio_cpu:.2f}×) | "
                     f"{r['process_s'] / r['calibrate_s']:.2f}× ({r['process_cpu_s'] / r['calibrate_cpu_s']:.2f}×) | "
                     f"{r['read_s']:.3f} | {r['loadtxt_s']:.3f} | {r['read_s'] / r['loadtxt_s']:.2f}× | "
                     f"{r['load']:.2f} |")
    lines += ["", "| target | measured | |", "|---|---|---|"]
    for r in rows:
        if r["n"] == 1000:
            ratio = r["process_s"] / (r["floor_s"] + r["calibrate_s"])
            lines.append(f"| process at 1000 ≤ {TARGETS['process_1000']}× (floor + in-process calibrate) | "
                         f"{ratio:.2f}× | {'pass' if ratio <= TARGETS['process_1000'] else 'FAIL'} |")
        if r["n"] == 100000:
            ratio = r["process_s"] / r["calibrate_s"]
            lines.append(f"| process at 100000 ≤ {TARGETS['process_100000']}× in-process calibrate | {ratio:.2f}× | "
                         f"{'pass' if ratio <= TARGETS['process_100000'] else 'FAIL'} |")
            t = r["read_s"]
            lines.append(f"| reading 100000 rows ≤ {TARGETS['read_100000_seconds']} s | {t:.3f} s "
                         f"({t / r['loadtxt_s']:.2f}× numpy.loadtxt) | "
                         f"{'pass' if t <= TARGETS['read_100000_seconds'] else 'FAIL'} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=lambda s: tuple(int(x) for x in s.split(",")), default=(1000, 100000))
    ap.add_argument("--repeats", type=int, default=3, help="runs of each process (the best is kept)")
    ap.add_argument("--json", type=Path, help="also write the raw numbers here")
    ap.add_argument("--in-process", metavar="CSV", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.in_process:
        print(json.dumps(in_process(args.in_process)))
        return
    rows = measure(args.sizes, args.repeats)
    print(report(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
