"""The ``gcal`` command line (every command and flag: docs/cli.md).

Every command works in the same order: parse and check every option, read
and check every input file, check every output location (writable, and not
an input or another output), and only then compute. Outputs are collected in
one :class:`gcal.io_util.OutputUnit` and committed together before the long
tables are printed, so a closed stdout (``| head``) loses nothing.
Bad input is one line on stderr and exit status 2, with nothing written;
Ctrl-C is one line and status 130.
"""
import os
import signal
import sys


def _interrupted_while_starting(signum, frame):
    os.write(2, b"gcal: interrupted\n")
    os._exit(130)


# Ctrl-C while the libraries below load (a second or so): one line and status 130, no traceback. A
# KeyboardInterrupt raised inside an import may surface as another error (an extension's ImportError,
# a RuntimeError from __set_name__), so the signal is handled here, not caught. Restored at the end of
# this module; main() handles Ctrl-C from then on.
_SIGINT_BEFORE = None
if signal.getsignal(signal.SIGINT) is signal.default_int_handler:     # not if SIGINT is ignored (nohup)
    try:
        _SIGINT_BEFORE = signal.signal(signal.SIGINT, _interrupted_while_starting)
    except ValueError:                                                # imported outside the main thread
        pass

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gcal import __version__  # noqa: E402
from gcal.campaign import MAX_CONFIGURATIONS  # noqa: E402
from gcal.errors import GcalInputError  # noqa: E402
from gcal.graph import REACH_MARGIN  # noqa: E402
from gcal.io_util import OutputUnit, read_input  # noqa: E402
from gcal.methods import METHODS, MethodSpec  # noqa: E402
from gcal.noise import Noise  # noqa: E402
from gcal.parallel import check_scheduler, check_workers  # noqa: E402
from gcal.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES, is_angle  # noqa: E402
from gcal.robot import load_robot  # noqa: E402


def _by_ctrl_c(exc: BaseException | None) -> bool:
    """Whether ``exc`` is, or was raised while handling, a KeyboardInterrupt.

    Ctrl-C during an import inside a command can surface as another error: an extension module's
    ``ImportError: initialization failed``, or a ``RuntimeError`` from ``__set_name__``.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


SIMULATE_CHUNK = 5000   # configurations per progress step of `gcal simulate`
FRAME_CHOICES = ("estimate", "base")
MAX_TRIALS = 100_000    # montecarlo --trials
MAX_SEED = 2**63 - 1
MAX_ROBOT_ERROR = 0.05  # m or rad: simulate --length-error / --angle-error (beyond, the DKM has no start)
# Peak memory per configuration (bytes), from /usr/bin/time: identify 8 kB (2000–8000 configurations),
# simulate 1.2 kB (20000–80000), calibrate 45 kB (20000), with room to spare. --configs is refused when
# the estimate exceeds half of the memory available (a MemoryError must never happen half-way).
BYTES_PER_CONFIGURATION = {"identify": 20_000, "simulate": 4_000, "calibrate": 60_000, "montecarlo": 60_000}


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message):
        raise GcalInputError(message)


def _integer(low, high, what="an integer"):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text[:40]!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be {what} in {low}…{high}, got {value}")
        return value
    return parse


def _real(low, high, *, high_open=False, unit=""):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text[:40]!r}") from None
        if not (low <= value and (value < high if high_open else value <= high)):
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}{')' if high_open else ']'}{unit}, "
                                             f"got {text[:40]!r}")
        return value
    return parse


def _check_memory(n: int, command: str) -> None:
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


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Examples and exit codes as written; flag help wrapped at spaces only, so ``2e-6`` stays whole."""

    def _split_lines(self, text, width):
        import textwrap
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False, break_long_words=False)


