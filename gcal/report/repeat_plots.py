"""The repeated configurations' measured positions against time and temperature (``repeats.png``).

Drawing only: the repeats and their spread come from
:func:`gcal.estimation.repeats.repeated_configurations`.
"""
import numpy as np

from gcal.report.style import method_colour

AXES = ("x", "y", "z")


def plot_repeats(axes, repeats, title: str = ""):
    """Each grouped measurement's deviation from its group's mean (µm, x y z) against hours and °C.

    ``axes``: two ``Axes`` (time, temperature); an axis whose variable the
    campaign lacks says so. Time falls back to the row number. Returns ``axes``.
    """
    clocks = ((repeats.hours if repeats.hours is not None else repeats.rows + 1.0,
               "hours since the first configuration" if repeats.hours is not None else "row"),
              (repeats.temperature, "temperature (°C)"))
    d = repeats.deviation * 1e6
    for ax, (x, label) in zip(axes, clocks):
        if x is None:
            ax.text(0.5, 0.5, "no temperature_c column", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
            continue
        for j, name in enumerate(AXES):
            ax.plot(x, d[:, j], "o", ms=4, color=method_colour(j), label=f"{name}")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("measured − mean of its repeats (µm)")
        ax.legend(fontsize="small")
    verdict = "beyond the noise" if repeats.exceeds_noise else "within the noise"
    axes[0].set_title(f"{title}{': ' if title else ''}{len(repeats.rows)} repeats, "
                      f"{repeats.drift * 1e6:.3g} µm over the campaign ({verdict})", fontsize="medium")
    return axes


def repeat_figure(repeats, figure, title: str = ""):
    """``figure`` (a new, empty one) with :func:`plot_repeats` on two panels side by side."""
    plot_repeats(np.atleast_1d(figure.subplots(1, 2)), repeats, title)
    return figure
