"""Figures of identifiability and calibration, drawn on a given ``matplotlib`` Axes.

Every ``plot_*`` function takes the Axes to draw on (GTSAM's
``plot_pose3_on_axes``), returns it (:func:`plot_error_maps`: its colour
bar) and never calls ``plt.show()``. What they draw is computed apart:
:func:`residual_samples` and :func:`robot_drawing` return arrays, the rest
comes from the library's results. Titles name the method and the robot;
axes carry units. Figure sizes that keep the labels apart are in
:mod:`gcal.report.paper_report` and :mod:`gcal.report.calibration_report`.

This module draws one calibration; the identifiability figures are in
:mod:`gcal.report.identify_plots`, the robot drawing in :mod:`gcal.report.robot_plots` and
the residual arrays in :mod:`gcal.estimation.residuals` (all importable from here).
"""
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm

from gcal.factors.registry import geometry_vector
from gcal.model.parameters import (DRIFT_NAMES, INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES, Layout, geometry_names,
                                   is_angle)
# Re-exported: the figures' public names stay importable from gcal.report.plots.
from gcal.report.identify_plots import (R_FLOOR, plot_condition_vs_configurations, plot_predicted_std,  # noqa: F401
                                plot_r_diagonal)
from gcal.report.robot_plots import plot_robot_3d, robot_drawing
from gcal.report.style import IDENTIFIABLE_COLOUR, NON_IDENTIFIABLE_COLOUR, short_number, tick_font, method_and_robot, plain
from gcal.estimation.residuals import RESIDUAL_LABELS, RESIDUAL_UNITS, residual_samples, standardised_residuals


# --- one calibration ----------------------------------------------------------------------------

def layout_of(names) -> Layout:
    """The :class:`gcal.model.parameters.Layout` whose storage order is ``names`` (a result's parameters)."""
    n_legs = max(6, sum(n.startswith("qoff") for n in names))
    rest = tuple(names[len(geometry_names(n_legs)):])
    charts = INSTRUMENT_FRAME_NAMES + TARGET_FRAME_NAMES + DRIFT_NAMES
    layout = Layout(measured=tuple(n for n in rest if n not in charts),
                    frame=INSTRUMENT_FRAME_NAMES[0] in rest, target=TARGET_FRAME_NAMES[0] in rest,
                    drift=DRIFT_NAMES[0] in rest, n_legs=n_legs)
    if layout.names != tuple(names):
        raise ValueError(f"names must be a layout's storage order, got {', '.join(names)}")
    return layout


