"""The ``gcal`` command's argument parser: every command and flag (docs/cli.md), help texts and examples."""
import argparse
import sys

from gcal.io.campaign import MAX_CONFIGURATIONS
from gcal.cli.importing import add_import
from gcal.cli.common import (FRAME_CHOICES, MAX_ROBOT_ERROR, MAX_SEED, MAX_TRIALS, MODEL_CHOICES, MODEL_HELP,
                             add_reading_units, spec_of)
from gcal.errors import GcalInputError
from gcal.io.reach import REACH_MARGIN
from gcal.io.methods import METHODS
from gcal.io.noise import Noise
from gcal.planning.scheduler_timeout import DEFAULT_TIMEOUT as DEFAULT_SCHEDULER_TIMEOUT, MAX_TIMEOUT as MAX_SCHEDULER_TIMEOUT


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message):
        raise GcalInputError(message)


class _Version(argparse.Action):
    """``--version``: the version, read from the package's metadata only when asked for (it costs the start-up
    of every other command some 20 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        import gcal
        sys.stdout.write(f"gcal {gcal.__version__}\n")
        parser.exit()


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




class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Examples and exit codes as written; flag help wrapped at spaces only, so ``2e-6`` stays whole."""

    def _split_lines(self, text, width):
        import textwrap
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False, break_long_words=False)




SEED = _integer(0, MAX_SEED, "a non-negative integer")
CONFIGS = _integer(1, MAX_CONFIGURATIONS, "a number of configurations")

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



def _command(name):
    """The ``run`` of command ``name``: ``gcal.cli.cmd_<name>``, looked up when it runs (so tests may replace it)."""
    def run(args):
        return getattr(sys.modules["gcal.cli"], f"cmd_{name}")(args)
    return run


def _method_options(q, required=True):
    q.add_argument("--method", required=required,
                   help=f"measurement method, one of {', '.join(METHODS)} (required)")
    q.add_argument("--locked", help="locked joints, one lock set each, e.g. U1,S4 (method locked; default U1,S4)")
    q.add_argument("--encoders", help="measured U-joint angles i.j (angle j of U-joint i), e.g. 1.1,1.2,3.1 "
                                      "(method encoders; default 1.1)")
    q.add_argument("--encoder-offsets", action="store_true",
                   help="also estimate the encoders' zero offsets t<j>off<i>, rad (not in the paper; default off)")
    q.add_argument("--reflectors", type=int, metavar="N",
                   help="reflectors on the platform, r1…rN, 3 to 12 (method reflectors; default 3)")


def _parallel_options(q):
    q.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    q.add_argument("--scheduler", help="run on a Dask cluster: address of its scheduler, tcp://HOST:PORT "
                                       "(default: none, local processes)")
    q.add_argument("--scheduler-timeout", type=_real(1e-3, MAX_SCHEDULER_TIMEOUT, unit=" s"),
                   default=DEFAULT_SCHEDULER_TIMEOUT, metavar="SECONDS",
                   help="seconds that connecting to --scheduler may take: the connection, the handshake and the "
                        f"first response, all within this deadline (default {DEFAULT_SCHEDULER_TIMEOUT:g})")


def _add_identify(sub):
    """The ``gcal identify`` subcommand and its flags (docs/cli.md)."""
    q = sub.add_parser("identify", help="identifiable parameters of a method (QR in priority order)")
    _method_options(q)
    q.add_argument("--robot", help="robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--configs", type=CONFIGS,
                   help="number of random configurations (default: about four equations per parameter, eight for a single encoder angle)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the random configurations (default 0)")
    q.add_argument("--order", help="file with a priority order, every parameter name once, separated by spaces, "
                                   "commas or new lines (default: the paper's order, docs/model.md)")
    q.add_argument("--frame", choices=FRAME_CHOICES, default="base",
                   help="base: positions and poses measured in the base frame, the paper's convention; "
                        "estimate: in an instrument's own frame, whose pose (and for method pose the measured "
                        "target's pose on the platform) are six (twelve) more unknowns (default base)")
    q.add_argument("--json", help="also write the result as JSON to this file (default: none)")
    _klipper_model_options(q, identify=True)
    q.set_defaults(run=_command("identify"))