def _progress(total=None, desc="", unit="it", delay=0.0):
    """A tqdm bar on a terminal; nothing at all when stderr is not one."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, delay=delay, disable=not sys.stderr.isatty(), leave=False)


def _spec(args, n_legs: int = 6) -> MethodSpec:
    return MethodSpec.from_options(args.method, args.locked, args.encoders, args.encoder_offsets, n_legs=n_legs)


def _read_order(path, spec: MethodSpec, layout):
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


def _json_text(data) -> str:
    try:
        return json.dumps(data, indent=2, allow_nan=False) + "\n"
    except ValueError:
        raise FloatingPointError("a result is not finite (NaN or infinity); it cannot be written as JSON") from None


def _check_configurations(args, spec: MethodSpec, command: str, layout=None) -> None:
    """``--configs`` (or the default of four equations per parameter of ``layout``): enough for the lock sets,
    and within the memory."""
    layout = layout or spec.layout()
    n = args.configs if args.configs is not None else max(
        spec.default_configurations(), math.ceil(4 * layout.size / spec.equations_per_configuration))
    if spec.method == "locked" and n < 2 * len(spec.locked):
        raise GcalInputError(f"--configs {n}: method {spec.describe()} needs at least two configurations per "
                             f"lock set ({2 * len(spec.locked)})")
    _check_memory(n, command)


def _fmt_list(names, width=100):
    text = " ".join(names) if names else "none"
    lines, line = [], ""
    for word in text.split():
        if len(line) + len(word) + 1 > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    lines.append(line)
    return ("\n" + " " * 20).join(lines)


def print_identifiability(ident, robot_name, seconds=None, out=None):
    out = out or sys.stdout
    print(f"method            {ident.method}", file=out)
    print(f"robot             {robot_name}", file=out)
    print(f"configurations    {ident.n_configurations}   equations {ident.n_equations}   "
          f"parameters {len(ident.priority_order)}", file=out)
    print(f"rank              {ident.rank}", file=out)
    print(f"identifiable      {_fmt_list(ident.identifiable)}", file=out)
    print(f"non-identifiable  {_fmt_list(ident.non_identifiable)}", file=out)
    if ident.grouping:
        print("grouping          (identified value = parameter + Σ β·non-identifiable)", file=out)
        for name, row in ident.grouping.items():
            terms = " ".join(f"{b:+.4f}·{n}" for n, b in row.items())
            print(f"  {name:<6} ← {name} {terms}", file=out)
    print(f"condition number  {ident.condition_number:.4g} (identifiable columns of W, legs exact, unit weights)",
          file=out)
    gap = "∞ (nothing dropped)" if math.isinf(ident.rank_gap_decades) else f"{ident.rank_gap_decades:.1f} decades"
    print(f"rank gap          {gap}", file=out)
    if seconds is not None:
        print(f"time              {seconds:.3f} s", file=out)


def cmd_identify(args):
    from gcal.paper import frame_layout, identify_method
    robot = load_robot(args.robot)
    spec = _spec(args, robot.n_legs)
    layout = frame_layout(spec) if args.frame == "estimate" else spec.layout()
    order = _read_order(args.order, spec, layout)
    _check_configurations(args, spec, "identify", layout)
    unit = OutputUnit(inputs={"--robot": args.robot, "--order": args.order})
    unit.expect_file("--json", args.json)
    start = time.perf_counter()
    ident = identify_method(robot, spec, args.configs, seed=args.seed, order=order, frame=args.frame == "estimate")
    seconds = time.perf_counter() - start
    if args.json:
        unit.add_text("--json", _json_text(ident.to_json()))
    unit.commit()
    print_identifiability(ident, robot.name, seconds)
    return 0


def cmd_simulate(args):
    from gcal.campaign import Campaign, campaign_csv
    from gcal.paper import identify_method
    from gcal.simulate import perturb_robot, simulate_campaign
    robot = load_robot(args.robot)
    spec = _spec(args, robot.n_legs)
    noise = Noise.parse(args.noise)
    frames = _simulated_frames(args, spec)
    if args.plan is not None and frames is not None:
        raise GcalInputError("--plan measures in the base frame (a plan file does not say which frame it was made for): "
                             "leave out --instrument-frame and --target-frame")
    if args.plan is not None:
        return _simulate_plan(args, spec, robot, noise, np.random.default_rng(args.seed))
    _check_configurations(args, spec, "simulate")
    n = spec.default_configurations() if args.configs is None else args.configs
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--out", args.out)
    truth = args.truth
    if truth is None:                                   # beside --out: camp.csv → camp.truth.toml
        truth = str(Path(args.out).parent / (Path(args.out).stem + ".truth.toml"))
    unit.expect_file("--truth", truth)

    rng = np.random.default_rng(args.seed)
    # In an instrument frame only what a calibration with the frame estimated can see is perturbed:
    # the absorbed base-frame (and target-frame) coordinates keep their nominal values, so the truth
    # file is in the base frame that the nominal file defines, the frame of a calibrated robot.
    ident = identify_method(robot, spec, seed=args.seed, frame=frames is not None)
    perturbed = [name for name in ident.identifiable if name in spec.layout().names]
    true = perturb_robot(robot, spec.layout(), perturbed, rng, length_sigma=args.length_error,
                         angle_sigma=args.angle_error)
    # Lock sets are simulated whole; other campaigns in chunks, so a long run shows its progress.
    chunks = [n] if spec.method == "locked" else [min(SIMULATE_CHUNK, n - k) for k in range(0, n, SIMULATE_CHUNK)]
    parts = []
    with _progress(total=n, desc="simulate", unit="configuration", delay=2.0) as bar:
        for size in chunks:
            parts.append(simulate_campaign(true, spec, size, rng, noise=None if args.noise_free else noise,
                                           frames=frames)[0])
            bar.update(size)
    campaign = replace(Campaign.concatenate(parts), extra={"config": [str(k + 1) for k in range(n)]})
    truth_text = true.to_toml()
    if frames is not None:
        from gcal.frame import transform_toml
        truth_text += transform_toml("measurement_frame", frames.instrument_R_base, frames.instrument_t_base,
                                     "instrument_T_base: a point p of the base frame is measured as "
                                     "rotation·p + translation (m); not read by the robot loader")
        if args.target_frame:
            truth_text += transform_toml("target_frame", frames.ee_R_target, frames.ee_t_target,
                                         "ee_T_target: the measured target frame in F_E (m)")
    unit.add_text("--out", campaign_csv(campaign))      # the campaign and its truth: both or neither
    unit.add_text("--truth", truth_text)
    unit.commit()
    print(f"wrote {args.out} ({campaign.n} configurations, method {spec.describe()}, "
          f"{'noise-free' if args.noise_free else 'noise ' + _noise_text(noise)}"
          f"{', in the instrument frame ' + args.instrument_frame if frames is not None else ''})")
    print(f"wrote {truth} (true robot: {len(perturbed)} identifiable parameters perturbed by "
          f"σ = {args.length_error * 1e3:g} mm / {args.angle_error * 1e3:g} mrad)")
    return 0


def _simulated_frames(args, spec):
    """The true frames of ``--instrument-frame`` / ``--target-frame``, or None (measured in F_-1)."""
    from gcal.frame import pose_from_spec
    from gcal.lie import Frames, identity
    if args.target_frame and not args.instrument_frame:
        raise GcalInputError("--target-frame needs --instrument-frame")
    if not args.instrument_frame:
        return None
    if spec.method not in ("position", "pose"):
        raise GcalInputError(f"--instrument-frame is for methods that measure positions or poses, "
                             f"not {spec.method!r}")
    if args.target_frame and spec.method != "pose":
        raise GcalInputError("--target-frame is for method pose (a measured target pose)")
    target = pose_from_spec(args.target_frame, "--target-frame") if args.target_frame else identity()
    return Frames(*pose_from_spec(args.instrument_frame), *target)


def _simulate_plan(args, spec, robot, noise, rng):
    """``simulate --plan``: measure a perturbed robot at exactly the configurations of a plan file."""
    from gcal.campaign import campaign_csv
    from gcal.paper import identify_method
    from gcal.plan import commanded_poses, read_targets
    from gcal.simulate import measure, perturb_robot
    if args.configs is not None:
        raise GcalInputError("--configs and --plan exclude each other: the plan says which configurations")
    candidates, q, config = read_targets(args.plan, robot, spec, need_q=True, what="plan file")
    unit = OutputUnit(inputs={"--robot": args.robot, "--plan": args.plan})
    unit.expect_file("--out", args.out)
    truth = args.truth
    if truth is None:                                   # beside --out: camp.csv → camp.truth.toml
        truth = str(Path(args.out).parent / (Path(args.out).stem + ".truth.toml"))
    unit.expect_file("--truth", truth)
    ident = identify_method(robot, spec, seed=args.seed)
    true = perturb_robot(robot, spec.layout(), ident.identifiable, rng, length_sigma=args.length_error,
                         angle_sigma=args.angle_error)
    R, t = commanded_poses(true, robot, candidates, q)
    locks = {"lock": candidates.lock, "lock_set": candidates.lock_set} if spec.method == "locked" else {}
    campaign = measure(true, spec, R, t, rng, None if args.noise_free else noise, **locks)
    campaign = replace(campaign, extra={"config": config or [str(k + 1) for k in range(campaign.n)]})
    unit.add_text("--out", campaign_csv(campaign))      # the campaign and its truth: both or neither
    unit.add_text("--truth", true.to_toml())
    unit.commit()
    print(f"wrote {args.out} ({campaign.n} configurations of plan {args.plan}, method {spec.describe()}, "
          f"{'noise-free' if args.noise_free else 'noise ' + _noise_text(noise)})")
    print(f"wrote {truth} (true robot: {len(ident.identifiable)} identifiable parameters perturbed by "
          f"σ = {args.length_error * 1e3:g} mm / {args.angle_error * 1e3:g} mrad)")
    return 0


def _noise_text(noise):
    return (f"q={noise.q:g},position={noise.position:g},orientation={noise.orientation:g},"
            f"angle={noise.angle:g},lock={noise.lock:g}")


def infer_method(campaign) -> str:
    """The measurement methods a campaign's columns hold, e.g. ``position`` or ``pose+position``."""
    parts = []
    if campaign.has_pose.any():
        parts.append("pose")
    if (campaign.has_position & ~campaign.has_pose).any():
        parts.append("position")
    if campaign.has_alpha.any():
        parts.append("inclinometers")
    if (campaign.lock_set >= 0).any():
        labels = sorted({campaign.lock[k] for k in np.flatnonzero(campaign.lock_set >= 0)})
        parts.append("locked " + ",".join(labels))
    if campaign.encoder_mask.any():
        used = np.argwhere(campaign.encoder_mask.any(axis=0))
        parts.append("encoders " + ",".join(f"{i + 1}.{j + 1}" for i, j in used))
    if not parts:
        raise GcalInputError("the campaign has leg readings only: add positions, poses, inclinometer angles, "
                             "lock sets or encoder angles")
    return "+".join(parts)