def plot_estimates(ax: Axes, result, truth=None, angles: bool = False, frame: str = "") -> Axes:
    """Estimate − nominal per parameter with ±1σ error bars: the lengths in mm, or with ``angles`` the angles in mrad.

    One unit per axis: :func:`estimate_panels` says which panels a result
    needs. The instrument and target frames' chart coordinates are not drawn
    (the report gives those frames as poses). Held (non-identifiable)
    parameters are marked at 0. ``truth``: optional :class:`gcal.model.robot.Robot`
    whose deviation from nominal is drawn too (simulated campaigns).
    ``frame``: words for the frame the base coordinates are shown in, for the
    title (empty: the robot file's).
    """
    names = list(result.names)
    picked = np.array([_panel_of(n, result.robot.architecture) == ("angle" if angles else "length") for n in names])
    if not picked.any():
        raise ValueError(f"the result has no {'angle' if angles else 'length'} parameter to draw")
    dev = ((result.estimate - result.nominal_vector) * 1e3)[picked]   # m -> mm, rad -> mrad
    std = (result.std * 1e3)[picked]
    free = np.asarray(result.identifiable, dtype=bool)[picked]
    shown = [n for n, k in zip(names, picked) if k]
    x = np.arange(len(shown))
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    ax.errorbar(x[free], dev[free], yerr=std[free], fmt="o", markersize=3.5, capsize=2.5, color=IDENTIFIABLE_COLOUR,
                label="estimate − nominal ± 1σ")
    if (~free).any():
        ax.plot(x[~free], np.zeros((~free).sum()), marker="x", markersize=7, linestyle="none",
                color=NON_IDENTIFIABLE_COLOUR, label="held at nominal (non-identifiable)")
    if truth is not None:
        true_dev = ((geometry_vector(truth, layout_of(result.names)) - result.nominal_vector) * 1e3)[picked]
        ax.plot(x, true_dev, marker="_", markersize=10, markeredgewidth=1.5, linestyle="none", color="black",
                label="truth − nominal" + (" (robot file's frame)" if frame else ""))
    ax.set_xticks(x)
    ax.set_xticklabels(shown, rotation=90, fontsize=tick_font(len(names)))
    for label, k in zip(ax.get_xticklabels(), free):
        label.set_color(IDENTIFIABLE_COLOUR if k else NON_IDENTIFIABLE_COLOUR)
    ax.set_xlim(-0.7, len(shown) - 0.3)
    ax.set_ylabel("estimate − nominal (mrad)" if angles else "estimate − nominal (mm)")
    ax.set_xlabel("angle parameter" if angles else "length parameter (storage order)")
    ax.set_title(f"Calibrated angles\n{method_and_robot(result)}" if angles else
                 f"Calibrated lengths against nominal — {method_and_robot(result)}"
                 + (f"\nbase joints shown in {frame}" if frame else ""), fontsize=9 if angles else 10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return ax


def _panel_of(name: str, architecture: str) -> str | None:
    """``"length"``, ``"angle"``, or None for a frame's chart coordinate (not drawn)."""
    if name in INSTRUMENT_FRAME_NAMES or name in TARGET_FRAME_NAMES:
        return None
    return "angle" if is_angle(name, architecture) else "length"


def estimate_panels(result) -> list[bool]:
    """The ``angles`` arguments of the :func:`plot_estimates` panels ``result`` needs: lengths, and angles if any."""
    kinds = {_panel_of(n, result.robot.architecture) for n in result.names}
    return [False] + ([True] if "angle" in kinds else [])


def plot_correlation(ax: Axes, result) -> Axes:
    """Heatmap of the correlation matrix of the estimated (identifiable) parameters, with a colour bar."""
    names = [n for n, k in zip(result.names, result.identifiable) if k]
    C = np.asarray(result.correlation)
    im = ax.imshow(C, cmap="RdBu_r", vmin=-1.0, vmax=1.0, interpolation="nearest")
    ticks = np.arange(len(names))
    size = tick_font(len(names))
    ax.set_xticks(ticks)
    ax.set_xticklabels(names, rotation=90, fontsize=size)
    ax.set_yticks(ticks)
    ax.set_yticklabels(names, fontsize=size)
    ax.set_xlabel("parameter")
    ax.set_ylabel("parameter")
    ax.set_title(f"Correlation of the estimated parameters — {method_and_robot(result)}")
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label="correlation coefficient (dimensionless)")
    return ax


