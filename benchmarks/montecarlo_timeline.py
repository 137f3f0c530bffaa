"""Where the time of ``gcal montecarlo --method position`` goes, from a log of every trial.

    OPENBLAS_NUM_THREADS=1 python -m benchmarks.montecarlo_timeline --trials 200 --workers 2

Runs the command in this process (``gcal.cli.main``) with each trial's start
and end time and CPU logged by the process that ran it, and prints: the time
of the imports, of the first trial's start and the last one's end, per
process the trials and their CPU, the idle worker time between the first
trial's start and the last one's end, the median gap between two trials of
one worker, and the CPU of this process (imports, handing out tasks,
collecting results) and of its workers.
"""
import argparse
import contextlib
import io
import os
import resource
import statistics
import tempfile
import time


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    start = time.perf_counter()
    import gcal.api  # noqa: F401  (what the command imports before its first trial)
    import gcal.cli
    import gcal.planning.monte_carlo as montecarlo
    imported = time.perf_counter() - start
    tmp = tempfile.TemporaryDirectory()
    log = os.path.join(tmp.name, "trials.txt")
    trial = montecarlo._trial

    def logged(index, **common):
        t, cpu = time.perf_counter(), time.process_time()
        result = trial(index, **common)
        with open(log, "a") as f:
            f.write(f"{os.getpid()} {t - start} {time.perf_counter() - start} {time.process_time() - cpu}\n")
        return result

    montecarlo._trial = logged      # forked workers inherit the patched module
    with contextlib.redirect_stdout(io.StringIO()):
        gcal.cli.main(["montecarlo", "--method", "position", "--trials", str(args.trials),
                       "--workers", str(args.workers)])
    done = time.perf_counter() - start
    with open(log) as f:
        rows = [(pid, float(a), float(b), float(c)) for pid, a, b, c in (line.split() for line in f)]
    tmp.cleanup()
    first, last = min(r[1] for r in rows), max(r[2] for r in rows)
    print(f"--workers {args.workers}, {args.trials} trials, load average {os.getloadavg()[0]:.2f}: imports "
          f"{imported:.3f} s, first trial starts {first:.3f} s, last ends {last:.3f} s, command done {done:.3f} s")
    gaps = []
    for pid in sorted({r[0] for r in rows}):
        mine = sorted(r[1:] for r in rows if r[0] == pid)
        gaps += [b[0] - a[1] for a, b in zip(mine, mine[1:])]
        print(f"  process {pid}: {len(mine)} trials, CPU in them {sum(r[2] for r in mine):.3f} s")
    busy = sum(r[2] - r[1] for r in rows)
    workers = len({r[0] for r in rows})
    print(f"  idle worker time between the first start and the last end: {workers * (last - first) - busy:.3f} s "
          f"of {workers * (last - first):.3f} s; median gap between two trials of one worker: "
          f"{1000 * statistics.median(gaps) if gaps else 0:.1f} ms")
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"  CPU of this process {own.ru_utime + own.ru_stime:.3f} s, of its workers "
          f"{children.ru_utime + children.ru_stime:.3f} s")


if __name__ == "__main__":
    main()
