"""Commands on synthetic data: ``simulate`` (a campaign measured on a perturbed robot) and ``montecarlo``."""
from gcal.io.campaign import campaign_csv
from gcal.cli.common import check_configurations, json_text, progress_bar, spec_of, truth_path
from gcal.cli.printing import noise_text, print_montecarlo
from gcal.cli.klipper_model import cmd_montecarlo_klipper
from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit
from gcal.io.noise import Noise
from gcal.planning.parallel import check_scheduler, check_workers
from gcal.io.robot_file import load_robot_file, robot_file_text, robot_toml, rods_per_reading
from gcal.planning.scheduler import check_scheduler, probe


def cmd_simulate(args):
    """``gcal simulate``: a campaign and, beside it, the true robot it was measured on (both or neither)."""
    from gcal.api import simulate, true_frames
    robot = load_robot_file(args.robot)
    spec = spec_of(args, robot)
    noise = Noise.parse(args.noise)
    instrument, target = true_frames(spec, args.instrument_frame or None, args.target_frame or None)
    if args.plan is not None and instrument is not None:
        raise GcalInputError("--plan measures in the base frame (a plan file does not say which frame it was made for): "
                             "leave out --instrument-frame and --target-frame")
    if args.plan is not None:
        return _simulate_plan(args, spec, robot, noise)
    check_configurations(args, spec, "simulate")
    n = spec.default_configurations() if args.configs is None else args.configs
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--out", args.out)
    truth = truth_path(args)
    unit.expect_file("--truth", truth)
    with progress_bar(total=n, desc="simulate", unit="configuration", delay=2.0) as bar:
        sim = simulate(spec, robot, n_configs=n, seed=args.seed, noise=False if args.noise_free else noise,
                       length_error=args.length_error, angle_error=args.angle_error, instrument_frame=instrument,
                       target_frame=target, progress=bar.update)
    unit.add_text("--out", campaign_csv(sim.campaign, rods_per_reading(args.robot)))   # both or neither
    unit.add_text("--truth", truth_text(sim, args.robot))
    unit.commit()
    print(f"wrote {args.out} ({sim.campaign.n} configurations, method {spec.describe()}, "
          f"{'noise-free' if args.noise_free else 'noise ' + noise_text(noise)}"
          f"{', in the instrument frame ' + args.instrument_frame if instrument is not None else ''})")
    _print_truth(args, truth, sim)
    return 0


def truth_text(sim, source) -> str:
    """The true robot's file, of the kind of the nominal robot file ``source`` (a delta's is a delta file)."""
    text = sim.truth_toml()
    if rods_per_reading(source) == 1:
        return text
    frames = text[len(robot_toml(sim.truth)):]            # the true instrument and target frames, if any
    return robot_file_text(sim.truth, source, "true robot") + frames


def _print_truth(args, truth, sim):
    print(f"wrote {truth} (true robot: {len(sim.perturbed)} identifiable parameters perturbed by "
          f"σ = {args.length_error * 1e3:g} mm / {args.angle_error * 1e3:g} mrad)")


def _simulate_plan(args, spec, robot, noise):
    """``simulate --plan``: measure a perturbed robot at exactly the configurations of a plan file."""
    from gcal.api import read_plan, simulate_plan
    if args.configs is not None:
        raise GcalInputError("--configs and --plan exclude each other: the plan says which configurations")
    plan = read_plan(args.plan, spec, robot)
    unit = OutputUnit(inputs={"--robot": args.robot, "--plan": args.plan})
    unit.expect_file("--out", args.out)
    truth = truth_path(args)
    unit.expect_file("--truth", truth)
    sim = simulate_plan(spec, plan, robot, seed=args.seed, noise=False if args.noise_free else noise,
                        length_error=args.length_error, angle_error=args.angle_error)
    unit.add_text("--out", campaign_csv(sim.campaign, rods_per_reading(args.robot)))   # both or neither
    unit.add_text("--truth", truth_text(sim, args.robot))
    unit.commit()
    print(f"wrote {args.out} ({sim.campaign.n} configurations of plan {args.plan}, method {spec.describe()}, "
          f"{'noise-free' if args.noise_free else 'noise ' + noise_text(noise)})")
    _print_truth(args, truth, sim)
    return 0


def cmd_montecarlo(args):
    """``gcal montecarlo``: repeat simulate and calibrate, and compare the spread with the reported σ."""
    from gcal.planning.monte_carlo import montecarlo
    from gcal.analysis.paper import identify_method
    if args.model != "full":
        return cmd_montecarlo_klipper(args)
    robot = load_robot_file(args.robot)
    spec = spec_of(args, robot)
    noise = Noise.parse(args.noise)
    check_configurations(args, spec, "montecarlo")
    n = spec.default_configurations() if args.configs is None else args.configs
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--json", args.json)
    # The same minimum as calibrate: the design must identify as much as the method does with enough data.
    design, full = identify_method(robot, spec, n, seed=args.seed), identify_method(robot, spec, seed=args.seed)
    if design.rank < full.rank:
        raise GcalInputError(f"--configs {n}: too few configurations for method {spec.describe()}: they identify "
                             f"{design.rank} parameters, the method identifies {full.rank} "
                             f"(with {full.n_configurations} configurations)")
    workers, scheduler = check_workers(args.workers), check_scheduler(args.scheduler, args.scheduler_timeout)
    if scheduler is not None:
        probe(scheduler)                     # a scheduler that does not answer: refused before the work
    with progress_bar(total=args.trials, desc="montecarlo", unit="trial") as bar:
        mc = montecarlo(robot, spec, args.trials, n_configs=n, seed=args.seed, noise=noise,
                        progress=lambda: bar.update(1), workers=workers, scheduler=scheduler)
    if args.json:
        unit.add_text("--json", json_text(mc.to_json()))
    unit.commit()
    print_montecarlo(mc, robot.name, noise, architecture=robot.architecture)
    return 0
