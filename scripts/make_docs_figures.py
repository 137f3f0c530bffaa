"""Regenerate the figures shown in the README, from the built-in Table 1 robot with fixed seeds.

    python scripts/make_docs_figures.py            # writes docs/*.png
    python scripts/make_docs_figures.py --out DIR

Writes ``r_diagonal_position.png`` (§4.2, |R_jj| in the priority order),
``condition_vs_configurations.png`` (every row of the paper's table) and
``calibration_correlation.png`` (a simulated position campaign, calibrated).
"""
import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np

from gcal.analysis.accuracy import accuracy, holdout_split
from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.analysis.paper import PAPER_ROWS, identify_method, paper_analysis
from gcal.report.paper_report import DPI, calibration_figures, condition_figure, r_diagonal_figure
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign

DOCS = Path(__file__).resolve().parent.parent / "docs"
SEED = 0


def position_calibration(seed: int = SEED):
    """A 150-configuration position campaign on a perturbed Table 1 robot, 20 % held out, calibrated."""
    spec = MethodSpec("position")
    rng = np.random.default_rng(seed)
    ident = identify_method(TABLE_1, spec, 100)
    truth = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec, 150, rng, noise=Noise())
    train, test = holdout_split(campaign.n, 0.2, rng)
    problem = Problem(TABLE_1, campaign.subset(train), spec.layout(), Noise())
    result = calibrate(problem, method=spec.describe())
    held_out = campaign.subset(test)
    return result, problem, accuracy(TABLE_1, held_out), accuracy(result.robot, held_out), held_out, truth


def main(argv=None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DOCS, help=f"output directory (default {DOCS})")
    out = parser.parse_args(argv).out
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        path = out / name
        fig.savefig(path, dpi=DPI)
        written.append(path)

    position_row = next(r for r in PAPER_ROWS if r.spec.method == "position")
    ident = identify_method(TABLE_1, position_row.spec, seed=SEED)
    save(r_diagonal_figure(ident, f"|R_jj| in priority order, §4.2 {position_row.title} (position) — {TABLE_1.name}"),
         "r_diagonal_position.png")

    data = paper_analysis(TABLE_1, seed=SEED)
    curves = {m: (c["n"], c["condition_number"]) for m, c in data["condition_vs_configurations"].items()}
    paper = {r["method"]: (r["n_configurations"], float(r["paper_condition"])) for r in data["rows"]}
    save(condition_figure(curves, TABLE_1.name, paper=paper), "condition_vs_configurations.png")

    result, problem, before, after, held_out, truth = position_calibration()
    figs = calibration_figures(result, problem, before, after, held_out, truth)
    save(figs["correlation"], "calibration_correlation.png")
    return written


if __name__ == "__main__":
    for path in main():
        print(path)
