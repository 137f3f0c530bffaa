"""``identify`` and ``calibrate`` with ``--model klipper-basic|klipper-extended``: Klipper's calibrations as gauges.

A delta robot file and its campaign (as ``gcal import klipper`` writes
them); Klipper's 6 or 9 parameters are fitted or analysed, the rest of the
geometry held at the robot file's values (docs/klipper.md, section 5).
Parameters are printed and written in Klipper's names and units (mm,
degrees).
"""
import math
import sys

from gcal.cli.common import json_text
from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit



def _inputs(args, where_robot: str):
    """The robot file, its reduced model and the campaign's data in mm. GcalInputError for anything else."""
    from gcal.estimation.klipper_gauge import gauge_data, reduced_model
    from gcal.io.delta_campaign import read_delta_campaign
    from gcal.io.delta_files import is_delta_file, read_delta_robot
    if args.robot is None or not is_delta_file(args.robot):
        raise GcalInputError(f"--model {args.model}: --robot must be a delta robot file (architecture = \"delta\"), "
                             f"got {args.robot or 'none'}")
    if args.data is None:
        raise GcalInputError(f"--model {args.model}: --data is required, the delta campaign of its heights")
    robot = read_delta_robot(args.robot, where_robot)
    model = reduced_model(robot, args.robot)
    data = gauge_data(read_delta_campaign(args.data))
    if len(data.heights) == 0:
        raise GcalInputError(f"campaign file {args.data}: no heights (probe_z or tool_z); Klipper's calibrations "
                             "need them")
    return robot, model, data


def _refuse(args, flags) -> None:
    """The flags of the full model that the Klipper gauges do not take, and a --method other than probe."""
    for flag in flags:
        if getattr(args, flag, None):
            raise GcalInputError(f"--{flag.replace('_', '-')}: not with --model {args.model}")
    if getattr(args, "method", None) not in (None, "probe"):
        raise GcalInputError(f"--method {args.method}: --model {args.model} takes a delta's heights and distances; "
                             "give --method probe or leave it out")


def _noise(args, data):
    """``--noise probe=…[,distance=…]`` (m) → :class:`gcal.estimation.klipper_gauge.Weights`."""
    from gcal.estimation.klipper_gauge import weights
    from gcal.io.noise import Noise
    probe = distance = None
    if args.noise:
        items = args.noise.split(",")
        rest = [i for i in items if i.partition("=")[0].strip() != "distance"]
        for item in items:
            if item.partition("=")[0].strip() == "distance":
                distance = _sigma(item.partition("=")[2])
        if any(i.partition("=")[0].strip() != "probe" for i in rest):
            raise GcalInputError(f"--noise: --model {args.model} takes probe=σ and distance=σ (m), got "
                                 f"{args.noise[:60]!r}")
        if rest:
            probe = Noise.parse(",".join(rest)).probe
    if distance is not None and probe is None:
        raise GcalInputError("--noise: distance=σ needs probe=σ too (the heights' σ)")
    return weights(data, probe, distance, args.model)


def _sigma(text):
    from gcal.io.noise import MAX_SIGMA, MIN_SIGMA
    try:
        value = float(text)
    except ValueError:
        raise GcalInputError(f"--noise: distance must be a number, got {text.strip()[:40]!r}") from None
    if not MIN_SIGMA <= value <= MAX_SIGMA:
        raise GcalInputError(f"--noise: distance={text.strip()[:40]} m is not a plausible standard deviation "
                             f"(expected {MIN_SIGMA:g} to {MAX_SIGMA:g} m)")
    return value