def plot_residual_histogram(ax: Axes, result, kind: str, sigma: float | None = None) -> Axes:
    """Histogram of the residuals of one measurement type (µm or µrad), down-weighted ones marked.

    The bin width follows the kept residuals and the bins extend to the
    down-weighted ones, which are drawn in red and also as ticks under the
    axis; the count axis is logarithmic when there are any. ``sigma``:
    optional noise standard deviation of that type (m or rad), drawn as ±σ
    lines (the residuals are smaller than the noise where the fit absorbs it).
    """
    samples = residual_samples(result)
    if kind not in samples:
        raise ValueError(f"kind must be one of {', '.join(samples)}, got {kind!r}")
    values, _, flagged = samples[kind]
    unit, factor = RESIDUAL_UNITS[kind]
    v = values * factor
    kept = v[~flagged] if (~flagged).any() else v
    core = np.histogram_bin_edges(kept, bins=min(40, max(10, int(np.sqrt(kept.size)))))
    width = core[1] - core[0] if core[1] > core[0] else 1.0
    lo = min(core[0], v.min())
    hi = max(core[-1], v.max())
    bins = core[0] + width * np.arange(np.floor((lo - core[0]) / width), np.ceil((hi - core[0]) / width) + 1)
    if bins.size > 400:   # far outliers: coarser bins rather than thousands of empty ones
        bins = np.linspace(lo, hi, 401)
    counts, _, _ = ax.hist(v[~flagged], bins=bins, color=IDENTIFIABLE_COLOUR, alpha=0.85,
                           label=f"kept ({(~flagged).sum()})")
    peak = max(float(np.max(counts)), 1.0)
    if flagged.any():
        ax.hist(v[flagged], bins=bins, color=NON_IDENTIFIABLE_COLOUR, alpha=0.9,
                label=f"down-weighted configurations ({flagged.sum()} values)")
        # Each one also as a tick under the axis: a single count is hard to see in a histogram.
        ax.plot(v[flagged], np.full(flagged.sum(), 0.0), marker="|", markersize=14, markeredgewidth=1.5,
                linestyle="none", color=NON_IDENTIFIABLE_COLOUR, clip_on=False, transform=ax.get_xaxis_transform())
        ax.set_yscale("log")
    # Headroom above the bars for the legend, which would otherwise hide them.
    ax.set_ylim(*((0.5, peak * 40) if flagged.any() else (0, peak * 1.45)))
    if sigma is not None and sigma > 0:
        s = sigma * factor
        for sign in (-1, 1):
            ax.axvline(sign * s, color="black", linestyle="--", linewidth=1,
                       label=f"±σ of the noise, {short_number(s)} {unit}" if sign > 0 else None)
    rms = float(np.sqrt(np.mean(values**2))) * factor
    rms_kept = float(np.sqrt(np.mean(values[~flagged] ** 2))) * factor if flagged.any() and (~flagged).any() else None
    extra = f" ({short_number(rms_kept)} {unit} without down-weighted)" if rms_kept is not None else ""
    ax.set_xlabel(f"residual ({unit})")
    ax.set_ylabel("count" + (" (log scale)" if flagged.any() else ""))
    ax.set_title(f"{RESIDUAL_LABELS.get(kind, kind)}: RMS {short_number(rms)} {unit}{extra}\n{method_and_robot(result)}", fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_standardised_residuals(ax: Axes, samples: dict, kind: str, what: str = "") -> Axes:
    """Histogram of the standardised residuals of one type against the N(0, 1) density they follow when consistent.

    ``samples``: :func:`standardised_residuals`; ``what``: method and robot,
    a second title line. The axis spans ±4 (up to ±6 when the residuals do);
    values beyond are counted in the outermost bins and named in the legend.
    """
    if kind not in samples:
        raise ValueError(f"kind must be one of {', '.join(samples)}, got {kind!r}")
    z = samples[kind][0]
    z = z[np.isfinite(z)]
    if z.size == 0:
        raise ValueError(f"no {kind} residual has a spread to standardise by")
    edge = float(min(max(4.0, np.ceil(np.abs(z).max())), 6.0))
    bins = np.linspace(-edge, edge, int(8 * edge) + 1)
    outside = int(np.sum(np.abs(z) > edge))
    shown = np.clip(z, -edge + 1e-9, edge - 1e-9)
    label = f"{z.size} residuals" + (f" ({outside} beyond ±{edge:g}, counted in the end bins)" if outside else "")
    counts, _, _ = ax.hist(shown, bins=bins, color=IDENTIFIABLE_COLOUR, alpha=0.85, label=label)
    x = np.linspace(-edge, edge, 400)
    width = bins[1] - bins[0]
    ax.plot(x, z.size * width * np.exp(-0.5 * x**2) / np.sqrt(2 * np.pi), color="black", linewidth=1.2,
            label="N(0, 1): consistent with the stated noise")
    ax.set_ylim(0, max(float(counts.max()), z.size * width / np.sqrt(2 * np.pi)) * 1.45)
    ax.set_xlim(-edge, edge)
    spread = float(np.std(z))
    beyond = int(np.sum(np.abs(z) > 3))
    expected = 0.0027 * z.size             # P(|N(0, 1)| > 3)
    ax.set_xlabel("r / (σ √(1 − leverage)), dimensionless")
    ax.set_ylabel("count")
    ax.set_title(f"{RESIDUAL_LABELS.get(kind, kind)}" + (f" — {what}" if what else "")
                 + f"\nspread {spread:.2f} (1 expected); {beyond} beyond ±3 ({expected:.1f} expected)",
                 fontsize=9.5)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_accuracy(ax: Axes, before, after, method: str, robot_name: str) -> Axes:
    """Mean, RMS and max held-out position error in µm, before and after calibration.

    ``before``/``after``: :class:`gcal.analysis.accuracy.Accuracy` or None (at least
    one). A log scale is used when the values span more than 30×.
    """
    models = [(label, a) for label, a in ((before_label(before), before), ("calibrated (after)", after))
              if a is not None]
    if not models:
        raise ValueError("plot_accuracy needs 'before' or 'after', got neither")
    stats = ("mean", "RMS", "max")
    x = np.arange(len(stats))
    width = 0.8 / len(models)
    colours = {models[0][0]: "tab:orange", "calibrated (after)": "tab:green"}
    all_values = []
    for i, (label, a) in enumerate(models):
        values = 1e6 * np.array([a.position.mean, a.position.rms, a.position.max])
        all_values.extend(values)
        bars = ax.bar(x - 0.4 + width * (i + 0.5), values, width * 0.9, label=f"{label}: {a.robot}",
                      color=colours[label])
        ax.bar_label(bars, labels=[short_number(v) for v in values], fontsize=8, padding=2)
    all_values = np.array(all_values)
    if all_values.min() > 0 and all_values.max() / all_values.min() > 30:
        ax.set_yscale("log")
        ax.set_ylim(all_values.min() / 3, all_values.max() * 5)
    else:
        ax.set_ylim(0, all_values.max() * 1.2)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{s} error" for s in stats])
    ax.set_xlabel("statistic of ‖p_predicted − p_measured‖ over the held-out configurations")
    ax.set_ylabel("held-out position error (µm)")
    n = models[0][1].n
    ax.set_title(f"Held-out accuracy, {n} configurations — {method}, {plain(robot_name)}")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(axis="y", which="both", alpha=0.3)
    return ax


def before_label(before) -> str:
    """The name of the model before calibration: ``registered nominal`` when it was registered to the measurements."""
    return "registered nominal (before)" if before is not None and before.registered else "nominal (before)"


def plot_error_maps(axes, positions: np.ndarray, before, after, method: str, robot_name: str,
                    frame: str = "base frame F_-1"):
    """Held-out configurations in x–y coloured by position error (µm), one panel per model.

    ``axes``: two Axes (before, after) of one figure; ``positions``:
    ``(n, 3)`` positions of the held-out configurations (m) in ``frame`` (the
    axis labels name it), in the order of the accuracies' ``position_errors``.
    The panels share one logarithmic colour scale and one colour bar. Returns
    the colour bar.
    """
    axes = list(axes)
    models = [(f"before: {before_label(before).removesuffix(' (before)')}", before), ("after: calibrated", after)]
    if len(axes) != 2:
        raise ValueError(f"axes must be two Axes (before, after), got {len(axes)}")
    if before is None or after is None:
        raise ValueError("plot_error_maps needs both 'before' and 'after'")
    p = np.asarray(positions, dtype=float)
    if p.shape != (before.n, 3) or after.n != before.n:
        raise ValueError(f"positions must have shape ({before.n}, 3) like the accuracies, got {p.shape}")
    errors = [1e6 * np.asarray(a.position_errors) for _, a in models]
    lo = max(min(e.min() for e in errors), 1e-3)
    hi = max(e.max() for e in errors)
    norm = LogNorm(vmin=lo, vmax=max(hi, lo * 10))
    sc = None
    for ax, (label, a), e in zip(axes, models, errors):
        sc = ax.scatter(1e3 * p[:, 0], 1e3 * p[:, 1], c=e, norm=norm, cmap="viridis", s=28, edgecolors="k",
                        linewidths=0.3)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x (mm, {frame})")
        ax.set_ylabel(f"y (mm, {frame})")
        ax.set_title(f"{label}: RMS {short_number(1e6 * a.position.rms)} µm\n{method}, {plain(robot_name)}", fontsize=10)
        ax.grid(alpha=0.3)
    return axes[0].figure.colorbar(sc, ax=axes, label="position error (µm, log scale)", shrink=0.9)