def _add_simulate(sub):
    """The ``gcal simulate`` subcommand and its flags (docs/cli.md)."""
    q = sub.add_parser("simulate", help="a synthetic campaign measured on a perturbed robot")
    _method_options(q)
    q.add_argument("--robot", help="nominal robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--truth", help="where to write the true robot TOML (default: beside --out, .truth.toml)")
    q.add_argument("--configs", type=CONFIGS,
                   help="number of configurations (default: about four equations per parameter, eight for a single encoder angle)")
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
    q.set_defaults(run=_command("simulate"))


def _add_calibrate(sub):
    """The ``gcal calibrate`` subcommand and its flags (docs/cli.md)."""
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
    q.add_argument("--drift", choices=("time", "temperature"),
                   help="also estimate a linear drift of the measured points in the instrument frame, m per hour "
                        "(time: the tracker_time or time column) or m per kelvin (temperature: temperature_c) "
                        "(default: none)")
    add_reading_units(q)
    q.add_argument("--max-iterations", type=int, default=100,
                   help="most Levenberg-Marquardt iterations (default 100)")
    q.add_argument("--plots", help="directory to write the figures into, PNG (default: none)")
    q.add_argument("--report", action="store_true",
                   help="also write DIR/report.html, one self-contained page (needs --plots; default off)")
    q.add_argument("--report-frame", metavar="robot|best-fit-base|best-fit:A1,A3,A5",
                   help="the frame the figures and the report show the base joints in: the robot file's, or the "
                        "best-fit frame of all (or the named) base joints, so that the joints that define the "
                        "robot's frame do not look like large corrections; the robot file written is in the "
                        "robot's own frame either way (needs --plots; default robot)")
    q.add_argument("--solver", choices=("schur", "gtsam"), default="schur",
                   help="linear solver of each step: schur, the poses eliminated in a batch and the reduced system "
                        "solved by GTSAM; gtsam, GTSAM's elimination of the whole graph (default schur)")
    q.add_argument("--gauge", help="parameters to hold at their nominal values, comma-separated names, instead of "
                                   "those the campaign's information leaves undetermined in the priority order; "
                                   "refused unless admissible (default: from the campaign)")
    _klipper_model_options(q)
    q.set_defaults(run=_command("calibrate"))


def _klipper_model_options(q, identify=False):
    """``--model`` (and for identify the campaign and noise it analyses): Klipper's calibrations on a delta."""
    q.add_argument("--model", choices=MODEL_CHOICES, default="full", help=MODEL_HELP)
    if identify:
        q.add_argument("--data", help="--model klipper-*: the delta campaign CSV whose heights and distances are "
                                      "analysed (default: none)")
        q.add_argument("--noise", help="--model klipper-*: probe=σ[,distance=σ] in m, the probe's and the "
                                       "distances' noise (default: the fit's own estimate from the campaign)")


def _add_montecarlo(sub):
    """The ``gcal montecarlo`` subcommand and its flags (docs/cli.md)."""
    q = sub.add_parser("montecarlo", help="repeat simulate and calibrate: is the reported σ honest?")
    _method_options(q)
    q.add_argument("--trials", type=_integer(2, MAX_TRIALS), default=200,
                   help="number of simulated campaigns (default 200)")
    q.add_argument("--robot", help="nominal robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--configs", type=CONFIGS,
                   help="configurations per trial (default: about four equations per parameter, eight for a single encoder angle)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the first trial (default 0)")
    q.add_argument("--noise", help=NOISE_HELP)
    q.add_argument("--json", help="also write the result as JSON to this file (default: none)")
    _parallel_options(q)
    q.add_argument("--model", choices=MODEL_CHOICES, default="full", help=MODEL_HELP)
    q.set_defaults(run=_command("montecarlo"))


