"""Klipper's DELTA_CALIBRATE search against gcal's least squares on the same simulated probe heights.

The baseline, :func:`coordinate_descent`, follows the search as Klipper's
documentation and sources describe it (written here from that description):
every parameter starts with a trial step of 1 (mm or degree); in each round
each parameter in turn is moved up by its step, then down, and the first move
that lowers the error is kept and its step grows by 10 %; when neither does,
the parameter goes back and its step shrinks by 10 %. The search ends when
the steps sum to 1e-5 or less, or after 10000 rounds. The error is the sum of
the squared height errors (with DELTA_ANALYZE's distances, the heights
weighted as Klipper weights them).

The data: a printer drawn about Klipper's test printer (radius, angles,
endstops off by up to 0.5 mm or 0.5°, arms by up to 0.3 mm), probed at
Klipper's 7 default points of ``[delta_calibrate] radius`` and at 30 points
drawn uniformly in the same disc, heights with 20 µm noise; both fits start
from the nominal printer.

    OPENBLAS_NUM_THREADS=1 python -m benchmarks.klipper_descent [--seed S] [--repeat N]
"""
import argparse
import time

import numpy as np

from gcal.estimation.klipper_fit import Observations, fit_reduced, height_sse, residuals
from gcal.model.klipper_delta import BASIC, KlipperDelta, Unreachable
from gcal.planning.klipper_monte_carlo import disc_points, klipper_points as default_points  # noqa: F401 (the tests use both)

THRESHOLD = 1e-5          # the search ends when its steps sum to this or less
MAX_ROUNDS = 10_000
STEP_GROWTH, STEP_SHRINK = 1.1, 0.9
UNREACHABLE_ERROR = 1e13  # what the search scores a geometry the rods cannot close


def coordinate_descent(start: KlipperDelta, names, error):
    """Klipper's search over parameters ``names`` from ``start``; ``error(model)`` the quantity lowered.

    Returns ``(model, error, rounds, evaluations)``.
    """
    x = dict(zip(names, start.vector(names)))
    steps = dict.fromkeys(names, 1.0)
    count = [0]

    def score(values):
        count[0] += 1
        try:
            return error(start.with_vector(names, [values[n] for n in names]))
        except Unreachable:
            return UNREACHABLE_ERROR

    best = score(x)
    rounds = 0
    while sum(steps.values()) > THRESHOLD and rounds < MAX_ROUNDS:
        rounds += 1
        for name in names:
            here = x[name]
            for trial in (here + steps[name], here - steps[name]):
                x[name] = trial
                e = score(x)
                if e < best:
                    best = e
                    steps[name] *= STEP_GROWTH
                    break
            else:
                x[name] = here
                steps[name] *= STEP_SHRINK
    return start.with_vector(names, [x[n] for n in names]), best, rounds, count[0]


def simulated_case(seed: int, probe_radius: float = 50.0, noise: float = 0.020):
    """The nominal printer, the true one, and the heights (mm) with their stable positions (37, 3)."""
    rng = np.random.default_rng(seed)
    nominal = KlipperDelta(174.75, (210.0, 330.0, 90.0), (333.0,) * 3, (297.05,) * 3, (0.32 / 3200,) * 3)
    off = np.concatenate([rng.uniform(-0.5, 0.5, 6), rng.uniform(-0.3, 0.3, 3)])
    names = BASIC + ("arm_a", "arm_b", "arm_c")
    truth = nominal.with_vector(names, nominal.vector(names) + off)
    xy = np.vstack([default_points(probe_radius), disc_points(probe_radius, 30, rng)])
    stable = truth.stable_position(np.column_stack([xy, np.zeros(len(xy))]))
    heights = rng.normal(0.0, noise, len(xy))       # the bed is at z = 0; the probe reads with noise
    return nominal, truth, heights, stable


def compare(seed: int, repeat: int = 1) -> dict:
    """Both fits of the 6 parameters from the nominal printer: their height errors and times (best of ``repeat``)."""
    nominal, truth, heights, stable = simulated_case(seed)
    obs = Observations(heights=heights, height_stable=stable)

    def error(model):
        return height_sse(model, heights, stable)

    times = {"descent": [], "least-squares": []}
    for _ in range(repeat):
        t0 = time.perf_counter()
        model, best, rounds, evaluations = coordinate_descent(nominal, BASIC, error)
        times["descent"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fit = fit_reduced(nominal, obs, BASIC)
        times["least-squares"].append(time.perf_counter() - t0)
    r = residuals(fit.model, obs, BASIC, jacobian=False)
    return {"seed": seed, "descent_sse": best, "descent_rounds": rounds, "descent_evaluations": evaluations,
            "descent_time": min(times["descent"]), "lsq_sse": float(r @ r), "lsq_iterations": fit.iterations,
            "lsq_time": min(times["least-squares"]), "lsq_status": fit.status,
            "parameter_gap": float(np.max(np.abs(model.vector(BASIC) - fit.model.vector(BASIC))))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeat", type=int, default=1, help="time each fit this many times, keep the fastest")
    args = p.parse_args(argv)
    c = compare(args.seed, args.repeat)
    print(f"seed {c['seed']}: 37 heights (7 default points + 30 in the disc), 20 µm noise, 6 parameters")
    print(f"| fit | Σ squared height errors (mm²) | work | time (ms) |\n|---|---|---|---|")
    print(f"| coordinate descent | {c['descent_sse']:.9e} | {c['descent_rounds']} rounds, "
          f"{c['descent_evaluations']} evaluations | {1e3 * c['descent_time']:.1f} |")
    print(f"| least squares (LM) | {c['lsq_sse']:.9e} | {c['lsq_iterations']} iterations ({c['lsq_status']}) | "
          f"{1e3 * c['lsq_time']:.2f} |")
    print(f"speed-up {c['descent_time'] / c['lsq_time']:.0f}x; largest parameter difference "
          f"{c['parameter_gap']:.2e} (mm or °)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
