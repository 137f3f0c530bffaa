"""Figures of identifiability: |R_jj| of one method, and the condition number and predicted σ of every method.

Drawn on a given ``matplotlib`` Axes, as every gcal figure (see :mod:`gcal.report.plots`).
"""
import numpy as np
from matplotlib.axes import Axes

from gcal.estimation.identifiability import Identifiability
from gcal.report.style import IDENTIFIABLE_COLOUR, NON_IDENTIFIABLE_COLOUR, method_colour, MARKERS, tick_font, plain

R_FLOOR = 1e-17   # |R_jj| = 0 cannot be drawn on a log scale; such bars are drawn at this floor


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
    top = max(float(shown.max()), ident.threshold) * 100   # headroom for the legend
    bottom = min(float(shown.min()), ident.threshold) / 5
    ax.set_ylim(max(bottom, R_FLOOR / 5), top)
    ax.set_xlim(-0.7, len(names) - 0.3)
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=90, fontsize=tick_font(len(names)))
    for label, k in zip(ax.get_xticklabels(), keep):
        label.set_color(IDENTIFIABLE_COLOUR if k else NON_IDENTIFIABLE_COLOUR)
    ax.set_xlabel("parameter, in QR priority order")
    ax.set_ylabel("|R_jj| (unit-norm columns)")
    ax.set_title(title)
    # One row in the headroom above the bars, so that it hides none of them.
    ax.legend(loc="upper right", ncol=4, fontsize=8, framealpha=0.9)
    ax.grid(axis="y", which="major", alpha=0.3)
    return ax


# --- identifiability across methods ---------------------------------------------------------------

def plot_condition_vs_configurations(ax: Axes, data: dict, robot_name: str, paper: dict | None = None) -> Axes:
    """Condition number of the identifiable columns of W against the number of configurations.

    ``data``: ``{method: (n_list, cond_list)}``, one line per method on
    log-log axes. ``paper``: optional ``{method: (n, condition)}``, the
    paper's value drawn as an open marker of the method's colour.
    """
    if not data:
        raise ValueError("data must hold at least one method, got an empty dict")
    for i, (method, (n, cond)) in enumerate(data.items()):
        colour = method_colour(i)
        ax.plot(n, cond, marker=MARKERS[i % len(MARKERS)], markersize=5, linewidth=1.3, color=colour, label=method)
        if paper and method in paper:
            pn, pc = paper[method]
            ax.plot([pn], [pc], marker=MARKERS[i % len(MARKERS)], markersize=10, linestyle="none",
                    markerfacecolor="none", markeredgecolor=colour, markeredgewidth=1.5)
    if paper:
        ax.plot([], [], marker="o", markersize=9, linestyle="none", markerfacecolor="none", markeredgecolor="grey",
                label="paper's value (open marker)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of configurations")
    ax.set_ylabel("condition number of W₁ (dimensionless)")
    ax.set_title(f"Condition number against campaign size, every method — {plain(robot_name)}")
    ax.grid(which="major", alpha=0.4)
    ax.grid(which="minor", alpha=0.12)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return ax


def plot_predicted_std(ax: Axes, names, std_by_method: dict, robot_name: str) -> Axes:
    """Predicted 1-σ of each parameter, one marker series per method, log y.

    ``names``: the parameters on the x axis; ``std_by_method``:
    ``{method: (len(names),) array}`` in metres (radians for ``gamma``),
    NaN where the method does not estimate the parameter (non-identifiable,
    or not one of its parameters).
    """
    names = list(names)
    if not std_by_method:
        raise ValueError("std_by_method must hold at least one method, got an empty dict")
    x = np.arange(len(names))
    width = 0.8 / len(std_by_method)
    for i, (method, std) in enumerate(std_by_method.items()):
        std = np.asarray(std, dtype=float)
        if std.shape != (len(names),):
            raise ValueError(f"std_by_method[{method!r}] must have shape ({len(names)},), got {std.shape}")
        ok = np.isfinite(std) & (std > 0)
        ax.plot(x[ok] - 0.4 + width * (i + 0.5), std[ok], marker=MARKERS[i % len(MARKERS)], markersize=4,
                linestyle="none", color=method_colour(i), label=method)
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels([n + " (rad)" if n == "gamma" else n for n in names], rotation=90,
                       fontsize=tick_font(len(names)))
    ax.set_xlim(-0.7, len(names) - 0.3)
    for edge in x[:-1] + 0.5:   # separate the parameters so each column of markers reads as one
        ax.axvline(edge, color="0.9", linewidth=0.6, zorder=0)
    ax.set_xlabel("parameter (no marker: not identifiable by that method)")
    ax.set_ylabel("predicted σ (m; rad for gamma)")
    ax.set_title(f"Predicted standard deviation per parameter, every method — {plain(robot_name)}")
    ax.grid(axis="y", which="major", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return ax