def cmd_calibrate_klipper(args):
    """``gcal calibrate --model klipper-*``: fit, write RESULT.json and the robot file, print. Exit 3 if untrusted."""
    from gcal.estimation.klipper_gauge import calibrate_gauge, chi2_test, fitted_robot, result_json
    from gcal.io.delta_files import delta_toml
    from gcal.model.klipper_delta import Unreachable
    _refuse(args, ("report", "report_frame", "holdout", "drift", "robust", "gauge", "encoder_offsets",
                   "steps_per_metre", "counts_per_turn"))
    if getattr(args, "leg_units", "m") != "m":
        raise GcalInputError(f"--leg-units {args.leg_units}: not with --model {args.model}; a delta campaign's "
                             "readings are in m")
    if args.noise_scale != "stated":
        raise GcalInputError(f"--noise-scale {args.noise_scale}: not with --model {args.model}; without --noise "
                             "σ is the fit's own estimate already")
    robot, start, data = _inputs(args, args.robot)
    w = _noise(args, data)
    unit = OutputUnit(inputs={"--data": args.data, "--robot": args.robot})
    unit.expect_file("--out", args.out)
    unit.expect_file("--robot-out", args.robot_out)
    if args.plots is not None:
        from gcal.report.klipper_plots import FILES
        unit.expect_dir("--plots", args.plots, allowed=lambda name: name in FILES)
    try:
        fit = calibrate_gauge(args.model, start, data, w)
    except Unreachable as exc:
        raise GcalInputError(f"{args.robot}: {exc} at the campaign's readings") from None
    test = chi2_test(fit, w.stated)
    why = _distrust(fit, test, w)
    if args.out:
        unit.add_text("--out", json_text(result_json(args.model, start, fit, test, w)))
    if args.robot_out and (why is None or args.force):
        unit.add_text("--robot-out", delta_toml(fitted_robot(robot, fit.model),
                                                f"Calibrated by gcal calibrate --model {args.model}."))
    if args.plots:
        unit.add_dir("--plots", lambda directory: _figures(directory, args.model, fit, w, data))
    unit.commit()
    print_gauge_fit(args.model, args.data, start, fit, test, w, data)
    if args.plots:
        print(f"wrote {len(FILES)} files to {args.plots}")     # FILES: imported above with --plots
    for flag, path in (("--out", args.out), ("--robot-out", args.robot_out)):
        if path and flag in unit.added:
            print(f"wrote {path}")
    if why is None:
        return 0
    kept = f"; {args.robot_out} not written (--force writes it)" if args.robot_out and not args.force else ""
    print(f"gcal: the calibration is not to be trusted: {why}{kept}", file=sys.stderr)
    return 3


def _figures(directory, model_name, fit, w, data) -> None:
    """The gauge's two figures: how well its ν knows σ, and every combination's σ on its data (the noise used)."""
    from gcal.estimation.klipper_identify import identifiability
    from gcal.report.klipper_plots import gauge_figures
    scale = 1.0 if w.stated or fit.dof < 1 else fit.noise_scale
    cases = []
    for label, with_d in (("heights", False), ("heights and distances", True)):
        if with_d and (model_name != "klipper-extended" or not len(data.distances)):
            continue
        a = identifiability(fit.model, data.observations(w.height * scale, w.distance * scale, with_d), fit.names)
        cases.append((label, a.sigmas, len(a.undetermined)))
    n = len(data.heights) + (len(data.distances) if model_name == "klipper-extended" else 0)
    source = "stated" if w.stated else "the fit's own estimate"
    gauge_figures(directory, (n, len(fit.names)), cases,
                  f"--model {model_name}: what the data determine (height σ {w.height * scale:.3g} mm, {source})")


def _distrust(fit, test, w) -> str | None:
    if not fit.converged:
        return fit.message
    if fit.dof < 1:
        return (f"{len(fit.names)} parameters from {len(fit.names)} measurements: no degree of freedom is left, "
                "so neither the fit nor σ can be checked")
    if w.stated and not test["passed"]:
        return (f"χ² {fit.cost:.4g} for {fit.dof} {_dof(fit.dof)} is outside its 99.9 % interval "
                f"[{test['chi2_interval_999'][0]:.3g}, {test['chi2_interval_999'][1]:.3g}]: the residuals are "
                f"{fit.noise_scale:.3g}× the stated noise; check --noise, or the model cannot express the printer")
    return None


def _dof(n: int) -> str:
    return "degree of freedom" if n == 1 else "degrees of freedom"


def _counts(data, model_name) -> str:
    n_d = len(data.distances) if model_name == "klipper-extended" else 0
    return f"{len(data.heights)} heights" + (f" and {n_d} distances" if n_d else "")


