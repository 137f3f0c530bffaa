"""Shared code of the scenarios: options, the identifiability and calibration printouts, the |R_jj| plot.

A section scenario calls ``run_section(MethodSpec(...), __doc__, __file__)``: it
finds the paper's row for the method (:data:`gcal.analysis.paper.PAPER_ROWS`), analyses
a noise-free campaign of the nominal robot as the paper does (about four
equations per parameter), calibrates the nominal robot from a noisy campaign
measured on a perturbed copy of it, and saves the |R_jj| plot.

Figures are ``matplotlib.figure.Figure`` objects saved to PNG (Agg renderer):
no pyplot, no window.
"""
import argparse
import sys
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from gcal.factors.registry import geometry_vector
from gcal.estimation.calibration import CalibrationResult, calibrate
from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem
from gcal.estimation.identifiability import Identifiability
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import INCLINOMETER_GAUGE, PAPER_ROWS, PaperRow, expected_non_identifiable, identify_method
from gcal.model.parameters import FRAME_NAMES
from gcal.report.plots import plot_r_diagonal
from gcal.model.robot import TABLE_1, Robot
from gcal.io.robot_file import load_robot
from gcal.simulation.simulator import Workspace, perturb_robot, simulate_campaign

DEFAULT_OUT = Path(__file__).parent / "out"
WIDTH = 100                # printout line width
LABEL = 19                 # width of the labels of the identifiability printout
GEOMETRIC_ERROR = 1e-3     # σ of the true robot's errors: m on lengths, rad on gamma
NOISE_FIELDS = {"pose": ("q", "position", "orientation"), "position": ("q", "position"),
                "inclinometers": ("q", "angle"), "locked": ("q",), "encoders": ("q", "angle")}
LOCK_NOTE = " (a locked joint's play is weighted as σ {:g} rad, not simulated)"
NOISE_UNITS = {"q": "m", "position": "m", "orientation": "rad", "angle": "rad", "lock": "rad"}


def parse_args(doc: str, argv=None) -> argparse.Namespace:
    """``--robot FILE`` (default: the paper's Table 1), ``--out DIR``, ``--seed N``."""
    parser = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    parser.add_argument("--robot", type=Path, help="robot TOML file (docs/files.md); default: the paper's Table 1")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="directory for the plots (default: scenarios/out)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated campaigns (default 0)")
    return parser.parse_args(argv)


def load(args: argparse.Namespace) -> Robot:
    """The robot of ``--robot``; a bad file is one line on stderr and exit status 2, as in the CLI."""
    try:
        return load_robot(args.robot)
    except GcalInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


def paper_row(spec: MethodSpec) -> PaperRow:
    return next(row for row in PAPER_ROWS if row.spec == spec)


def figure_path(out: Path, stem: str, robot: Robot) -> Path:
    """``out/<stem>.png`` for Table 1, ``out/<stem>_<robot name>.png`` for another robot."""
    out.mkdir(parents=True, exist_ok=True)
    return out / (f"{stem}.png" if robot is TABLE_1 else f"{stem}_{robot.name}.png")


def plot_title(row: PaperRow, robot: Robot) -> str:
    return f"§{row.section} {row.title} ({row.spec.describe()}), robot {robot.name}"


def save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120)


# --- printouts -------------------------------------------------------------------------------

def names_block(label: str, names) -> str:
    text = " ".join(names) if len(names) else "none"
    return textwrap.fill(text, WIDTH, initial_indent=f"{label:<{LABEL}}", subsequent_indent=" " * LABEL)


def relation(name: str, betas: dict) -> str:
    """``xA3 - 1·xA1 - 0.1963·yA1 + 0.1963·yA2``: what the estimate of ``name`` stands for."""
    return " ".join([name] + [f"{'-' if b < 0 else '+'} {abs(b):.4g}·{n}" for n, b in betas.items()])


def spec_check(row: PaperRow, ident: Identifiability) -> str:
    """How the analysis compares with the table of docs/model.md, in a few words."""
    if ident.rank != row.rank:
        return f"DIFFERS: rank {ident.rank}, spec {row.rank}"
    non = set(ident.non_identifiable)
    expected = expected_non_identifiable(row)
    if expected is not None:
        return "rank and set as stated" if non == expected else "DIFFERS: another non-identifiable set"
    if row.spec.method == "inclinometers":
        ok = ident.admissible_gauge(INCLINOMETER_GAUGE)
        return f"the paper's gauge {' '.join(INCLINOMETER_GAUGE)} (eqs. 16-17) is {'' if ok else 'NOT '}admissible"
    extra = sorted(non - set(FRAME_NAMES))
    side = "A" if row.spec.locked[0].startswith("U") else "B"
    if non >= set(FRAME_NAMES) and len(extra) == 1 and side in extra[0]:
        return f"eqs. 23-24 and {extra[0]}, one more {'base' if side == 'A' else 'platform'} parameter"
    return "DIFFERS: not eqs. 23-24 and one more parameter of the locked side"


