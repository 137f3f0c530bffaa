"""``gcal plan`` on a delta robot file: probe points in the printable disc (docs/planning.md, "A delta's probe points").

``--model full`` plans for the full model, the probe's factor through the seam; ``klipper-basic`` and
``klipper-extended`` for Klipper's 6 or 9 parameters. The plan file holds each point's ``x y`` (m, from the bed
point along the base frame's x and y) and the nominal delta's carriage readings ``q1 q2 q3`` there (docs/planning.md).
"""
import sys

import numpy as np

from gcal.cli.common import json_text, spec_of
from gcal.errors import GcalInputError
from gcal.io.csv_table import csv_text
from gcal.io.delta_files import read_delta_robot
from gcal.io.files import OutputUnit
from gcal.io.noise import Noise
from gcal.model.delta import paired_pose
from gcal.model.parameters import is_angle
from gcal.planning.parallel import check_workers

DELTA_POOL = 2000       # probe points drawn in the printable disc, besides Klipper's 7
FULL_PRIOR = 1.0        # prior units (1 mm, 1 mrad): a full-model σ above it from the whole pool is no calibration


def cmd_plan_delta(args):
    """``gcal plan --robot DELTA.toml --method probe``: the probe points to measure, and Klipper's 7 beside them."""
    from gcal.planning.plan import CRITERIA
    delta = read_delta_robot(args.robot, f"robot file {args.robot}")
    robot = delta.robot()
    spec = spec_of(args, robot)
    if spec.method != "probe":
        raise GcalInputError(f"--method {spec.method}: a delta's plan chooses probe heights (--method probe); a "
                             "distance ties two points and the planner weighs one candidate at a time")
    for flag, value in (("--candidates", args.candidates), ("--workspace", args.workspace),
                        ("--plots", args.plots), ("--frame", args.frame), ("--scheduler", args.scheduler)):
        if value is not None:
            raise GcalInputError(f"{flag}: not for a delta's plan, whose probe points are drawn in the printable "
                                 "disc (print_radius of the robot file)")
    if args.criterion not in CRITERIA:
        raise GcalInputError(f"--criterion must be one of {', '.join(CRITERIA)}, got {args.criterion!r}")
    if args.configs < 1:
        raise GcalInputError(f"--configs must be at least 1, got {args.configs}")
    pool = DELTA_POOL if args.pool is None else args.pool
    if pool < args.configs:
        raise GcalInputError(f"--pool must be at least --configs ({args.configs}), got {pool}")
    noise = Noise.parse(args.noise)
    workers = check_workers(args.workers)
    unit = OutputUnit(inputs={"--robot": args.robot})
    unit.expect_file("--out", args.out)
    unit.expect_file("--json", args.json)
    if args.model == "full":
        result = _plan_full(args, delta, robot, spec, noise, pool, workers)
        if result is None:
            return 3
        xy, lines, doc = result
    else:
        xy, lines, doc = _plan_reduced(args, delta, noise, pool)
    unit.add_text("--out", delta_plan_csv(delta, robot, xy))
    if args.json:
        unit.add_text("--json", json_text(doc))
    unit.commit()
    print("\n".join(lines))
    print(f"wrote {args.out} ({len(xy)} probe points)")
    if args.json:
        print(f"wrote {args.json}")
    return 0


def delta_plan_csv(delta, robot, xy) -> str:
    """The plan file: ``config``, ``x y`` (m from the bed point), ``q1 q2 q3`` (the nominal delta's readings)."""
    from gcal.planning.delta_points import tool_points
    _, q, _ = paired_pose(robot, tool_points(delta, xy))
    columns = {"config": np.arange(1, len(xy) + 1).astype(str).tolist(), "x": xy[:, 0], "y": xy[:, 1]}
    return csv_text(columns | {f"q{c + 1}": q[:, 2 * c] for c in range(3)})


def _plan_full(args, delta, robot, spec, noise, pool, workers):
    """The full model's plan: (xy m, printed lines, JSON), or None (exit 3) when heights cannot determine it."""
    from gcal.planning.delta_points import disc_candidates, klipper_comparison, pool_identifiability
    from gcal.planning.information import candidate_information
    from gcal.planning.plan import make_plan
    candidates = disc_candidates(robot, delta, pool, np.random.default_rng(args.seed), f"robot file {args.robot}")
    ident = pool_identifiability(robot, spec, candidates)
    info = candidate_information(robot, spec, candidates, ident.identifiable, noise, workers=workers)
    sv, vt = np.linalg.svd(info.F.reshape(-1, info.b), full_matrices=False)[1:]
    whole = float(np.sqrt(np.max(np.sum((vt.T / sv) ** 2, axis=1))))     # largest σ of all points, prior units
    if not whole <= FULL_PRIOR:
        print(f"gcal: probe heights on the bed identify {info.b} parameters of the full model only in name: from "
              f"all {candidates.n} points of the disc their largest σ is {whole:.3g} mm or mrad (noise "
              f"{noise.probe * 1e3:g} mm); plan Klipper's model (--model klipper-basic or klipper-extended) or "
              "measure positions or poses", file=sys.stderr)
        return None
    plan = make_plan(robot, spec, args.configs, candidates=candidates, criterion=args.criterion, noise=noise,
                     seed=args.seed, workers=workers, ident=ident)
    name, sigma = plan.largest
    k = float(plan.curves["info"].scale[plan.names.index(name)])
    comparison = klipper_comparison(plan.curves["info"], args.configs, np.random.default_rng([args.seed, 3]))
    xy = (plan.world_t_ee + delta.probe_offset - delta.bed_point)[:, :2]
    lines = _summary(args, plan.names, plan.std, plan.indices, name, sigma, plan.random_std,
                     plan.equivalent_random, comparison, k, candidates.n, "full model, probe through the seam",
                     lambda n: is_angle(n, robot.architecture))
    return xy, lines, plan.to_json() | {"klipper": comparison.to_json(k)}


