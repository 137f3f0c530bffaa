"""The paper's identifiability table (§4), every row beside the paper's numbers.

For each method a noise-free campaign of random configurations of the nominal
robot, about four equations per parameter, is analysed by QR in the priority
priority order (§3): rank, non-identifiable set, condition number of the
identifiable columns and rank gap, each beside what the paper reports. One
figure holds the |R_jj| plot of every method, one panel each.

The factor graphs are drawn in the section scenarios (s4_*.py). In short,
variables in (), factors in []::

    [measurement k] -- (X_k) -- [legs k] -- (G)      k = 1 … n, G the geometry
                          \\-- [lock k] -- (L_s)       for the locked-joint sets

Run: python scenarios/paper_table.py [--robot FILE] [--out DIR] [--seed N]
"""
import math

from _common import figure_path, load, paper_rows_identified, parse_args, plot_title, save, spec_check
from matplotlib.figure import Figure

from gcal.report.plots import plot_r_diagonal
from gcal.simulation.simulator import Workspace

COLUMNS = 2


def print_table(robot, workspace, analysed) -> None:
    print(f"Identifiability of the paper's calibration methods (§4), robot {robot.name}")
    print(f"workspace: {workspace.describe()}")
    print("campaigns: random configurations of the nominal robot, noise-free, about four equations per parameter")
    print()
    print(f"{'§':<7}{'method':<34}{'configs':>8}{'eqs':>6}{'rank':>6}{'paper':>7}{'cond':>8}{'paper':>7}"
          f"{'gap':>7}")
    for row, ident in analysed:
        gap = "-" if math.isinf(ident.rank_gap_decades) else f"{ident.rank_gap_decades:.1f}"
        print(f"{row.section:<7}{ident.method:<34}{ident.n_configurations:>8}{ident.n_equations:>6}{ident.rank:>6}"
              f"{row.rank:>7}{ident.condition_number:>8.0f}{row.paper_condition:>7}{gap:>7}")
    print()
    print("cond: condition number of the identifiable columns of W (legs exact, unit weights); gap: rank gap in")
    print("decades, log10 of the smallest kept |R_jj| over the largest dropped one (unit-norm columns)")
    print()
    print("non-identifiable parameters (QR in the paper's priority order) beside the paper's answer:")
    for row, ident in analysed:
        print(f"{row.section:<7}{ident.method:<34}{' '.join(ident.non_identifiable) or 'none'}")
        print(f"{'':<41}paper: {row.non_identifiable}")
        print(f"{'':<41}docs/model.md: {spec_check(row, ident)}")


def plot_panels(robot, analysed, path) -> None:
    rows = math.ceil(len(analysed) / COLUMNS)
    fig = Figure(figsize=(9 * COLUMNS, 3.8 * rows))
    axes = fig.subplots(rows, COLUMNS, squeeze=False).ravel()
    for ax, (row, ident) in zip(axes, analysed):
        plot_r_diagonal(ax, ident, plot_title(row, robot))
    for ax in axes[len(analysed):]:
        ax.set_visible(False)
    save(fig, path)


def main() -> None:
    args = parse_args(__doc__)
    robot = load(args)
    workspace = Workspace()
    analysed = paper_rows_identified(robot, workspace, args.seed)
    print_table(robot, workspace, analysed)
    path = figure_path(args.out, "paper_table", robot)
    plot_panels(robot, analysed, path)
    print(f"\n|R_jj| plots, one panel per method: {path}")


if __name__ == "__main__":
    main()