def _add_plan(sub):
    """The ``gcal plan`` subcommand and its flags (docs/cli.md)."""
    q = sub.add_parser("plan", help="choose the configurations to measure (optimal experiment design)")
    _method_options(q)
    q.add_argument("--robot", help="nominal robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--configs", type=int, required=True, help="number of configurations to plan (required)")
    q.add_argument("--pool", type=int, help="candidates sampled in the workspace (default 5000; on a delta, probe "
                                            "points drawn in the printable disc, default 2000)")
    q.add_argument("--candidates", help="CSV of candidate poses, target_px … target_qz, q1… optional "
                                        "(default: sampled, see --pool)")
    q.add_argument("--criterion", default="d",
                   help="d, a, e, o2, o4, o5, max-std or i, defined in docs/planning.md (default d)")
    q.add_argument("--noise", help=NOISE_HELP)
    q.add_argument("--seed", type=int, default=0, help="seed of the candidates and the search (default 0)")
    q.add_argument("--frame", choices=FRAME_CHOICES,
                   help="the calibration the prediction is for: estimate (methods position and pose): positions "
                        "and poses in an instrument's own frame, estimated with the geometry; base: in the base "
                        "frame, the paper's convention (default: as calibrate, estimate for methods position and "
                        "pose, else base)")
    q.add_argument("--workspace", metavar="x=H,y=H,z=H,rot=DEG | FILE.toml",
                   help="where candidates are sampled, as half-ranges about the home pose: x, y, z in m and rot "
                        "(roll, pitch and yaw) in degrees, a key left out keeps its default; or a TOML file with "
                        "those keys (default x=0.15,y=0.15,z=0.12,rot=20)")
    _parallel_options(q)
    q.add_argument("--out", required=True, help="plan CSV to write (required)")
    q.add_argument("--json", help="also write the prediction as JSON to this file (default: none)")
    q.add_argument("--plots", help="directory to write the figures into, PNG (default: none)")
    q.add_argument("--model", choices=MODEL_CHOICES, default="full",
                   help="a delta's probe points for: full, the full model; klipper-basic or klipper-extended, "
                        "Klipper's 6 or 9 parameters (default full)")
    q.set_defaults(run=_command("plan"))


def _add_paper(sub):
    """The ``gcal paper`` subcommand and its flags (docs/cli.md)."""
    q = sub.add_parser("paper", help="reproduce the paper's table as one HTML report with plots")
    q.add_argument("--robot", help="robot TOML file (default: the paper's Table 1 robot)")
    q.add_argument("--seed", type=SEED, default=0, help="seed of the random configurations (default 0)")
    q.add_argument("--out", default="gcal-paper.html", help="HTML file to write (default gcal-paper.html)")
    q.set_defaults(run=_command("paper"))


def _add_export(sub):
    """The ``gcal export`` subcommand and its flags (docs/cli.md)."""
    q = sub.add_parser("export", help="write a robot file for a motion controller (LinuxCNC genhexkins, Klipper, "
                                      "or JSON)")
    q.add_argument("robot", metavar="ROBOT.toml", help="robot TOML file to export, e.g. the --robot-out of calibrate")
    q.add_argument("--format", required=True, choices=("linuxcnc", "json", "klipper"),
                   help="linuxcnc: HAL setp lines for genhexkins, with the INI values of the home and the joints as #ini "
                        "comment lines; "
                        "json: a flat, versioned file; klipper: a delta's [printer] and [stepper_*] settings to "
                        "paste into printer.cfg (required)")
    q.add_argument("--units", choices=("mm", "m"), default="mm",
                   help="length unit of the exported numbers, the machine's linear unit (default mm)")
    q.add_argument("--out", required=True, help="file to write (required)")
    q.set_defaults(run=_command("export"))


def build_parser():
    """The parser of every command; its ``--help`` texts are checked against docs/cli.md."""
    p = _Parser(prog="gcal", description="Geometric calibration of parallel robots on GTSAM factor graphs.")
    p.add_argument("--version", action=_Version,
                   help="print the version of gcal and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    for add in (_add_identify, _add_simulate, _add_calibrate, _add_montecarlo, _add_plan, _add_paper, _add_export):
        add(sub)
    add_import(sub, _Parser, _Formatter, _command)     # sets its own help formats and examples
    # Every --help ends with an example; the top level also gives the exit codes.
    for parser in (p, *(q for name, q in sub.choices.items() if name != "import")):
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
        spec_of(args)       # the paper's six-leg robot; with --robot the command checks against its legs
    if getattr(args, "noise", None) is not None and getattr(args, "model", "full") == "full":
        Noise.parse(args.noise)
    return args

