"""Regenerate the figures of docs/klipper.md from Klipper's test printer (examples/klipper/printer_analyzed.cfg).

    python scripts/klipper_figures.py            # writes docs/klipper_*.png
    python scripts/klipper_figures.py --out DIR

``klipper_noise.png``: how well a fit's own noise estimate, and so every σ,
knows the noise, against the number of probe points (the 95 % interval of
true σ over the fit's, from the χ² law), for Klipper's 6 and 9 parameters.
``klipper_combinations.png``: the σ of every combination of the parameters
(SVD of the whitened Jacobian, 10 µm probe noise) that the test printer's
7 heights, and its heights and 12 distances, determine; undetermined ones at
the top.
"""
import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from gcal.cli import main as gcal_main
from gcal.estimation.klipper_fit import dof_for_noise_within, noise_interval, residuals
from gcal.estimation.klipper_gauge import gauge_data, reduced_model, weights
from gcal.estimation.klipper_identify import arc_scale, identifiability
from gcal.io.delta_campaign import read_delta_campaign
from gcal.io.delta_files import read_delta_robot
from gcal.model.klipper_delta import BASIC, EXTENDED

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "examples" / "klipper" / "printer_analyzed.cfg"
PROBE_SIGMA = 1e-5      # m, for the combinations figure
DPI = 120


def noise_figure(path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for names, colour, at in ((BASIC, "tab:blue", 2.0), (EXTENDED, "tab:orange", 5.0)):
        k = len(names)
        n = np.arange(k + 1, 201)
        band = np.array([noise_interval(int(m - k)) for m in n])
        ax.fill_between(n, band[:, 0], band[:, 1], color=colour, alpha=0.25,
                        label=f"{k} parameters: 95 % interval of true σ / fit's σ")
        need = k + dof_for_noise_within(0.2)
        ax.axvline(need, color=colour, ls=":", lw=1)
        ax.annotate(f"{need} points: within 20 %", (need, at), xytext=(-4, 0), textcoords="offset points",
                    color=colour, fontsize=8, ha="right", va="center")
    low, high = noise_interval(1)
    ax.plot([7, 7], [low, high], color="black", lw=2)
    ax.annotate(f"Klipper's 7 points, 6 parameters: {low:.2f} to {high:.1f}×", (7, high), xytext=(12, 12),
                fontsize=8)
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set(xscale="log", yscale="log", xlabel="probe points", ylabel="true σ / the fit's σ",
           title="How well a fit knows its own noise")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def combinations_figure(path: Path, robot_file: Path, campaign_file: Path) -> None:
    robot = read_delta_robot(robot_file)
    model, data = reduced_model(robot, str(robot_file)), gauge_data(read_delta_campaign(campaign_file))
    cases = [(BASIC, False), (EXTENDED, False), (EXTENDED, True)]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    top = 1e3
    for i, (names, with_d) in enumerate(cases):
        w = weights(data, PROBE_SIGMA, None, "klipper-extended" if with_d else "klipper-basic")
        obs = data.observations(w.height, w.distance, with_d)
        a = identifiability(model, obs, names)
        _, jac = residuals(model, obs, names)
        s = np.linalg.svd(jac / arc_scale(model, names), compute_uv=False)
        shown = np.concatenate([1.0 / s[: a.rank], np.full(len(names) - a.rank, top)])
        ax.scatter(np.full(len(shown), i), shown, s=30, zorder=3)
        ax.annotate(f"weakest: {shown[a.rank - 1]:.2g} mm", (i, shown[a.rank - 1]), xytext=(8, 0),
                    textcoords="offset points", fontsize=8, va="center")
        if a.undetermined:
            ax.annotate(f"{len(names) - a.rank} not determined", (i, top), xytext=(6, -4),
                        textcoords="offset points", fontsize=8)
    ax.set(yscale="log", ylabel="σ of a combination, mm (probe σ 10 µm)", xticks=range(3),
           xticklabels=["6 parameters,\n7 heights", "9 parameters,\n7 heights", "9 parameters,\n7 heights + 12 distances"],
           title="What Klipper's test printer's data determine")
    ax.set_xlim(-0.5, 2.9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs", help="directory to write into (default docs/)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        robot, campaign = Path(tmp) / "printer.toml", Path(tmp) / "probes.csv"
        if gcal_main(["import", "klipper", str(CONFIG), "--robot-out", str(robot), "--out", str(campaign)]) != 0:
            return 1
        noise_figure(args.out / "klipper_noise.png")
        combinations_figure(args.out / "klipper_combinations.png", robot, campaign)
    return 0


if __name__ == "__main__":
    sys.exit(main())
