"""Commands that come before measuring: ``identify`` (what a method can estimate), ``plan``, ``paper``."""
import os
import time

from gcal.cli.common import check_configurations, json_text, progress_bar, read_order, spec_of
from gcal.cli.klipper_model import cmd_identify_klipper
from gcal.cli.printing import print_identifiability, print_paper_table, print_plan
from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit
from gcal.io.noise import Noise
from gcal.planning.parallel import check_scheduler, check_workers
from gcal.io.delta_files import is_delta_file
from gcal.io.robot_file import load_robot_file
from gcal.simulation.workspace import parse_workspace
from gcal.planning.scheduler import check_scheduler, probe


def cmd_identify(args):
    """``gcal identify``: the QR analysis of a method on random configurations of the nominal robot."""
    from gcal.api import identify, method_layout
    if args.model != "full":
        return cmd_identify_klipper(args)
    for flag, value in (("--data", args.data), ("--noise", args.noise)):
        if value is not None:
            raise GcalInputError(f"{flag}: only with --model klipper-basic or klipper-extended")
    robot = load_robot_file(args.robot)
    spec = spec_of(args, robot)
    frame = args.frame == "estimate"
    layout = method_layout(spec, frame)
    order = read_order(args.order, spec, layout)
    check_configurations(args, spec, "identify", layout)
    unit = OutputUnit(inputs={"--robot": args.robot, "--order": args.order})
    unit.expect_file("--json", args.json)
    start = time.perf_counter()
    ident = identify(spec, robot, n_configs=args.configs, seed=args.seed, order=order, frame=frame)
    seconds = time.perf_counter() - start
    if args.json:
        unit.add_text("--json", json_text(ident.to_json()))
    unit.commit()
    print_identifiability(ident, robot.name, seconds)
    return 0


PLAN_FILES = ("sigma_vs_configurations.png", "planned_poses.png")   # what gcal.report.plan_plots.write_plots writes


def cmd_plan(args):
    """``gcal plan``: choose the configurations to measure (optimal experiment design, docs/planning.md)."""
    from gcal.api import method_layout
    from gcal.planning.plan import CRITERIA, make_plan, plan_csv, read_targets
    if args.robot is not None and is_delta_file(args.robot):
        from gcal.cli.delta_plan import cmd_plan_delta
        return cmd_plan_delta(args)
    if args.model != "full":
        raise GcalInputError(f"--model {args.model}: --robot must be a delta robot file (architecture = \"delta\")")
    robot = load_robot_file(args.robot)
    spec = spec_of(args, robot)
    frame = args.frame or ("estimate" if spec.method in ("position", "pose", "reflectors") else "base")   # as calibrate's
    if frame == "estimate":
        method_layout(spec, frame=True)      # position and pose only
    if args.workspace is not None and args.candidates is not None:
        raise GcalInputError("--workspace and --candidates exclude each other (the candidates are the workspace)")
    workspace = parse_workspace(args.workspace)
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
    workers, scheduler = check_workers(args.workers), check_scheduler(args.scheduler, args.scheduler_timeout)
    candidates = None
    if args.candidates is not None:
        candidates, _, _ = read_targets(args.candidates, robot, spec, need_q=False, what="candidates file")
    unit = OutputUnit(inputs={"--robot": args.robot, "--candidates": args.candidates,
                              "--workspace": args.workspace if str(args.workspace).endswith(".toml") else None})
    unit.expect_file("--out", args.out)
    unit.expect_file("--json", args.json)
    unit.expect_dir("--plots", args.plots, allowed=lambda name: name in PLAN_FILES)
    kwargs = {} if pool is None else {"pool_size": pool}
    if scheduler is not None:
        probe(scheduler)                     # a scheduler that does not answer: refused before the work
    plan = make_plan(robot, spec, args.configs, candidates=candidates, criterion=args.criterion, noise=noise,
                     seed=args.seed, workers=workers, scheduler=scheduler, frame=frame, workspace=workspace,
                     **kwargs)
    unit.add_text("--out", plan_csv(plan))
    if args.json:
        unit.add_text("--json", json_text(plan.to_json()))
    if args.plots:                  # the figures' module loads matplotlib: only when figures are asked for
        from gcal.report.plan_plots import write_plots
        unit.add_dir("--plots", lambda directory: write_plots(directory, plan))
    unit.commit()
    print_plan(plan)
    print(f"wrote {args.out} ({len(plan.rows)} configurations in visiting order)")
    if args.json:
        print(f"wrote {args.json}")
    if args.plots:
        print(f"wrote {len(os.listdir(unit.path('--plots')))} files to {args.plots}")
    return 0


def cmd_paper(args):
    """``gcal paper``: every row of the paper's table, as one HTML report with plots."""
    from gcal.analysis.paper import PAPER_ROWS, paper_analysis
    from gcal.report.paper_report import paper_page
    robot = load_robot_file(args.robot)
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--out", args.out)
    with progress_bar(desc="paper", unit="step") as bar:
        summary = paper_analysis(robot, seed=args.seed, progress=lambda step: bar.update(1))
        page = paper_page(summary)
    unit.add_text("--out", page)
    unit.commit()
    print_paper_table(PAPER_ROWS, summary)
    print(f"wrote {args.out}")
    return 0