def print_gauge_fit(model_name, data_path, start, fit, test, w, data) -> None:
    print(f"calibrate --model {model_name}: Klipper's {len(fit.names)} parameters from {_counts(data, model_name)} "
          f"({data_path}), the rest of the geometry held at the robot file's")
    noise = (f"height σ {w.height:.3g} mm (stated)" if w.stated else
             f"the fit's own estimate from its residuals, height σ {w.height * fit.noise_scale:.3g} mm"
             if fit.dof > 0 else "not stated, and no degree of freedom to estimate it")
    print(f"status {fit.status}; noise: {noise}")
    print(f"  {'parameter':14s} {'estimate':>12s} {'start':>12s} {'σ':>10s}")
    for name, value, nominal, std in zip(fit.names, fit.model.vector(fit.names), start.vector(fit.names), fit.std):
        unit = "°" if name.startswith("angle") else "mm"
        print(f"  {name:14s} {value:12.6f} {nominal:12.6f} {std:10.6f} {unit}")
    print(f"  Σ squared height errors {fit.height_sse:.3e} mm²")
    if fit.dof < 1:
        print(f"no degree of freedom left: probe at least {test['points_for_sigma_within_20_percent']} points "
              "to know σ within 20 %")
        return
    if w.stated:
        low, high = test["chi2_interval_999"]
        verdict = "inside" if test["passed"] else "outside"
        print(f"χ² {fit.cost:.3g} for {fit.dof} {_dof(fit.dof)}, {verdict} its 99.9 % interval "
              f"[{low:.3g}, {high:.3g}]: residuals {fit.noise_scale:.2f}× the stated noise")
    else:
        print("χ² test: none, the noise is the fit's own estimate (give --noise probe=σ to test the fit against it)")
    low, high = test["sigma_interval_95"]
    print(f"the noise{'' if w.stated else ', so every σ,'} is known from {fit.dof} {_dof(fit.dof)}: the true σ "
          f"is {low:.2f} to {high:.2f} times the fit's (95 %); "
          f"{test['points_for_sigma_within_20_percent']} measurements would bring that within 20 %")


def cmd_identify_klipper(args):
    """``gcal identify --model klipper-*``: what the campaign's heights (and distances) determine and confuse."""
    from gcal.cli.klipper_report import print_identify
    from gcal.estimation.klipper_identify import identify_report
    _refuse(args, ("order", "configs"))
    if args.frame != "base":
        raise GcalInputError(f"--frame {args.frame}: not with --model {args.model}: heights are in the bed's frame")
    robot, model, data = _inputs(args, args.robot)
    w = _noise(args, data)
    unit = OutputUnit(inputs={"--data": args.data, "--robot": args.robot})
    unit.expect_file("--json", args.json)
    report = identify_report(args.model, model, data, w)
    if args.json:
        unit.add_text("--json", json_text(report.to_json()))
    unit.commit()
    print_identify(report, args.data)
    return 0 if math.isfinite(report.noise_mm) else 3


DEFAULT_MC_POINTS = 37          # Klipper's 7 default points and 30 drawn in the disc


def cmd_montecarlo_klipper(args):
    """``gcal montecarlo --model klipper-*``: simulated heights, refits, mean NEES against its 99.9 % interval."""
    from gcal.cli.common import progress_bar
    from gcal.estimation.klipper_gauge import MODELS, reduced_model
    from gcal.io.delta_files import is_delta_file, read_delta_robot
    from gcal.io.noise import Noise
    from gcal.planning.klipper_monte_carlo import klipper_montecarlo
    _refuse(args, ("scheduler", "workers"))
    if args.robot is None or not is_delta_file(args.robot):
        raise GcalInputError(f"--model {args.model}: --robot must be a delta robot file (architecture = \"delta\"), "
                             f"got {args.robot or 'none'}")
    names = MODELS[args.model]
    n = DEFAULT_MC_POINTS if args.configs is None else args.configs
    if n < max(7, len(names) + 1):
        raise GcalInputError(f"--configs {n}: --model {args.model} probes Klipper's 7 points and more, at least "
                             f"{max(7, len(names) + 1)} for {len(names)} parameters and a degree of freedom")
    if args.noise and any(i.partition("=")[0].strip() != "probe" for i in args.noise.split(",")):
        raise GcalInputError(f"--noise: --model {args.model} takes probe=σ (m), got {args.noise[:60]!r}")
    sigma_mm = Noise.parse(args.noise).probe * 1e3
    robot = read_delta_robot(args.robot)
    nominal = reduced_model(robot, args.robot)
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--json", args.json)
    radius = robot.print_radius * 1e3
    with progress_bar(total=args.trials, desc="montecarlo", unit="trial") as bar:
        mc = klipper_montecarlo(nominal, names, radius, n, args.trials, args.seed, sigma_mm,
                                progress=lambda: bar.update(1))
    if args.json:
        unit.add_text("--json", json_text(mc.to_json()))
    unit.commit()
    low, high = mc.interval
    print(f"montecarlo --model {args.model}: {args.trials} trials of {n} probe points (Klipper's 7 and {n - 7} "
          f"drawn in the disc of print_radius {radius:g} mm), probe σ {sigma_mm:g} mm, noise stated")
    print(f"mean NEES {mc.mean_nees:.2f} for {len(names)} parameters, 99.9 % interval [{low:.2f}, {high:.2f}]: "
          f"{'inside' if mc.inside else 'outside'}")
    if mc.inside:
        return 0
    print("gcal: the reported σ is not honest: the mean NEES is outside its 99.9 % interval", file=sys.stderr)
    return 3