def print_identifiability(ident: Identifiability, row: PaperRow, robot: Robot, workspace: Workspace) -> None:
    print(f"§{row.section} {row.title}: method {ident.method}, robot {robot.name}")
    print(f"{ident.n_configurations} random configurations of the nominal robot, noise-free; {ident.n_equations} "
          f"equations for {len(ident.priority_order)} parameters")
    print(f"workspace: {workspace.describe()}")
    print()
    print(f"{'rank':<{LABEL}}{ident.rank}   (paper {row.rank})")
    print(names_block("identifiable", ident.identifiable))
    print(names_block("non-identifiable", ident.non_identifiable))
    print(f"{'':<{LABEL}}(paper: {row.non_identifiable})")
    print(f"{'docs/model.md table':<{LABEL}}{spec_check(row, ident)}")
    print(f"{'condition number':<{LABEL}}{ident.condition_number:.0f}   (paper about {row.paper_condition})")
    gap = "none dropped" if np.isinf(ident.rank_gap_decades) else f"{ident.rank_gap_decades:.1f} decades"
    print(f"{'rank gap':<{LABEL}}{gap}   (smallest kept |R_jj| over largest dropped, unit-norm columns)")
    print()
    if not ident.grouping:
        print("grouping relations: none, every parameter is identifiable")
        return
    print("grouping relations (from R1⁻¹R2): each identifiable estimate stands for itself + β·held ones:")
    for name, betas in ident.grouping.items():
        print(textwrap.fill(relation(name, betas), WIDTH, initial_indent="  ", subsequent_indent="        "))


def print_calibration(result: CalibrationResult, truth: Robot, spec: MethodSpec, noise: Noise, n_configs: int) -> None:
    layout = spec.layout()
    noise_text = ", ".join(f"{k} {getattr(noise, k):g} {NOISE_UNITS[k]}" for k in NOISE_FIELDS[spec.method])
    gamma = f" ({GEOMETRIC_ERROR * 1e3:g} mrad on gamma)" if "gamma" in layout.measured else ""
    print(textwrap.fill(
        f"calibration: the true robot is the nominal one plus N(0, {GEOMETRIC_ERROR * 1e3:g} mm){gamma} on its "
        f"{result.rank} identifiable parameters; {n_configs} configurations measured on it with noise σ "
        f"{noise_text}{LOCK_NOTE.format(noise.lock) if spec.method == 'locked' else ''}; the nominal robot is "
        "the start.", WIDTH))
    rms = ", ".join(f"{kind} {value:.2g}" for kind, value in result.residual_rms.items())
    print(textwrap.fill(f"{result.message}; {result.iterations} iterations in {result.seconds:.2f} s; "
                        f"residual RMS (m, rad) {rms}", WIDTH))
    print()
    true = geometry_vector(truth, layout)
    print(f"{'parameter':<11}{'true':>11}{'estimate':>11}{'est - true':>12}{'sigma':>10}{'(est - true)/sigma':>20}")
    z = (result.estimate - true)[result.identifiable] / result.std[result.identifiable]
    for j in np.flatnonzero(result.identifiable):
        err = result.estimate[j] - true[j]
        print(f"{result.names[j]:<11}{true[j]:>11.6f}{result.estimate[j]:>11.6f}{err:>12.2e}{result.std[j]:>10.2e}"
              f"{err / result.std[j]:>20.2f}")
    print(names_block("held at nominal", [n for n, k in zip(result.names, result.identifiable) if not k]))
    print(f"largest |est - true|/sigma over the {result.rank} identifiable parameters: {np.abs(z).max():.2f}")


# --- analyses ---------------------------------------------------------------------------------

def paper_rows_identified(robot: Robot, workspace: Workspace, seed: int) -> list[tuple[PaperRow, Identifiability]]:
    """Every row of the paper's table with its analysis on ``robot``."""
    return [(row, identify_method(robot, row.spec, row.spec.paper_configurations(), seed=seed, workspace=workspace))
            for row in PAPER_ROWS]


def calibrate_simulated(robot: Robot, spec: MethodSpec, ident: Identifiability, seed: int, noise: Noise):
    """``(result, truth, n_configs)``: ``robot`` calibrated from a noisy campaign of a perturbed copy of it."""
    rng = np.random.default_rng(seed + 1)
    layout = spec.layout()
    truth = perturb_robot(robot, layout, ident.identifiable, rng, length_sigma=GEOMETRIC_ERROR,
                          angle_sigma=GEOMETRIC_ERROR)
    n_configs = spec.default_configurations()
    campaign, _, _ = simulate_campaign(truth, spec, n_configs, rng, noise=noise)
    return calibrate(Problem(robot, campaign, layout, noise), method=spec.describe()), truth, n_configs


def save_r_diagonal(ident: Identifiability, title: str, path: Path) -> None:
    fig = Figure(figsize=(12, 4.5))
    plot_r_diagonal(fig.subplots(), ident, title)
    save(fig, path)


def run_section(spec: MethodSpec, doc: str, script: str) -> None:
    """The whole scenario of one table row (see the module docstring); the plot is named after ``script``."""
    args = parse_args(doc)
    robot = load(args)
    row = paper_row(spec)
    workspace = Workspace()
    ident = identify_method(robot, spec, spec.paper_configurations(), seed=args.seed, workspace=workspace)
    print_identifiability(ident, row, robot, workspace)
    print()
    noise = Noise()
    result, truth, n_configs = calibrate_simulated(robot, spec, ident, args.seed, noise)
    print_calibration(result, truth, spec, noise, n_configs)
    path = figure_path(args.out, Path(script).stem, robot)
    save_r_diagonal(ident, plot_title(row, robot), path)
    print(f"\n|R_jj| plot: {path}")
