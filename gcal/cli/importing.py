"""``gcal import``: lab data as instruments write it, made into a gcal campaign.

One subcommand per kind of source: ``gcal import tracker`` (here) and
``gcal import klipper`` (:mod:`gcal.cli.klipper`); each reads its files,
checks everything, and writes its outputs through
:class:`gcal.io.files.OutputUnit` (all or nothing). Another source is one
more subcommand and its function.
"""
import argparse

from gcal.cli.klipper import add_klipper, import_klipper
from gcal.cli.common import add_reading_units, reading_units
from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit
from gcal.io.tracker_options import DEFAULT_COVERAGE, DEFAULT_ID_PATTERN, DEFAULT_TIME_TOLERANCE, FORMATS, JOINS, MAP_KEYS

TRACKER_EXAMPLE = ("example:\n  gcal import tracker --points leica.csv --readings readings.csv --coverage-factor 2 "
                   "--out campaign.csv")
IMPORT_EXAMPLE = ("examples:\n  gcal import tracker --points leica.csv --readings readings.csv --out campaign.csv\n"
                  "  gcal import klipper printer.cfg --robot-out printer.toml --out probes.csv")


def _positive(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text[:40]!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text[:40]!r}")
    return value


def add_import(sub, parser_class, formatter_class, command):
    """The ``gcal import`` command and its subcommands (docs/cli.md); ``command(name)`` makes a ``run``."""
    q = sub.add_parser("import", help="make gcal's campaign (and robot file) from other tools' files: laser-tracker "
                                      "exports, a delta printer's Klipper configuration")
    q.set_defaults(run=lambda args: q.error("say what to import: gcal import tracker … or gcal import klipper …"))
    sources = q.add_subparsers(dest="source", parser_class=parser_class, metavar="SOURCE")
    t = sources.add_parser("tracker", help="laser-tracker point exports (Leica, SpatialAnalyzer, any CSV) and the "
                                           "controller's readings file")
    t.add_argument("--points", action="append", required=True, metavar="EXPORT",
                   help="a tracker export file; give --points again for several, read in the order given (required)")
    t.add_argument("--readings", required=True,
                   help="the controller's CSV: q1 … qn on every row (in --leg-units), optional config and time "
                        "columns (required)")
    add_reading_units(t, encoders=False)
    t.add_argument("--out", required=True, help="campaign CSV to write (required)")
    t.add_argument("--format", choices=("auto",) + FORMATS, default="auto",
                   help="leica: a Leica-style CSV export; sa: a SpatialAnalyzer ASCII point export; csv: any CSV, "
                        "with --columns; auto: from the file's header (default auto)")
    t.add_argument("--columns", metavar="KEY=COLUMN,…",
                   help=f"format csv: which column holds what, keys {', '.join(MAP_KEYS)}; x, y, z required "
                        "(default: none)")
    t.add_argument("--length-units", choices=("mm", "m", "in"),
                   help="length unit of the coordinates and uncertainties, when the export does not say "
                        "(format csv, or sa without a units line; default: from the file)")
    t.add_argument("--scalar", choices=("first", "last"), default="first",
                   help="Leica Q0 … Q3: the quaternion's scalar first (Q0, Leica's order) or last (Q3) "
                        "(default first)")
    t.add_argument("--join", choices=JOINS, default="auto",
                   help="how points pair with readings: id, the configuration number in the target name and the "
                        "readings' config column; time, the nearest time stamp within --time-tolerance; order, row by "
                        "row; auto: id when every target holds one, else time when both files have times, else order "
                        "(default auto)")
    t.add_argument("--id-pattern", default=DEFAULT_ID_PATTERN,
                   help=f"regular expression finding the configuration number in a target name, its first group "
                        f"the number (default {DEFAULT_ID_PATTERN})")
    t.add_argument("--time-tolerance", type=_positive, default=DEFAULT_TIME_TOLERANCE,
                   help=f"largest time between a point and its reading, in seconds (default "
                        f"{DEFAULT_TIME_TOLERANCE:g})")
    t.add_argument("--reflector-pattern", metavar="REGEX",
                   help="several reflectors per configuration: a regular expression finding reflector j in each "
                        "target name, its first group the number (e.g. '_R(\\d+)$' for P017_R2); the points become "
                        "the columns r<j>_px r<j>_py r<j>_pz, paired by id or time (default: one point per "
                        "configuration, px py pz)")
    t.add_argument("--coverage-factor", type=_positive, default=DEFAULT_COVERAGE,
                   help=f"k of the exports' expanded uncertainties U = k·σ: each coordinate's σ is U/k "
                        f"(default {DEFAULT_COVERAGE:g}, Leica's U(95))")
    t.set_defaults(run=command("import"))
    add_klipper(sources, command, formatter_class)
    for parser in (q, t):
        parser.formatter_class = formatter_class
    q.epilog, t.epilog = IMPORT_EXAMPLE, TRACKER_EXAMPLE
    return q


def cmd_import(args):
    """``gcal import SOURCE``: the campaign CSV, written whole, or nothing and exit status 2."""
    if args.source == "tracker":
        return _import_tracker(args)
    if args.source == "klipper":
        return import_klipper(args)
    raise GcalInputError("say what to import: gcal import tracker … or gcal import klipper …")


def _import_tracker(args):
    from gcal.io.campaign import campaign_csv
    from gcal.io.tracker_exports import parse_column_map, read_points
    from gcal.io.tracker_import import import_tracker, read_readings
    column_map = parse_column_map(args.columns) if args.columns else None
    if column_map and args.format not in ("auto", "csv"):
        raise GcalInputError(f"--columns is for --format csv, not {args.format}")
    inputs = {f"--points {p}": p for p in args.points} | {"--readings": args.readings}
    unit = OutputUnit(inputs=inputs)
    unit.expect_file("--out", args.out)
    readings = read_readings(args.readings, reading_units(args))
    fmt = "csv" if column_map else args.format
    tables = [read_points(p, fmt, scalar=args.scalar, length_units=args.length_units, column_map=column_map)
              for p in args.points]
    campaign, summary = import_tracker(tables, readings, join=args.join, id_pattern=args.id_pattern,
                                       time_tolerance=args.time_tolerance, coverage_factor=args.coverage_factor,
                                       reflector_pattern=args.reflector_pattern)
    unit.add_text("--out", campaign_csv(campaign))
    unit.commit()
    _print_import(args, campaign, summary)
    return 0


def _print_import(args, campaign, summary):
    from gcal.factors.registry import infer_method
    joined = {"id": f"by configuration id ({args.id_pattern})", "order": "by row order",
              "time": f"by time stamp (within {args.time_tolerance:g} s)"}[summary.join]
    deleted = f", {summary.n_deleted} marked deleted left out" if summary.n_deleted else ""
    print(f"read {summary.n_points} points from {len(args.points)} export{'s' if len(args.points) > 1 else ''}"
          f"{deleted}, and {campaign.n} readings; paired {joined}")
    if summary.sigma_range is not None:
        lo, hi = summary.sigma_range
        print(f"σ of each coordinate = U/k with k = {summary.coverage_factor:g}: {lo * 1e6:.3g} to {hi * 1e6:.3g} µm")
    else:
        print("the exports give no uncertainties: calibrate weights every point by --noise position")
    print(f"wrote {args.out} ({campaign.n} configurations, method {infer_method(campaign) or 'legs only'})")
