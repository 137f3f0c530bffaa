"""What the ``gcal`` commands share: limits, the memory check, progress bars, method options, JSON text."""
import json
import math
import os
import sys
from pathlib import Path

from gcal.errors import GcalInputError
from gcal.factors import reflectors
from gcal.io.files import read_input
from gcal.io.methods import MethodSpec

FRAME_CHOICES = ("estimate", "base")
MAX_TRIALS = 100_000    # montecarlo --trials
MAX_SEED = 2**63 - 1
MAX_ROBOT_ERROR = 0.05  # m or rad: simulate --length-error / --angle-error (beyond, the DKM has no start)
# Peak memory per configuration (bytes), from /usr/bin/time: identify 8 kB (2000–8000 configurations),
# simulate 1.2 kB (20000–80000), calibrate 45 kB (20000), with room to spare. --configs is refused when
# the estimate exceeds half of the memory available (a MemoryError must never happen half-way).
BYTES_PER_CONFIGURATION = {"identify": 20_000, "simulate": 4_000, "calibrate": 60_000, "montecarlo": 60_000}

# --model: Klipper's calibrations on a delta (gcal.cli.klipper_model), beside the general model.
MODEL_CHOICES = ("full", "klipper-basic", "klipper-extended")
MODEL_HELP = ("full: the general model of the robot file; klipper-basic: Klipper's DELTA_CALIBRATE parameters "
              "(delta_radius, angles a and b, three endstops) on the heights; klipper-extended: DELTA_ANALYZE's, "
              "with the three arm lengths, on the heights and distances; the rest of a delta robot file's geometry "
              "held at its values (default full)")


def check_memory(n: int, command: str) -> None:
    """Refuse ``n`` configurations whose estimated memory is over half of what is available."""
    need = n * BYTES_PER_CONFIGURATION[command]
    try:
        with open("/proc/meminfo") as f:
            avail = next(int(line.split()[1]) * 1024 for line in f if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError):
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if need > avail / 2:
        raise GcalInputError(f"--configs {n}: {command} would need about {need / 2**30:.1f} GB of memory, more than "
                             f"half of the {avail / 2**30:.1f} GB available; use at most "
                             f"{int(avail / 2 / BYTES_PER_CONFIGURATION[command])} configurations")



class _NoBar:
    """The bar when stderr is no terminal: it counts nothing and draws nothing (and tqdm, some 30 ms to
    import, is not loaded)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n=1):
        return None


def progress_bar(total=None, desc="", unit="it", delay=0.0):
    """A tqdm bar on a terminal; nothing at all when stderr is not one."""
    if not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, delay=delay, leave=False)


def spec_of(args, robot=None) -> MethodSpec:
    """The method of ``--method``, ``--locked``, ``--encoders``, ``--encoder-offsets`` and ``--reflectors``.

    For ``robot`` (default: the paper's six-leg robot): its legs, and by default the reflectors its file places.
    """
    legs = {} if robot is None else {"n_legs": robot.n_legs, "architecture": robot.architecture,
                                     "placed": reflectors.placed(robot)}
    return MethodSpec.from_options(args.method, args.locked, args.encoders, args.encoder_offsets,
                                   reflectors=getattr(args, "reflectors", None), **legs)


def read_order(path, spec: MethodSpec, layout):
    """The parameter names of an ``--order`` file: every parameter of ``layout`` once (``#`` starts a comment)."""
    if path is None:
        return None
    try:
        text = read_input(path, f"--order {path}", 1_000_000).decode("utf-8-sig")
    except UnicodeDecodeError:
        raise GcalInputError(f"--order {path}: not a UTF-8 text file") from None
    names = [w for line in text.splitlines() for w in line.split("#")[0].replace(",", " ").split()]
    expected = layout.names
    if not names:
        raise GcalInputError(f"--order {path}: the file lists no parameter names")
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise GcalInputError(f"--order {path}: {unknown[0][:40]!r} is not a parameter of method {spec.describe()} "
                             f"(expected {', '.join(expected)})")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise GcalInputError(f"--order {path}: {', '.join(twice)} listed more than once")
    missing = [n for n in expected if n not in names]
    if missing:
        raise GcalInputError(f"--order {path}: missing {', '.join(missing)}; list every parameter once")
    return names


def json_text(data) -> str:
    """``data`` as indented JSON; a NaN or infinity is a FloatingPointError (exit status 3), never invalid JSON."""
    try:
        return json.dumps(data, indent=2, allow_nan=False) + "\n"
    except ValueError:
        raise FloatingPointError("a result is not finite (NaN or infinity); it cannot be written as JSON") from None


def check_configurations(args, spec: MethodSpec, command: str, layout=None) -> None:
    """``--configs`` (or the default of four equations per parameter of ``layout``): enough for the lock sets,
    and within the memory."""
    layout = layout or spec.layout()
    n = args.configs if args.configs is not None else max(
        spec.default_configurations(), math.ceil(4 * layout.size / spec.equations_per_configuration))
    if spec.method == "locked" and n < 2 * len(spec.locked):
        raise GcalInputError(f"--configs {n}: method {spec.describe()} needs at least two configurations per "
                             f"lock set ({2 * len(spec.locked)})")
    check_memory(n, command)


def truth_path(args) -> str:
    """``simulate --truth``, by default beside ``--out``: ``camp.csv`` → ``camp.truth.toml``."""
    if args.truth is not None:
        return args.truth
    return str(Path(args.out).parent / (Path(args.out).stem + ".truth.toml"))


def add_reading_units(q, encoders: bool = True) -> None:
    """The flags that say what a file's leg readings (and encoder angles) are written in (docs/files.md)."""
    from gcal.io.reading_units import LEG_UNITS
    q.add_argument("--leg-units", choices=LEG_UNITS, default="m",
                   help="the unit of the leg readings q1…qn and their sigma_q<i>: m, mm, or motor steps "
                        "(with --steps-per-metre) (default m)")
    q.add_argument("--steps-per-metre", type=float, metavar="S",
                   help="--leg-units steps: motor steps per metre of leg length, steps/m (one step is 1/S m; default: none)")
    if encoders:
        q.add_argument("--counts-per-turn", type=int, metavar="N",
                       help="encoder angles theta<j>_<i> are raw counts, N a turn, read as 2π·count/N and "
                            "wrapped to (−π, π] (default: radians, in (−π, π] or [0, 2π))")


def reading_units(args):
    """The :class:`gcal.io.reading_units.ReadingUnits` of :func:`add_reading_units`'s flags."""
    from gcal.io.reading_units import from_options
    return from_options(args.leg_units, args.steps_per_metre, getattr(args, "counts_per_turn", None))
