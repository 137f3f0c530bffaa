"""What the three routes share: the benchmark campaigns, the measured quantity, timing and memory.

Every route sees the same :class:`Case` (same robot, same campaign, same
noise model) and stops on the same tolerances (:data:`TOLERANCES`).
"""
import ctypes
import gc
import re
import time
from dataclasses import dataclass

import numpy as np

from gcal.factors.registry import geometry_vector
from gcal.factors._custom import wrap_angle
from gcal.factors.encoders import predict_ujoint_angles, residual_encoders
from gcal.factors.position import residual_position
from gcal.estimation.graph import Problem
from gcal.model.lie import base_frame
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import identify_method
from gcal.model.parameters import platform_slice
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign

SPECS = {
    "position": MethodSpec("position"),
    "encoders": MethodSpec("encoders", encoders=((1, 1),)),
}

# One stopping rule for all routes, in each solver's own terms:
# gcal's Settings() stops when a step changes the cost by less than 1e-10 of
# itself or no geometry parameter moves more than 1e-13; scipy's least_squares gets
# ftol = 1e-10 (relative cost decrease) and xtol = 1e-13 (step relative to |x|,
# and |x| is about 3 here); its gradient test is switched off (gtol None for
# "trf"; "lm" needs a number above machine epsilon, so 1e-15).
TOLERANCES = {"ftol": 1e-10, "xtol": 1e-13}
GTOL_LM = 1e-15


@dataclass(frozen=True)
class Case:
    """One benchmark campaign."""

    method: str              # key of SPECS
    spec: MethodSpec
    truth: np.ndarray        # (P,) true geometry, layout order
    problem: Problem         # nominal robot (TABLE_1), campaign, layout, Noise()
    noisy: bool              # measurements drawn with Noise(), or exact

    @property
    def n(self) -> int:
        return self.problem.campaign.n

    @property
    def layout(self):
        return self.problem.layout


def make_case(method: str, n: int, seed: int = 0, noisy: bool = True) -> Case:
    """The campaign of the usage example: a perturbed TABLE_1 robot measured at ``n`` random configurations.

    The truth perturbs the parameters found identifiable at 200 configurations
    (σ = 1 mm). The sampled poses depend on ``seed`` only, so the noisy and the
    exact campaign of one seed share their configurations.
    """
    spec = SPECS[method]
    ident = identify_method(TABLE_1, spec, 200)
    rng = np.random.default_rng(seed)
    true = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(true, spec, n, rng, noise=Noise() if noisy else None)
    return Case(method, spec, geometry_vector(true, spec.layout()), Problem(TABLE_1, campaign, spec.layout(), Noise()), noisy)


# --- the measured quantity, for the baselines ----------------------------------------------------

def measured(case: Case) -> np.ndarray:
    """``(n, m)``: positions (m) or encoder angles (rad) of the campaign."""
    c = case.problem.campaign
    if case.method == "position":
        return c.position
    return np.stack([c.encoders[:, leg - 1, j - 1] for leg, j in case.spec.encoders], axis=-1)


def predict(case: Case, g: np.ndarray, world_R_ee, world_t_ee) -> np.ndarray:
    """``(n, m)`` the measured quantity predicted at the poses with geometry ``g``."""
    if case.method == "position":
        return world_t_ee
    base = g[:18].reshape(6, 3)
    R0, _ = base_frame(base)
    out = []
    for leg, j in case.spec.encoders:
        theta = predict_ujoint_angles(world_R_ee, world_t_ee, base[leg - 1], g[platform_slice(leg - 1)], R0)
        out.append(theta[:, j - 1])
    return np.stack(out, axis=-1)


def measurement_error(case: Case, y_predicted: np.ndarray) -> np.ndarray:
    """Predicted − measured, angles wrapped to (−π, π]."""
    e = y_predicted - measured(case)
    return e if case.method == "position" else wrap_angle(e)


def measurement_residual(case: Case, world_R_ee, world_t_ee, g):
    """Error ``(n, m)``, ``H_pose (n, m, 6)`` and ``H_geom (n, m, P)`` from the factors' vectorised functions."""
    if case.method == "position":
        e, H_pose = residual_position(world_R_ee, world_t_ee, measured(case))
        return e, H_pose, np.zeros(e.shape + (case.layout.size,))
    return residual_encoders(world_R_ee, world_t_ee, g, case.layout, case.spec.encoders, measured(case))


def measurement_sigma(case: Case) -> float:
    return case.problem.noise.position if case.method == "position" else case.problem.noise.angle


# --- timing and memory -----------------------------------------------------------------------

try:
    _malloc_trim = ctypes.CDLL("libc.so.6").malloc_trim
except (OSError, AttributeError):      # not glibc
    _malloc_trim = None


def _status_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        return int(re.search(rf"^{field}:\s+(\d+)", f.read(), re.M).group(1))


def resident_mb() -> float:
    """Resident memory of this process now, MB."""
    return _status_kib("VmRSS") / 1024.0


@dataclass(frozen=True)
class Timing:
    seconds: float           # best wall time over the repeats
    peak_mb: float           # peak resident memory above the resident memory before the call, MB
    value: object            # what the call returned (last repeat)
    cpu_seconds: float = float("nan")   # best CPU time of this process over the repeats


def timed(fn, *, min_seconds: float = 2.0, max_repeats: int = 5, single_above: float = 10.0) -> Timing:
    """Best wall time and best CPU time of ``fn()`` over repeats, and its peak memory.

    Repeats until ``min_seconds`` are spent, at least twice (the first call
    pays for fresh memory pages), at most ``max_repeats`` times; a call longer
    than ``single_above`` seconds runs once.

    Peak memory is Linux's resident high-water mark (``VmHWM``) during the
    first call, reset through ``/proc/self/clear_refs``, minus the resident
    set before it: it counts numpy and GTSAM (C++) allocations alike. Memory
    that earlier calls freed is handed back first (``malloc_trim``), else a
    call reusing it would look free.
    """
    gc.collect()
    if _malloc_trim is not None:
        _malloc_trim(0)
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        before = _status_kib("VmRSS")
    except OSError:
        before = None
    best, cpu, spent, repeats, value = float("inf"), float("inf"), 0.0, 0, None
    while repeats < max_repeats and (repeats == 0 or spent < min_seconds
                                     or (repeats == 1 and best <= single_above)):
        start, start_cpu = time.perf_counter(), time.process_time()
        value = fn()
        elapsed = time.perf_counter() - start
        cpu = min(cpu, time.process_time() - start_cpu)
        best, spent, repeats = min(best, elapsed), spent + elapsed, repeats + 1
        if repeats == 1 and before is not None:
            peak = (_status_kib("VmHWM") - before) / 1024.0
    return Timing(best, peak if before is not None else float("nan"), value, cpu)