_METHOD_NEEDS = {"pose": "has_pose", "position": "has_position", "inclinometers": "has_alpha"}


def _check_method(method, campaign):
    if method is None:
        return
    if method not in METHODS:
        raise GcalInputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    present = {"locked": (campaign.lock_set >= 0).any(), "encoders": campaign.encoder_mask.any()}
    present.update({m: getattr(campaign, attr).any() for m, attr in _METHOD_NEEDS.items()})
    if not present[method]:
        raise GcalInputError(f"--method {method}: the campaign has no columns for it")


def cmd_calibrate(args):
    from gcal.accuracy import accuracy, holdout_split, registered_accuracy
    from gcal.calibrate import Robust, Settings, calibrate
    from gcal.campaign import read_campaign
    from gcal.graph import Problem, check_reach
    from gcal.parameters import Layout
    from gcal.report import CALIBRATION_FILES
    # 1. options and inputs
    if args.report and not args.plots:
        raise GcalInputError("--report needs --plots DIR to write the report into")
    robot = load_robot(args.robot)
    campaign = read_campaign(args.data, robot.n_legs)
    noise = Noise.parse(args.noise)
    robust = Robust(args.robust) if args.robust else None
    _check_method(args.method, campaign)
    method = infer_method(campaign)
    if args.max_iterations < 1:
        raise GcalInputError(f"--max-iterations must be at least 1, got {args.max_iterations}")
    if args.encoder_offsets and not campaign.encoder_mask.any():
        raise GcalInputError("--encoder-offsets: the campaign has no encoder angles")
    check_reach(robot, campaign, args.reach_margin)
    used = np.argwhere(campaign.encoder_mask.any(axis=0)) if args.encoder_offsets else []
    frame = _calibration_frame(args.frame, campaign)
    layout = Layout(gamma=bool(campaign.has_alpha.any()),
                    encoder_offsets=tuple(f"t{j + 1}off{i + 1}" for i, j in used),
                    frame=frame, target=frame and bool(campaign.has_pose.any()), n_legs=robot.n_legs)
    test_rows = np.array([], dtype=int)
    if args.holdout:
        eligible = np.flatnonzero(campaign.has_position & (campaign.lock_set < 0))
        if eligible.size == 0:
            raise GcalInputError("--holdout needs configurations with a measured position (px, py, pz)")
        _, pick = holdout_split(eligible.size, args.holdout, np.random.default_rng(args.seed))
        test_rows = eligible[pick]
        if test_rows.size == 0:
            raise GcalInputError(f"--holdout {args.holdout:g} of {eligible.size} configurations holds out none; "
                                 "give a larger fraction")
    train = campaign.subset(np.setdiff1d(np.arange(campaign.n), test_rows))
    if test_rows.size and train.n < 2:
        raise GcalInputError(f"--holdout {args.holdout:g} leaves {train.n} of {campaign.n} configurations to fit")
    _check_memory(campaign.n, "calibrate")
    # 2. outputs: checked before the work
    unit = OutputUnit(inputs={"--data": args.data, "--robot": args.robot})
    unit.expect_file("--out", args.out)
    unit.expect_file("--robot-out", args.robot_out)
    unit.expect_dir("--plots", args.plots, allowed=lambda name: name in CALIBRATION_FILES)
    # 3. the work (calibrate() first checks that the training rows are enough for the method)
    problem = Problem(robot, train, layout, noise, reach_margin=args.reach_margin)
    settings = Settings(max_iterations=args.max_iterations)
    with _progress(desc="calibrate", unit="iteration", delay=2.0) as bar:
        result = calibrate(problem, method=method, robust=robust, settings=settings, noise_scale=args.noise_scale,
                           solver=args.solver, progress=lambda it, cost: bar.update(1))
    problem = replace(problem, frame_origin=result.frame_origin)   # the charts of the estimate's frame parameters
    before = after = None
    if test_rows.size:
        held = campaign.subset(test_rows)
        if frame:   # the nominal robot registered to the training rows; the calibrated one in its estimated frame
            before = registered_accuracy(robot, train, held, target=layout.target)
            after = accuracy(result.robot, held, result.frames)
        else:
            before, after = accuracy(robot, held), accuracy(result.robot, held)
    # 4. outputs, as one unit, then the tables
    out = result.to_json()
    if before is not None:
        out["accuracy"] = {"held_out": int(test_rows.size), "before": _acc_json(before, _nominal_label(before)),
                           "after": _acc_json(after, "calibrated")}
    if args.out:
        unit.add_text("--out", _json_text(out))
    if args.robot_out and (result.trusted or args.force):    # an untrusted robot is not written (exit 3)
        unit.add_text("--robot-out", result.robot.to_toml())
    if args.plots:
        from gcal.report import calibration_report, provenance_of
        provenance = provenance_of({"campaign": args.data, "robot": args.robot}, noise, args.argv)
        unit.add_dir("--plots", lambda directory: calibration_report(
            directory, result, problem, before, after,
            held_out_campaign=campaign.subset(test_rows) if test_rows.size else None, write_html=args.report,
            provenance=provenance))
    unit.commit()
    print_calibration(result, before, after)
    if args.plots:
        print(f"wrote {len(os.listdir(unit.path('--plots')))} files to {args.plots}")
    for flag, path in (("--out", args.out), ("--robot-out", args.robot_out)):
        if path and flag in unit.added:
            print(f"wrote {path}")
    if result.trusted:
        return 0
    why = "; ".join(x for x in (None if result.converged else result.message, result.fit.advice) if x)
    kept = (f"; {args.robot_out} not written (--force writes it)" if args.robot_out and not args.force else "")
    print(f"gcal: the calibration is not to be trusted: {why}{kept}", file=sys.stderr)
    return 3


