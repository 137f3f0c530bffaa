"""``gcal import klipper`` and ``gcal export --format klipper``: a delta printer's Klipper files in and out.

The import reads printer.cfg (with its ``[include]`` files and SAVE_CONFIG
block) and writes a delta robot file and a campaign of its saved probe data;
the export fits Klipper's reduced model to a delta robot file and says what
that model cannot express (docs/klipper.md). Both write through one
:class:`gcal.io.files.OutputUnit` (all or nothing).
"""
import argparse
import sys

from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit

KLIPPER_EXAMPLE = ("example:\n  gcal import klipper printer.cfg --robot-out printer.toml --out probes.csv")
DEFAULT_EFFECTOR_RADIUS = 0.03    # m, the effector's ball joints from the tool point (not in printer.cfg)
DEFAULT_ROD_SPACING = 0.05        # m, between the two rods of a carriage (not in printer.cfg)


def _length(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a length in m, got {text[:40]!r}") from None
    if not 0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a length in (0, 1] m, got {text[:40]!r}")
    return value


def add_klipper(sources, command, formatter_class):
    """The ``gcal import klipper`` subcommand, on the ``import`` command's ``sources``."""
    k = sources.add_parser("klipper", help="a delta printer's Klipper printer.cfg: geometry, steppers, saved "
                                           "probe heights and distances")
    k.add_argument("config", metavar="printer.cfg", help="Klipper configuration file (its [include] files and "
                                                         "SAVE_CONFIG block are read too)")
    k.add_argument("--robot-out", required=True, help="delta robot TOML file to write (required)")
    k.add_argument("--out", required=True, help="campaign CSV to write: one row per saved height and distance "
                                                "(required)")
    k.add_argument("--name", help="robot name (default: the configuration file's name)")
    k.add_argument("--effector-radius", type=_length, default=DEFAULT_EFFECTOR_RADIUS,
                   help=f"distance of the effector's ball joints from the tool point, m; Klipper's model does not "
                        f"need it (default {DEFAULT_EFFECTOR_RADIUS:g})")
    k.add_argument("--rod-spacing", type=_length, default=DEFAULT_ROD_SPACING,
                   help=f"distance between the two rods of a carriage or crank, m; Klipper's model does not need it "
                        f"(default {DEFAULT_ROD_SPACING:g})")
    k.set_defaults(run=command("import"))
    k.formatter_class = formatter_class
    k.epilog = KLIPPER_EXAMPLE
    return k


def _warn(lines) -> None:
    for line in lines:
        print("gcal: warning: " + " ".join(line.split()), file=sys.stderr)


def import_klipper(args):
    from pathlib import Path

    from gcal.io.delta_files import delta_campaign_csv, delta_toml
    from gcal.io.klipper import read_klipper_printer
    from gcal.model.klipper_delta import Unreachable
    from gcal.model.delta import MM, from_klipper
    printer = read_klipper_printer(args.config)
    unit = OutputUnit(inputs={"printer.cfg": args.config})
    unit.expect_file("--robot-out", args.robot_out)
    unit.expect_file("--out", args.out)
    name = args.name or Path(args.config).stem
    if len(name) > 200 or any(ord(ch) < 32 for ch in name):
        raise GcalInputError("--name: must be one line of at most 200 characters")
    if printer.kinematics == "rotary_delta":
        return import_rotary(args, printer, unit, name)
    robot = from_klipper(printer.delta, name, printer.print_radius * MM, args.effector_radius, args.rod_spacing,
                         probe_offset=(printer.probe_offset[0] * MM, printer.probe_offset[1] * MM, 0.0))
    data = printer.probe
    for kind, stable in (("height", data.height_stable), ("manual_height", data.manual_stable),
                         ("distance", data.distance_stable[0]), ("distance", data.distance_stable[1])):
        try:
            printer.delta.position(stable)                         # every saved point must be reachable
        except Unreachable as exc:
            raise GcalInputError(f"{args.config}: [delta_calibrate] saved {kind} positions: {exc}") from None
    d = printer.delta
    comment = (f"Imported by gcal import klipper from {Path(args.config).name}: Klipper's reduced model with\n"
               f"delta_radius {d.radius:.6f} mm, arms {', '.join(f'{a:.6f}' for a in d.arms)} mm,\nendstops "
               f"{', '.join(f'{e:.6f}' for e in d.endstops)} mm, angles {', '.join(f'{a:.6f}' for a in d.angles)} deg."
               "\n"
               f"Exact parallelograms: effector joints {args.effector_radius:g} m from the tool point, rods "
               f"{args.rod_spacing:g} m apart (assumed).")
    unit.add_text("--robot-out", delta_toml(robot, comment))
    unit.add_text("--out", delta_campaign_csv(printer, robot.step_distances))
    _warn(printer.warnings)
    unit.commit()
    p = printer.probe
    print(f"read {args.config}: kinematics delta, delta_radius {d.radius:.6f} mm, print_radius "
          f"{printer.print_radius:g} mm, step distances {', '.join(f'{s:.6g}' for s in d.step_distances)} mm")
    print(f"wrote {args.robot_out} (delta {name!r}) and {args.out}: {len(p.heights)} probed heights, "
          f"{len(p.manual)} manual heights, {len(p.distances)} distances")
    return 0


def import_rotary(args, printer, unit, name):
    """The rotary delta's part of ``gcal import klipper``: its robot file and campaign (crank angles, rad)."""
    from pathlib import Path

    from gcal.io.delta_files import delta_campaign_csv
    from gcal.io.rotary_delta_files import rotary_delta_toml
    from gcal.model.delta import MM
    from gcal.model.klipper_delta import Unreachable
    from gcal.model.rotary_delta import from_klipper_rotary
    k, data = printer.rotary, printer.probe
    try:
        robot = from_klipper_rotary(k, name, printer.print_radius * MM, args.effector_radius, args.rod_spacing,
                                    probe_offset=(printer.probe_offset[0] * MM, printer.probe_offset[1] * MM, 0.0))
    except Unreachable:
        raise GcalInputError(f"{args.config}: [printer] print_radius: the arms cannot reach the bed at every point "
                             f"of the printable disc of {printer.print_radius:g} mm") from None
    for kind, stable in (("height", data.height_stable), ("manual_height", data.manual_stable),
                         ("distance", data.distance_stable[0]), ("distance", data.distance_stable[1])):
        try:
            k.position(stable)                                     # every saved point must be reachable
        except Unreachable as exc:
            raise GcalInputError(f"{args.config}: [delta_calibrate] saved {kind} positions: {exc}") from None
    comment = (f"Imported by gcal import klipper from {Path(args.config).name}: Klipper's rotary delta with\n"
               f"shoulder_radius {k.shoulder_radius:.6f} mm, shoulder_height {k.shoulder_height:.6f} mm, upper arms "
               f"{', '.join(f'{a:.6f}' for a in k.upper_arms)} mm,\nlower arms {', '.join(f'{a:.6f}' for a in k.lower_arms)}"
               f" mm, endstops {', '.join(f'{e:.6f}' for e in k.endstops)} mm, angles "
               f"{', '.join(f'{a:.6f}' for a in k.angles)} deg.\n"
               f"Exact parallelograms: effector joints {args.effector_radius:g} m from the tool point, rods "
               f"{args.rod_spacing:g} m apart along each crank axis (assumed).\n"
               "Readings: the crank's turn up from its endstop angle, rad (minus steps since the endstop times "
               "step_angle).")
    unit.add_text("--robot-out", rotary_delta_toml(robot, comment))
    unit.add_text("--out", delta_campaign_csv(printer, -robot.step_angles))
    _warn(printer.warnings)
    unit.commit()
    print(f"read {args.config}: kinematics rotary_delta, shoulder_radius {k.shoulder_radius:.6f} mm, print_radius "
          f"{printer.print_radius:g} mm, step angles {', '.join(f'{s:.6g}' for s in k.step_angles)} rad")
    print(f"wrote {args.robot_out} (rotary delta {name!r}) and {args.out}: {len(data.heights)} probed heights, "
          f"{len(data.manual)} manual heights, {len(data.distances)} distances")
    return 0


def cmd_export_klipper(args):
    """``gcal export R.toml --format klipper``: Klipper's reduced model fitted to a delta, and what it leaves."""
    from gcal.estimation.klipper_fit import project_to_klipper
    from gcal.io.delta_files import is_delta_file, read_delta_robot
    from gcal.io.klipper_export import klipper_block
    from gcal.io.rotary_delta_files import is_rotary_delta_file
    from gcal.model.klipper_delta import Unreachable
    if args.units != "mm":
        raise GcalInputError("--units: Klipper's settings are in mm; give --units mm or leave it out")
    if is_rotary_delta_file(args.robot):
        return _export_rotary(args)
    if not is_delta_file(args.robot):
        raise GcalInputError(f"{args.robot}: --format klipper exports a delta robot file "
                             "(architecture = \"delta\"); Klipper drives no other kind of robot gcal models")
    robot = read_delta_robot(args.robot)
    unit = OutputUnit(inputs={"ROBOT.toml (the robot file being exported)": args.robot})
    unit.expect_file("--out", args.out)
    try:
        proj = project_to_klipper(robot)
    except Unreachable as exc:
        raise GcalInputError(f"{args.robot}: {exc}") from None
    if not proj.fit.converged:
        print(f"gcal: error: Klipper's model did not converge on {args.robot} ({proj.fit.message}); "
              "nothing was written", file=sys.stderr)
        return 3
    um = 1e3
    unit.add_text("--out", klipper_block(proj.fit.model, robot.name, robot.print_radius * 1e3, proj.n_points,
                                         proj.height_error_max * um, proj.height_error_rms * um,
                                         proj.xy_error_max * um))
    unit.commit()
    m = proj.fit.model
    print(f"wrote {args.out} (klipper, {robot.name}): delta_radius {m.radius:.6f} mm, arms "
          f"{', '.join(f'{a:.6f}' for a in m.arms)} mm, endstops {', '.join(f'{e:.6f}' for e in m.endstops)} mm")
    _print_left(robot, proj)
    return 0


def _export_rotary(args):
    """``gcal export R.toml --format klipper`` of a rotary delta robot file: Klipper's rotary_delta model."""
    from gcal.estimation.klipper_rotary_fit import project_rotary_to_klipper
    from gcal.io.klipper_export import rotary_klipper_block
    from gcal.io.rotary_delta_files import read_rotary_delta_robot
    from gcal.model.klipper_delta import Unreachable
    robot = read_rotary_delta_robot(args.robot)
    unit = OutputUnit(inputs={"ROBOT.toml (the robot file being exported)": args.robot})
    unit.expect_file("--out", args.out)
    try:
        proj = project_rotary_to_klipper(robot)
    except Unreachable as exc:
        raise GcalInputError(f"{args.robot}: {exc}") from None
    if not proj.converged:
        print(f"gcal: error: Klipper's rotary model did not converge on {args.robot}; nothing was written",
              file=sys.stderr)
        return 3
    um, m = 1e3, proj.model
    unit.add_text("--out", rotary_klipper_block(m, robot.name, robot.print_radius * 1e3, proj.n_points,
                                                proj.height_error_max * um, proj.height_error_rms * um,
                                                proj.xy_error_max * um))
    unit.commit()
    print(f"wrote {args.out} (klipper rotary_delta, {robot.name}): shoulder_radius {m.shoulder_radius:.6f} mm, "
          f"shoulder_height {m.shoulder_height:.6f} mm, upper arms {', '.join(f'{a:.6f}' for a in m.upper_arms)} mm, "
          f"lower arms {', '.join(f'{a:.6f}' for a in m.lower_arms)} mm")
    _print_left(robot, proj)
    return 0


def _print_left(robot, proj):
    """The line saying what Klipper's model cannot express of ``robot``: the projection ``proj``'s errors."""
    um = 1e3
    print(f"what Klipper's model cannot express, over print_radius {robot.print_radius * 1e3:g} mm "
          f"({proj.n_points} points on the bed): bed-height error {proj.height_error_max * um:.2f} µm max, "
          f"{proj.height_error_rms * um:.2f} µm RMS; xy error {proj.xy_error_max * um:.2f} µm max")