def _plan_reduced(args, delta, noise, pool):
    """Klipper's model's plan: (xy m, printed lines, JSON)."""
    from gcal.estimation.klipper_gauge import MODELS, reduced_model
    from gcal.model.klipper_delta import Unreachable
    from gcal.planning.klipper_plan import plan_reduced
    nominal = reduced_model(delta, args.robot)
    names = MODELS[args.model]
    try:
        plan = plan_reduced(nominal, names, delta.print_radius * 1e3, args.configs, pool=pool,
                            criterion=args.criterion, sigma_mm=noise.probe * 1e3, seed=args.seed)
    except Unreachable:
        raise GcalInputError(f"robot file {args.robot}: print_radius: Klipper's model of the delta cannot reach "
                             f"every point of the printable disc of {delta.print_radius * 1e3:g} mm") from None
    name, sigma = plan.largest
    k = float(plan.scale[names.index(name)])
    lines = _summary(args, plan.names, plan.std, plan.indices, name, sigma, plan.random_std, plan.equivalent_random,
                     plan.klipper, k, plan.pool_size, f"Klipper's {len(names)} parameters",
                     lambda n: n.startswith("angle"), klipper_units=True)
    doc = {"model": args.model, "criterion": args.criterion, "criterion_value": plan.indices[args.criterion],
           "indices": plan.indices, "n_points": args.configs, "pool_size": plan.pool_size,
           "probe_sigma_mm": plan.sigma_mm, "points_mm": plan.xy.tolist(),
           "parameters": {n: {"predicted_std": float(s)} for n, s in zip(names, plan.std)},
           "largest_std": {"parameter": name, "std": sigma}, "random_same_size_largest_std": plan.random_std,
           "equivalent_random": plan.equivalent_random, "klipper": plan.klipper.to_json(k)}
    return plan.xy / 1e3, lines, doc


def _summary(args, names, std, indices, name, sigma, random_std, equivalent, comparison, k, pool, what, angular,
             klipper_units=False):
    """The printed table; σ in µm/µrad (full model, m/rad) or mm/degrees (Klipper's model)."""
    from gcal.planning.plan import CRITERIA, RANDOM_DRAWS
    n = args.configs

    def text(value, parameter):
        if value is None:
            return "not identified"
        if klipper_units:
            return f"{value:.4f} {'deg' if angular(parameter) else 'mm'}"
        return f"{value * 1e6:.2f} {'µrad' if angular(parameter) else 'µm'}"

    v = comparison.in_units_of(k)
    lines = [f"method        probe ({what})", f"robot         {args.robot}",
             f"candidates    {pool}: Klipper's 7 default points and {pool - 7} drawn in the printable disc",
             f"criterion     {args.criterion}: {CRITERIA[args.criterion]}",
             f"              value {indices[args.criterion]:.6g} (parameters in units of 1 mm / 1 mrad)",
             f"largest σ     {name} {text(sigma, name)}; {n} random points of the disc: {text(random_std, name)} "
             f"(median of {RANDOM_DRAWS})"]
    if equivalent is not None:
        lines.append(f"equivalent    {equivalent} random points of the disc give the same largest σ "
                     f"({equivalent / n:.1f}× as many)")
    else:
        lines.append(f"equivalent    more random points than the pool holds ({pool})")
    alone = (f"largest σ {text(v['klipper_alone'], name)}" if v["klipper_alone"] is not None else
             f"identify {comparison.klipper_rank} of the {comparison.b} parameters")
    lines.append(f"klipper       Klipper's 7 default points: {alone}; {n} planned: {text(sigma, name)}")
    if v["klipper_completed"] is not None and n > 7:
        lines.append(f"              Klipper's 7 and {n - 7} random points: {text(v['klipper_completed'], name)} "
                     f"(median of {RANDOM_DRAWS})")
    lines += ["", f"{'parameter':<14}{'predicted σ':>16}"]
    lines += [f"{p:<14}{text(s, p):>16}" for p, s in zip(names, std)]
    return lines