def _calibration_frame(choice, campaign) -> bool:
    """True when the instrument frame is estimated: ``--frame``, by default when positions or poses were measured."""
    measured = bool(campaign.has_position.any())
    if choice is None:
        return measured
    if choice == "estimate" and not measured:
        raise GcalInputError("--frame estimate: the campaign has no measured positions or poses (px, py, pz)")
    return choice == "estimate"


def _acc_json(acc, label):
    d = {"label": label, "position": {"mean": acc.position.mean, "rms": acc.position.rms, "max": acc.position.max}}
    if acc.orientation is not None:
        d["orientation"] = {"mean": acc.orientation.mean, "rms": acc.orientation.rms, "max": acc.orientation.max}
    return d


_UNITS = {"q": ("µm", 1e6), "position": ("µm", 1e6), "orientation": ("µrad", 1e6), "angle": ("µrad", 1e6),
          "encoder": ("µrad", 1e6), "lock": ("µrad", 1e6)}


def _nominal_label(acc):
    return "nominal (registered)" if acc.registered else "nominal"


def _print_frame(label, frame, out):
    """Rotation (as a rotation vector, degrees), translation (m) and their σ."""
    from gcal.lie import logmap
    w = np.degrees(logmap(frame.rotation))
    s = frame.std
    print(f"{label:<13}rotation vector [{w[0]:.4f}, {w[1]:.4f}, {w[2]:.4f}]° (σ "
          f"{', '.join(f'{1e6 * x:.2f}' for x in s[:3])} µrad)", file=out)
    print(f"{'':<13}translation [{', '.join(f'{x:.6f}' for x in frame.translation)}] m (σ "
          f"{', '.join(f'{1e6 * x:.2f}' for x in s[3:])} µm)", file=out)


def print_calibration(result, before=None, after=None, out=None):
    out = out or sys.stdout
    print(f"method       {result.method}", file=out)
    print(f"robot        {result.nominal.name}", file=out)
    print(f"status       {result.message} after {result.iterations} iterations ({result.seconds:.2f} s)", file=out)
    print_fit(result, out)
    print(f"rank         {result.rank} of {len(result.names)}; held at nominal: "
          f"{' '.join(n for n, i in zip(result.names, result.identifiable) if not i) or 'none'}", file=out)
    if result.measurement_frame is not None:
        _print_frame("instrument", result.measurement_frame, out)
        print(f"{'':<13}(instrument_T_base: a point p of the base frame is measured as R·p + t)", file=out)
    if result.target_frame is not None:
        _print_frame("target", result.target_frame, out)
        print(f"{'':<13}(ee_T_target: the measured target frame in F_E)", file=out)
    print("", file=out)
    print(f"{'parameter':<10}{'nominal':>12}{'estimate':>14}{'change':>12}{'σ':>11}", file=out)
    charts = set(INSTRUMENT_FRAME_NAMES + TARGET_FRAME_NAMES)
    for j, name in enumerate(result.names):
        if not result.identifiable[j] or name in charts:
            continue
        angle = is_angle(name)
        print(f"{name:<10}{result.nominal_vector[j]:>12.6f}{result.estimate[j]:>14.8f}"
              f"{(result.estimate[j] - result.nominal_vector[j]) * 1e3:>10.4f} {'mrad' if angle else 'mm  '}"
              f"{result.std[j] * 1e6:>9.2f} {'µrad' if angle else 'µm'}", file=out)
    print("", file=out)
    print("residual RMS " + "   ".join(f"{k} {v * _UNITS[k][1]:.3g} {_UNITS[k][0]}"
                                      for k, v in result.residual_rms.items()), file=out)
    if result.downweighted:
        print(f"down-weighted {len(result.downweighted)} measurements (whitened residual above 2× the kernel threshold):", file=out)
        for k, kind, w in result.downweighted:
            print(f"  configuration {k + 1:>5}  {kind:<10} weight {w:.3g}", file=out)
    if before is not None:
        print("", file=out)
        print(f"held-out accuracy ({before.n} configurations)   mean       RMS       max", file=out)
        width = max(11, len(_nominal_label(before)) + 1)
        for label, acc in ((_nominal_label(before), before), ("calibrated", after)):
            p = acc.position
            print(f"  position    {label:<{width}}{p.mean * 1e6:>10.1f}{p.rms * 1e6:>10.1f}{p.max * 1e6:>10.1f} µm",
                  file=out)
        if before.orientation is not None:
            for label, acc in ((_nominal_label(before), before), ("calibrated", after)):
                o = acc.orientation
                print(f"  orientation {label:<{width}}{o.mean * 1e6:>10.1f}{o.rms * 1e6:>10.1f}{o.max * 1e6:>10.1f} "
                      "µrad", file=out)
        print(f"  position RMS improved {before.position.rms / after.position.rms:.1f}×", file=out)


