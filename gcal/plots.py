"""Figures of identifiability and calibration, drawn on a given ``matplotlib`` Axes.

Every function takes the Axes to draw on (GTSAM's ``plot_pose3_on_axes``),
returns it, and never calls ``plt.show()``; the numbers come from the
library's results. Titles name the method and the robot; axes carry units.
"""
import numpy as np
from matplotlib.axes import Axes

from gcal.identify import Identifiability

IDENTIFIABLE_COLOUR = "tab:blue"
NON_IDENTIFIABLE_COLOUR = "tab:red"
R_FLOOR = 1e-17   # |R_jj| = 0 cannot be drawn on a log scale; such bars are drawn at this floor


def _tick_font(n: int) -> float:
    """A tick label size that keeps ``n`` rotated labels apart on a figure about 10 in wide."""
    return 8.0 if n <= 30 else 7.0 if n <= 45 else 6.0


def plot_r_diagonal(ax: Axes, ident: Identifiability, title: str) -> Axes:
    """|R_jj| per parameter in the QR priority order, on a log scale (§3).

    Bars above ``ident.threshold`` are the identifiable parameters; exact
    zeros are drawn at :data:`R_FLOOR` and the legend says so.
    """
    names = list(ident.priority_order)
    d = np.asarray(ident.r_diag, dtype=float)
    keep = d > ident.threshold
    zero = d <= 0
    shown = np.where(zero, R_FLOOR, d)
    x = np.arange(len(names))
    # Bars grow from the floor so that a log axis can show them.
    ax.bar(x[keep], shown[keep] - R_FLOOR, bottom=R_FLOOR, color=IDENTIFIABLE_COLOUR, width=0.7,
           label=f"identifiable ({int(keep.sum())})")
    if (~keep).any():
        ax.bar(x[~keep], shown[~keep] - R_FLOOR * 0.999, bottom=R_FLOOR * 0.999, color=NON_IDENTIFIABLE_COLOUR,
               width=0.7, label=f"non-identifiable ({int((~keep).sum())})")
    if zero.any():
        ax.plot(x[zero], shown[zero], linestyle="none", marker="v", color=NON_IDENTIFIABLE_COLOUR,
                label=f"exactly 0, drawn at {R_FLOOR:.0e}")
    ax.axhline(ident.threshold, color="black", linestyle="--", linewidth=1,
               label=f"threshold {ident.threshold:.0e}")
    ax.set_yscale("log")
    top = max(float(shown.max()), ident.threshold) * 1e3   # headroom for the legend
    bottom = min(float(shown.min()), ident.threshold) / 5
    ax.set_ylim(max(bottom, R_FLOOR / 5), top)
    ax.set_xlim(-0.7, len(names) - 0.3)
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=90, fontsize=_tick_font(len(names)))
    for label, k in zip(ax.get_xticklabels(), keep):
        label.set_color(IDENTIFIABLE_COLOUR if k else NON_IDENTIFIABLE_COLOUR)
    ax.set_xlabel("parameter, in QR priority order")
    ax.set_ylabel("|R_jj| (unit-norm columns)")
    ax.set_title(title)
    # One row in the headroom above the bars, so that it hides none of them.
    ax.legend(loc="upper right", ncol=4, fontsize=8, framealpha=0.9)
    ax.grid(axis="y", which="major", alpha=0.3)
    return ax
