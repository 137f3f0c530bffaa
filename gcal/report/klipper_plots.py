"""The Klipper gauges' figures (docs/klipper.md, section 5): how well σ is known, and what the data determine.

:func:`draw_noise`: the 95 % interval of the true σ over a fit's own
estimate against the number of probe points, for Klipper's 6 and 9
parameters (the χ² law with ν = points − parameters), with a fit's own ν
marked. :func:`draw_combinations`: the σ of every combination of the
parameters that each data set determines (the singular values of the
whitened Jacobian, angles in mm of arc), undetermined ones drawn at the top.
"""
from pathlib import Path

import numpy as np

from gcal.estimation.klipper_fit import dof_for_noise_within, noise_interval
from gcal.model.klipper_delta import BASIC, EXTENDED
from gcal.report.html import new_figure, png_bytes

NOISE_FILE = "klipper_noise.png"
COMBINATIONS_FILE = "klipper_combinations.png"
FILES = (NOISE_FILE, COMBINATIONS_FILE)
MOST_POINTS = 200
UNDETERMINED_AT = 1e3     # mm: where an undetermined combination is drawn


def draw_noise(ax, mark: tuple | None = None):
    """``mark``: (points, parameters) of one fit, drawn as its interval; default Klipper's 7 heights, 6 parameters.
    Returns ``ax``."""
    for names, colour, at in ((BASIC, "tab:blue", 2.0), (EXTENDED, "tab:orange", 5.0)):
        k = len(names)
        n = np.arange(k + 1, MOST_POINTS + 1)
        band = np.array([noise_interval(int(m - k)) for m in n])
        ax.fill_between(n, band[:, 0], band[:, 1], color=colour, alpha=0.25,
                        label=f"{k} parameters: 95 % interval of true σ / fit's σ")
        need = k + dof_for_noise_within(0.2)
        ax.axvline(need, color=colour, ls=":", lw=1)
        ax.annotate(f"{need} points: within 20 %", (need, at), xytext=(-4, 0), textcoords="offset points",
                    color=colour, fontsize=8, ha="right", va="center")
    points, k = mark or (7, len(BASIC))
    low, high = noise_interval(points - k)
    ax.plot([points, points], [low, high], color="black", lw=2)
    ax.annotate(f"{points} points, {k} parameters: {low:.2f} to {high:.3g}×", (points, high), xytext=(8, -6),
                textcoords="offset points", fontsize=8, va="top")
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set(xscale="log", yscale="log", xlabel="probe points (measurements)", ylabel="true σ / the fit's σ",
           title="How well a fit knows its own noise")
    ax.legend(fontsize=8, loc="upper right")
    return ax


def draw_combinations(ax, cases, title: str):
    """``cases``: (label, σ of the determined combinations (mm), number undetermined) each. Returns ``ax``."""
    for i, (_, sigmas, undetermined) in enumerate(cases):
        shown = np.concatenate([np.sort(sigmas), np.full(undetermined, UNDETERMINED_AT)])
        ax.scatter(np.full(len(shown), i), shown, s=30, zorder=3)
        weakest = float(np.max(sigmas))
        ax.annotate(f"weakest: {weakest:.2g} mm", (i, weakest), xytext=(8, 0), textcoords="offset points",
                    fontsize=8, va="center")
        if undetermined:
            ax.annotate(f"{undetermined} not determined", (i, UNDETERMINED_AT), xytext=(6, -4),
                        textcoords="offset points", fontsize=8)
    ax.set(yscale="log", ylabel="σ of a combination, mm", xticks=range(len(cases)),
           xticklabels=[label for label, _, _ in cases], title=title)
    ax.set_xlim(-0.5, len(cases) - 0.1)
    return ax


def gauge_figures(directory: Path, mark: tuple, cases, title: str) -> None:
    """Both figures into ``directory`` as :data:`NOISE_FILE` and :data:`COMBINATIONS_FILE`."""
    for name, draw in ((NOISE_FILE, lambda ax: draw_noise(ax, mark)),
                       (COMBINATIONS_FILE, lambda ax: draw_combinations(ax, cases, title))):
        fig = new_figure(6.4, 4.0)
        draw(fig.subplots())
        (Path(directory) / name).write_bytes(png_bytes(fig))