def print_fit(result, out=None):
    """Goodness of fit and linearity, in words."""
    out = out or sys.stdout
    fit = result.fit
    if fit.reduced_chi2 is None:
        print(f"fit          {fit.advice}", file=out)
        return
    verdict = ("residuals agree with the stated noise" if fit.consistent else "residuals DISAGREE with the stated noise")
    p = f"p = {fit.p_value:.2g}" if fit.p_value >= 1e-16 else "p < 1e-16"
    print(f"fit          χ² {fit.chi2:.1f} for {fit.dof} degrees of freedom (reduced {fit.reduced_chi2:.3g}, "
          f"noise scale {fit.noise_scale:.3g}, {p}): {verdict}", file=out)
    if result.noise_scale_applied:
        print(f"σ            scaled by the noise scale {fit.noise_scale:.3g} (--noise-scale estimate)", file=out)
    print(f"linear       {'yes: the linearized σ can be trusted' if fit.linear else 'NO: the linearized σ cannot be trusted'}",
          file=out)
    if fit.advice:
        print(f"advice       {fit.advice}", file=out)


def cmd_montecarlo(args):
    from gcal.montecarlo import montecarlo
    from gcal.paper import identify_method
    robot = load_robot(args.robot)
    spec = _spec(args, robot.n_legs)
    noise = Noise.parse(args.noise)
    _check_configurations(args, spec, "montecarlo")
    n = spec.default_configurations() if args.configs is None else args.configs
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--json", args.json)
    # The same minimum as calibrate: the design must identify as much as the method does with enough data.
    design, full = identify_method(robot, spec, n, seed=args.seed), identify_method(robot, spec, seed=args.seed)
    if design.rank < full.rank:
        raise GcalInputError(f"--configs {n}: too few configurations for method {spec.describe()}: they identify "
                             f"{design.rank} parameters, the method identifies {full.rank} "
                             f"(with {full.n_configurations} configurations)")
    workers, scheduler = check_workers(args.workers), check_scheduler(args.scheduler)
    with _progress(total=args.trials, desc="montecarlo", unit="trial") as bar:
        mc = montecarlo(robot, spec, args.trials, n_configs=n, seed=args.seed, noise=noise,
                        progress=lambda: bar.update(1), workers=workers, scheduler=scheduler)
    if args.json:
        unit.add_text("--json", _json_text(mc.to_json()))
    unit.commit()
    print(f"method {mc.method}, robot {robot.name}, {mc.trials} trials of {mc.n_configurations} configurations, "
          f"noise {_noise_text(noise)}")
    print(f"{'parameter':<10}{'RMS error':>12}{'predicted σ':>14}{'ratio':>8}")
    for name, e, s in zip(mc.names, mc.rms_error, mc.predicted_std):
        unit_name = "µrad" if is_angle(name) else "µm"
        print(f"{name:<10}{e * 1e6:>9.3f} {unit_name:<4}{s * 1e6:>9.3f} {unit_name:<4}{e / s:>7.3f}")
    lo, hi = mc.nees_bounds
    print(f"ratio RMS error / σ: min {mc.ratio.min():.3f}, max {mc.ratio.max():.3f}")
    print(f"mean NEES {mc.mean_nees:.2f} for {len(mc.names)} parameters; 95 % interval of the mean "
          f"[{lo:.2f}, {hi:.2f}]: {'inside' if lo <= mc.mean_nees <= hi else 'OUTSIDE'}")
    lo, hi = mc.nees_bounds_999
    print(f"99.9 % interval of the mean NEES [{lo:.2f}, {hi:.2f}]: {'inside' if mc.honest else 'OUTSIDE'} "
          "(exact χ² quantiles)")
    print(f"trials with NEES inside their own 95 % χ² interval: {100 * mc.inside_fraction:.1f} %")
    return 0


PLAN_FILES = ("sigma_vs_configurations.png", "planned_poses.png")   # what gcal.plan.write_plots writes


def cmd_plan(args):
    from gcal.plan import CRITERIA, make_plan, plan_csv, read_targets, write_plots
    from gcal.paper import frame_layout
    robot = load_robot(args.robot)
    spec = _spec(args, robot.n_legs)
    if args.frame == "estimate":
        frame_layout(spec)      # position and pose only
    noise = Noise.parse(args.noise)
    if args.criterion not in CRITERIA:
        raise GcalInputError(f"--criterion must be one of {', '.join(CRITERIA)}, got {args.criterion!r}")
    if args.configs < 1:
        raise GcalInputError(f"--configs must be at least 1, got {args.configs}")
    if args.candidates is not None and args.pool is not None:
        raise GcalInputError("--pool and --candidates exclude each other")
    pool = args.pool if args.pool is not None else None
    if pool is not None and pool < args.configs:
        raise GcalInputError(f"--pool must be at least --configs ({args.configs}), got {pool}")
    workers, scheduler = check_workers(args.workers), check_scheduler(args.scheduler)
    candidates = None
    if args.candidates is not None:
        candidates, _, _ = read_targets(args.candidates, robot, spec, need_q=False, what="candidates file")
    unit = OutputUnit(inputs={"--robot": args.robot, "--candidates": args.candidates})
    unit.expect_file("--out", args.out)
    unit.expect_file("--json", args.json)
    unit.expect_dir("--plots", args.plots, allowed=lambda name: name in PLAN_FILES)
    kwargs = {} if pool is None else {"pool_size": pool}
    plan = make_plan(robot, spec, args.configs, candidates=candidates, criterion=args.criterion, noise=noise,
                     seed=args.seed, workers=workers, scheduler=scheduler, frame=args.frame, **kwargs)
    unit.add_text("--out", plan_csv(plan))
    if args.json:
        unit.add_text("--json", _json_text(plan.to_json()))
    if args.plots:
        unit.add_dir("--plots", lambda directory: write_plots(directory, plan))
    unit.commit()
    print_plan(plan)
    print(f"wrote {args.out} ({len(plan.rows)} configurations in visiting order)")
    if args.json:
        print(f"wrote {args.json}")
    if args.plots:
        print(f"wrote {len(os.listdir(unit.path('--plots')))} files to {args.plots}")
    return 0


