"""Commands on measured data: ``calibrate`` (a campaign to a calibrated robot) and ``export`` (to a controller)."""
import os
import sys
from pathlib import Path

from gcal.cli.common import check_memory, json_text, progress_bar, reading_units
from gcal.cli.klipper import cmd_export_klipper
from gcal.cli.printing import print_calibration, print_repeats
from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit
from gcal.io.noise import Noise
from gcal.io.robot_file import load_robot, load_robot_file, robot_file_text, rods_per_reading


def cmd_calibrate(args):
    """``gcal calibrate``: check every input and output, calibrate, write the outputs as one unit, print.

    Exit status 3 (with RESULT.json written, ``--robot-out`` only with ``--force``) when the result is not
    to be trusted.
    """
    from gcal.api import load_campaign, setup_calibration
    from gcal.report.frames import parse_report_frame     # no matplotlib: the figures' module is loaded below
    if args.model != "full":
        from gcal.cli.klipper_model import cmd_calibrate_klipper
        return cmd_calibrate_klipper(args)
    # 1. options and inputs (the layout and the held-out rows are decided by gcal.api)
    if args.report and not args.plots:
        raise GcalInputError("--report needs --plots DIR to write the report into")
    if args.report_frame is not None and not args.plots:
        raise GcalInputError("--report-frame needs --plots DIR, the figures it is for")
    robot = load_robot_file(args.robot)
    report_frame = parse_report_frame(args.report_frame, robot.n_legs)
    campaign = load_campaign(args.data, robot.n_legs, reading_units(args), rods_per_reading(args.robot))
    noise = Noise.parse(args.noise)
    setup = setup_calibration(campaign, robot, noise=noise, method=args.method, frame=args.frame,
                              encoder_offsets=args.encoder_offsets, holdout=args.holdout, seed=args.seed,
                              robust=args.robust, max_iterations=args.max_iterations, noise_scale=args.noise_scale,
                              solver=args.solver, reach_margin=args.reach_margin, drift=args.drift,
                              gauge=None if args.gauge is None else [n.strip() for n in args.gauge.split(",") if n.strip()])
    check_memory(campaign.n, "calibrate")
    # 2. outputs: checked before the work
    unit = OutputUnit(inputs={"--data": args.data, "--robot": args.robot})
    unit.expect_file("--out", args.out)
    unit.expect_file("--robot-out", args.robot_out)
    if args.plots is not None:    # the figures' module loads matplotlib: only when figures are asked for
        from gcal.report.paper_report import CALIBRATION_FILES
        unit.expect_dir("--plots", args.plots, allowed=lambda name: name in CALIBRATION_FILES)
    # 3. the work (calibrate() first checks that the training rows are enough for the method)
    with progress_bar(desc="calibrate", unit="iteration", delay=2.0) as bar:
        fit = setup.run(progress=lambda it, cost: bar.update(1))
    result = fit.result
    # 4. outputs, as one unit, then the tables
    if args.out:
        unit.add_text("--out", json_text(fit.to_json()))
    if args.robot_out and (result.trusted or args.force):    # an untrusted robot is not written (exit 3)
        unit.add_text("--robot-out", robot_file_text(result.robot, args.robot))   # a delta's is a delta file
    if args.plots:
        _add_report(unit, args, fit, noise, report_frame)
    unit.commit()
    print_calibration(result, fit.before, fit.after)
    print_repeats(fit.repeats)
    if args.plots:
        print(f"wrote {len(os.listdir(unit.path('--plots')))} files to {args.plots}")
    for flag, path in (("--out", args.out), ("--robot-out", args.robot_out)):
        if path and flag in unit.added:
            print(f"wrote {path}")
    if result.trusted:
        return 0
    why = "; ".join(x for x in (None if result.converged else result.message, result.frame_advice,
                                   result.fit.advice) if x)
    kept = (f"; {args.robot_out} not written (--force writes it)" if args.robot_out and not args.force else "")
    print(f"gcal: the calibration is not to be trusted: {why}{kept}", file=sys.stderr)
    return 3


def _add_report(unit, args, fit, noise, report_frame=None):
    """The figures (and with ``--report`` the HTML page) into ``--plots``, as part of the output unit."""
    from gcal.report.paper_report import calibration_report, provenance_of
    provenance = provenance_of({"campaign": args.data, "robot": args.robot}, noise, args.argv)
    held_out = fit.campaign.subset(fit.held_out) if fit.held_out.size else None
    unit.add_dir("--plots", lambda directory: calibration_report(
        directory, fit.result, fit.problem, fit.before, fit.after, held_out_campaign=held_out,
        write_html=args.report, provenance=provenance, report_frame=report_frame))


def cmd_export(args):
    """``gcal export``: a robot file for a motion controller (LinuxCNC genhexkins, Klipper, or JSON)."""
    from gcal.api import export
    from gcal.io.controllers import source_of
    if args.format == "klipper":
        return cmd_export_klipper(args)
    if rods_per_reading(args.robot) == 2:
        raise GcalInputError(f"{args.robot}: a delta robot file exports with --format klipper only")
    robot_path = Path(args.robot)
    robot = load_robot(robot_path)
    unit = OutputUnit(inputs={"ROBOT.toml (the robot file being exported)": args.robot})
    unit.expect_file("--out", args.out)
    unit.add_text("--out", export(robot, args.format, args.units, source_of(robot_path)))
    unit.commit()
    print(f"wrote {args.out} ({args.format}, {robot.name}, lengths in {args.units})")
    return 0