def print_plan(plan, out=None):
    from gcal.plan import CRITERIA, RANDOM_DRAWS
    out = out or sys.stdout
    n = len(plan.rows)
    print(f"method        {plan.method}", file=out)
    print(f"robot         {plan.robot.name}", file=out)
    print(f"frame         {plan.frame}: " + ("positions and poses measured in the base frame" if plan.frame == "base"
                                              else "the instrument frame estimated with the geometry"), file=out)
    print(f"candidates    {plan.pool_size}: {plan.candidates}", file=out)
    print(f"criterion     {plan.criterion}: {CRITERIA[plan.criterion]}", file=out)
    print(f"              value {plan.indices[plan.criterion]:.6g} (parameters in units of 1 mm / 1 mrad)", file=out)
    print(f"plan          {n} configurations: greedy start, {plan.passes} exchange passes, {plan.exchanges} "
          f"exchanges ({plan.seconds:.2f} s); path {plan.path_length:.3f} m of leg travel", file=out)
    name, sigma = plan.largest
    unit, k = ("µrad", 1e6) if is_angle(name) else ("µm", 1e6)
    line = f"largest σ     {name} {sigma * k:.2f} {unit}"
    if plan.random_std is not None:
        line += f"; {n} random configurations of the pool: {plan.random_std * k:.2f} {unit} (median of {RANDOM_DRAWS})"
    print(line, file=out)
    if plan.equivalent_random is not None:
        print(f"equivalent    {plan.equivalent_random} random configurations of the pool give the same largest σ "
              f"({plan.equivalent_random / n:.1f}× as many)", file=out)
    elif plan.random_std is not None:
        print(f"equivalent    more random configurations than the pool holds ({plan.pool_size})", file=out)
    print("", file=out)
    print(f"{'parameter':<10}{'predicted σ':>14}", file=out)
    for name, s in zip(plan.names, plan.std):
        unit = "µrad" if is_angle(name) else "µm"
        print(f"{name:<10}{s * 1e6:>9.2f} {unit}", file=out)


def cmd_paper(args):
    from gcal.paper import PAPER_ROWS
    from gcal.report import paper_page
    robot = load_robot(args.robot)
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--out", args.out)
    with _progress(desc="paper", unit="step") as bar:
        page, summary = paper_page(robot, seed=args.seed, progress=lambda step: bar.update(1))
    unit.add_text("--out", page)
    unit.commit()
    print(f"{'section':<8}{'method':<36}{'rank':>5}{'paper':>7}{'cond':>9}{'paper':>7}{'gap':>7}  non-identifiable")
    for row, ident in zip(PAPER_ROWS, summary["rows"]):
        gap = "inf" if ident["rank_gap_decades"] is None else f"{ident['rank_gap_decades']:.1f}"
        print(f"{row.section:<8}{ident['method']:<36}{ident['rank']:>5}{row.rank:>7}{ident['condition_number']:>9.0f}"
              f"{row.paper_condition:>7.0f}{gap:>7}  "
              f"{' '.join(ident['non_identifiable']) or 'none'}")
    print(f"wrote {args.out}")
    return 0


SEED = _integer(0, MAX_SEED, "a non-negative integer")
CONFIGS = _integer(1, MAX_CONFIGURATIONS, "a number of configurations")


def cmd_export(args):
    from gcal.export import export_text, source_of
    robot_path = Path(args.robot)
    robot = load_robot(robot_path)
    unit = OutputUnit(inputs={"ROBOT.toml (the robot file being exported)": args.robot})
    unit.expect_file("--out", args.out)
    unit.add_text("--out", export_text(robot, args.format, args.units, source_of(robot_path)))
    unit.commit()
    print(f"wrote {args.out} ({args.format}, {robot.name}, lengths in {args.units})")
    return 0


EXIT_STATUS = ("exit status: 0 success; 2 bad input (one line on stderr, nothing written); 3 the computation ran but its\n"
               "result is not to be trusted (one line on stderr saying why).")

CALIBRATE_TRUST = ("calibrate exits 0 only when Levenberg-Marquardt converged (step and gradient tests) and the\n"
                   "residuals agree with the stated noise (noise scale √(χ²/dof) within [0.5, 2]). Otherwise it exits 3,\n"
                   "still writes --out (with \"status\" and \"fit\", for diagnosis) but not --robot-out unless --force.")

NOISE_HELP = ("noise standard deviations as key=value,...: q and position in m, orientation, angle and lock in rad; "
              "keys left out keep their default (default q=2e-6,position=1e-5,orientation=2e-5,angle=2e-5,lock=1e-6)")

EXAMPLES = {
    None: "examples:\n"
          "  gcal identify --method position\n"
          "  gcal simulate --method position --configs 300 --seed 1 --out campaign.csv\n"
          "  gcal calibrate --data campaign.csv --holdout 0.2 --out result.json --robot-out calibrated.toml\n"
          "  gcal export calibrated.toml --format linuxcnc --units mm --out hexapod.hal\n"
          "\n" + EXIT_STATUS + " Every command and flag: docs/cli.md.",
    "identify": "example:\n  gcal identify --method locked --locked U1,S4 --json locked.json",
    "simulate": "example:\n  gcal simulate --method position --configs 300 --seed 1 --out campaign.csv",
    "calibrate": CALIBRATE_TRUST + "\n\n" + EXIT_STATUS + "\n\nexample:\n  gcal calibrate --data campaign.csv --noise q=2e-6,position=1e-5 --holdout 0.2 \\\n"
                 "      --out result.json --robot-out calibrated.toml --plots plots --report",
    "montecarlo": "example:\n  gcal montecarlo --method position --trials 200",
    "plan": "example:\n  gcal plan --method position --configs 30 --criterion max-std --out plan.csv --json plan.json",
    "paper": "example:\n  gcal paper --out gcal-paper.html",
    "export": "example:\n  gcal export calibrated.toml --format linuxcnc --units mm --out hexapod.hal",
}


def build_parser():
    p = _Parser(prog="gcal", description="Geometric calibration of Stewart-Gough robots on GTSAM factor graphs.")
    p.add_argument("--version", action="version", version=f"gcal {__version__}",
                   help="print the version of gcal and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    def method_options(q, required=True):
        q.add_argument("--method", required=required,
                       help=f"measurement method, one of {', '.join(METHODS)} (required)")
        q.add_argument("--locked", help="locked joints, one lock set each, e.g. U1,S4 (method locked; default U1,S4)")
        q.add_argument("--encoders", help="measured U-joint angles i.j (angle j of U-joint i), e.g. 1.1,1.2,3.1 "
                                          "(method encoders; default 1.1)")
        q.add_argument("--encoder-offsets", action="store_true",
                       help="also estimate the encoders' zero offsets t<j>off<i>, rad (not in the paper; default off)")

    def parallel_options(q):
        q.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
        q.add_argument("--scheduler", help="run on a Dask cluster: address of its scheduler, tcp://HOST:PORT "
                                           "(default: none, local processes)")

    q = sub.add_parser("identify", help="identifiable parameters of a method (QR in priority order)")
    method_options(q)
    q.add_argument("--robot", help="robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--configs", type=CONFIGS,
                   help="number of random configurations (default: about four equations per parameter)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the random configurations (default 0)")
    q.add_argument("--order", help="file with a priority order, every parameter name once, separated by spaces, "
                                   "commas or new lines (default: the paper's order, docs/model.md)")
    q.add_argument("--frame", choices=FRAME_CHOICES, default="base",
                   help="base: positions and poses measured in the base frame, the paper's convention; "
                        "estimate: in an instrument's own frame, whose pose (and for method pose the measured "
                        "target's pose on the platform) are six (twelve) more unknowns (default base)")
    q.add_argument("--json", help="also write the result as JSON to this file (default: none)")
    q.set_defaults(run=cmd_identify)

    q = sub.add_parser("simulate", help="a synthetic campaign measured on a perturbed robot")
    method_options(q)
    q.add_argument("--robot", help="nominal robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--truth", help="where to write the true robot TOML (default: beside --out, .truth.toml)")
    q.add_argument("--configs", type=CONFIGS,
                   help="number of configurations (default: about four equations per parameter)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the true robot, the poses and the noise (default 0)")
    q.add_argument("--noise", help=NOISE_HELP)
    q.add_argument("--noise-free", action="store_true", help="write exact readings, no noise (default off)")
    q.add_argument("--length-error", type=_real(0.0, MAX_ROBOT_ERROR, unit=" m"), default=1e-3,
                   help="σ of the true robot's errors on lengths, m (default 1e-3)")
    q.add_argument("--angle-error", type=_real(0.0, MAX_ROBOT_ERROR, unit=" rad"), default=1e-3,
                   help="σ of the true robot's errors on angles (gamma, encoder offsets), rad (default 1e-3)")
    q.add_argument("--instrument-frame", metavar="X,Y,Z,RX,RY,RZ",
                   help="measure positions and poses in an instrument frame: instrument_T_base, a base-frame "
                        "point p is measured as R·p + t with t = (X, Y, Z) in m and R = Rz(RZ)·Ry(RY)·Rx(RX) "
                        "in degrees (default: in the base frame); the true frame is written into the truth file, "
                        "and only what a calibration with the frame estimated identifies is perturbed; "
                        "write --instrument-frame=-1,... when X is negative")
    q.add_argument("--target-frame", metavar="X,Y,Z,RX,RY,RZ",
                   help="method pose with --instrument-frame: the measured target frame in F_E, same format "
                        "(default: F_E itself)")
    q.add_argument("--out", required=True, help="campaign CSV to write (required)")
    q.add_argument("--plan", help="plan CSV from gcal plan: measure exactly its configurations, commanding its q "
                                  "(default: random configurations)")
    q.set_defaults(run=cmd_simulate)

    q = sub.add_parser("calibrate", help="estimate the geometry from a campaign CSV")
    q.add_argument("--data", required=True, help="campaign CSV, columns in docs/files.md (required)")
    q.add_argument("--robot", help="nominal robot TOML file, the start and the gauge "
                                   "(default: the paper's Table 1 robot)")
    q.add_argument("--method", help="check that the campaign holds this method's columns "
                                    "(default: the methods are read from the columns)")
    q.add_argument("--noise", help=NOISE_HELP)
    q.add_argument("--robust", help="robust kernel huber or cauchy, threshold 3 σ (default: none, least squares)")
    q.add_argument("--frame", choices=FRAME_CHOICES,
                   help="estimate: positions and poses are in an instrument's own frame, estimated with the "
                        "geometry; base: they are in the robot's base frame, the paper's convention "
                        "(default: estimate when the campaign has positions or poses)")
    q.add_argument("--encoder-offsets", action="store_true",
                   help="also estimate the encoders' zero offsets, rad (default off)")
    q.add_argument("--holdout", type=_real(0.0, 1.0, high_open=True), default=0.0,
                   help="fraction, in [0, 1), of the position rows held out to measure the accuracy before and "
                        "after (default 0: none)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the hold-out draw (default 0)")
    q.add_argument("--reach-margin", type=_real(0.0, 1.0, unit=" m"), default=REACH_MARGIN,
                   help=f"how far (m) a leg length from the nominal offsets may lie outside the robot's stroke "
                        f"before the readings are refused as out of reach (default {REACH_MARGIN:g})")
    q.add_argument("--out", help="write RESULT.json, keys in docs/files.md (default: none)")
    q.add_argument("--robot-out", help="write the calibrated robot TOML, only when the result is trusted or with "
                                       "--force (default: none)")
    q.add_argument("--force", action="store_true",
                   help="write --robot-out even when the result is not to be trusted (default off)")
    q.add_argument("--noise-scale", choices=("stated", "estimate"), default="stated",
                   help="stated: σ follows --noise as given; estimate: σ is multiplied by the a-posteriori noise "
                        "scale √(χ²/dof) (default stated)")
    q.add_argument("--max-iterations", type=int, default=100,
                   help="most Levenberg-Marquardt iterations (default 100)")
    q.add_argument("--plots", help="directory to write the figures into, PNG (default: none)")
    q.add_argument("--report", action="store_true",
                   help="also write DIR/report.html, one self-contained page (needs --plots; default off)")
    q.add_argument("--solver", choices=("schur", "gtsam"), default="schur",
                   help="linear solver of each step: schur, the poses eliminated in a batch and the reduced system "
                        "solved by GTSAM; gtsam, GTSAM's elimination of the whole graph (default schur)")
    q.set_defaults(run=cmd_calibrate)

    q = sub.add_parser("montecarlo", help="repeat simulate and calibrate: is the reported σ honest?")
    method_options(q)
    q.add_argument("--trials", type=_integer(2, MAX_TRIALS), default=200,
                   help="number of simulated campaigns (default 200)")
    q.add_argument("--robot", help="nominal robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--configs", type=CONFIGS,
                   help="configurations per trial (default: about four equations per parameter)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the first trial (default 0)")
    q.add_argument("--noise", help=NOISE_HELP)
    q.add_argument("--json", help="also write the result as JSON to this file (default: none)")
    parallel_options(q)
    q.set_defaults(run=cmd_montecarlo)

    q = sub.add_parser("plan", help="choose the configurations to measure (optimal experiment design)")
    method_options(q)
    q.add_argument("--robot", help="nominal robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--configs", type=int, required=True, help="number of configurations to plan (required)")
    q.add_argument("--pool", type=int, help="candidates sampled in the workspace (default 5000)")
    q.add_argument("--candidates", help="CSV of candidate poses, target_px … target_qz, q1… optional "
                                        "(default: sampled, see --pool)")
    q.add_argument("--criterion", default="d",
                   help="d, a, e, o2, o4, o5, max-std or i, defined in docs/planning.md (default d)")
    q.add_argument("--noise", help=NOISE_HELP)
    q.add_argument("--seed", type=int, default=0, help="seed of the candidates and the search (default 0)")
    q.add_argument("--frame", choices=FRAME_CHOICES, default="base",
                   help="the calibration the prediction is for: base: positions and poses measured in the base "
                        "frame, the paper's convention; estimate (methods position and pose): in an instrument's "
                        "own frame, estimated as calibrate --frame estimate does (default base)")
    parallel_options(q)
    q.add_argument("--out", required=True, help="plan CSV to write (required)")
    q.add_argument("--json", help="also write the prediction as JSON to this file (default: none)")
    q.add_argument("--plots", help="directory to write the figures into, PNG (default: none)")
    q.set_defaults(run=cmd_plan)

    q = sub.add_parser("paper", help="reproduce the paper's table as one HTML report with plots")
    q.add_argument("--robot", help="robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the random configurations (default 0)")
    q.add_argument("--out", default="gcal-paper.html", help="HTML file to write (default gcal-paper.html)")
    q.set_defaults(run=cmd_paper)

    q = sub.add_parser("export", help="write a robot file for a motion controller (LinuxCNC genhexkins, or JSON)")
    q.add_argument("robot", metavar="ROBOT.toml", help="robot TOML file to export, e.g. the --robot-out of calibrate")
    q.add_argument("--format", required=True, choices=("linuxcnc", "json"),
                   help="linuxcnc: HAL setp lines for genhexkins, with the INI values of the offsets as comments; "
                        "json: a flat, versioned file (required)")
    q.add_argument("--units", choices=("mm", "m"), default="mm",
                   help="length unit of the exported numbers, the machine's linear unit (default mm)")
    q.add_argument("--out", required=True, help="file to write (required)")
    q.set_defaults(run=cmd_export)

    # Every --help ends with an example; the top level also gives the exit codes.
    for parser in (p, *sub.choices.values()):
        parser.formatter_class = _Formatter
        parser.epilog = EXAMPLES[None if parser is p else parser.prog.split()[-1]]
    return p


def parse_args(argv=None) -> argparse.Namespace:
    """Parse and check the command line: options only (files are read by the command). GcalInputError if bad.

    ``args.command`` is None for a bare ``gcal`` (the help is then the answer).
    """
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)   # for the report's provenance
    if args.command is None:
        return args
    if hasattr(args, "method") and args.command != "calibrate" and getattr(args, "robot", None) is None:
        _spec(args)       # the paper's six-leg robot; with --robot the command checks against its legs
    if getattr(args, "noise", None) is not None:
        Noise.parse(args.noise)
    return args


class _PipeSafeStdout:
    """stdout that turns a closed pipe (``gcal … | head``) into a quiet end of output, not a traceback."""

    def __init__(self, stream):
        self._stream, self.closed_pipe = stream, False

    def write(self, text):
        if not self.closed_pipe:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._pipe_closed()
        return len(text)

    def flush(self):
        if not self.closed_pipe:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._pipe_closed()

    def _pipe_closed(self):
        self.closed_pipe = True
        try:      # the interpreter flushes stdout at exit: give it somewhere harmless to write
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _error(message: str, code: int) -> int:
    try:
        print("gcal: error: " + " ".join(str(message).split()), file=sys.stderr)
    except (BrokenPipeError, OSError):
        pass
    return code


def _interrupted() -> int:
    try:
        print("gcal: interrupted", file=sys.stderr)
    except (BrokenPipeError, OSError):
        pass
    return 130


def main(argv=None) -> int:
    """Run one ``gcal`` command; returns the exit status (0, 2 bad input, 3 untrusted result, 130 Ctrl-C)."""
    stdout = sys.stdout
    sys.stdout = _PipeSafeStdout(stdout)
    try:
        # Floating-point trouble inside gcal's numerics is an error, never a RuntimeWarning on stderr
        # (underflow to zero is a correct IEEE result, not a failure); so are numpy's other runtime
        # warnings ("Mean of empty slice").
        with np.errstate(divide="raise", over="raise", invalid="raise", under="ignore"), \
                warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            args = parse_args(argv)
            if args.command is None:      # bare `gcal`: the help, as a request for it
                build_parser().print_help()
                code = 0
            else:
                code = args.run(args)
        sys.stdout.flush()
        return code
    except GcalInputError as exc:
        return _error(exc, 2)
    except (FloatingPointError, RuntimeWarning) as exc:
        return _error(f"the computation produced a non-finite number ({exc}); nothing was written", 3)
    except MemoryError:
        return _error("out of memory; nothing was written (use fewer configurations)", 2)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        return _error(f"{where}{exc.strerror or exc}; nothing was written", 2)
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as exc:
        if _by_ctrl_c(exc):
            return _interrupted()
        raise
    finally:
        sys.stdout = stdout


if _SIGINT_BEFORE is not None:
    signal.signal(signal.SIGINT, _SIGINT_BEFORE)
