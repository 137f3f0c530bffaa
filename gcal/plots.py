"""Figures of identifiability and calibration, drawn on a given ``matplotlib`` Axes.

Every ``plot_*`` function takes the Axes to draw on (GTSAM's
``plot_pose3_on_axes``), returns it (:func:`plot_error_maps`: its colour
bar) and never calls ``plt.show()``. What they draw is computed apart:
:func:`residual_samples` and :func:`robot_drawing` return arrays, the rest
comes from the library's results. Titles name the method and the robot;
axes carry units. Figure sizes that keep the labels apart are in
:mod:`gcal.report`.
"""
import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm

from gcal.errors import GcalInputError
from gcal.identify import Identifiability
from gcal.kinematics import direct_kinematics, platform_points
from gcal.parameters import Layout, is_angle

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
    top = max(float(shown.max()), ident.threshold) * 100   # headroom for the legend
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


# --- identifiability across methods ---------------------------------------------------------------

_MARKERS = "osD^v<>pPX*h"


def _colour(i: int):
    """The i-th of ten distinct colours (tab10), so that each method keeps one colour."""
    return matplotlib.colormaps["tab10"](i % 10)


def plot_condition_vs_configurations(ax: Axes, data: dict, robot_name: str, paper: dict | None = None) -> Axes:
    """Condition number of the identifiable columns of W against the number of configurations.

    ``data``: ``{method: (n_list, cond_list)}``, one line per method on
    log-log axes. ``paper``: optional ``{method: (n, condition)}``, the
    paper's value drawn as an open marker of the method's colour.
    """
    if not data:
        raise ValueError("data must hold at least one method, got an empty dict")
    for i, (method, (n, cond)) in enumerate(data.items()):
        colour = _colour(i)
        ax.plot(n, cond, marker=_MARKERS[i % len(_MARKERS)], markersize=5, linewidth=1.3, color=colour, label=method)
        if paper and method in paper:
            pn, pc = paper[method]
            ax.plot([pn], [pc], marker=_MARKERS[i % len(_MARKERS)], markersize=10, linestyle="none",
                    markerfacecolor="none", markeredgecolor=colour, markeredgewidth=1.5)
    if paper:
        ax.plot([], [], marker="o", markersize=9, linestyle="none", markerfacecolor="none", markeredgecolor="grey",
                label="paper's value (open marker)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of configurations")
    ax.set_ylabel("condition number of W₁ (dimensionless)")
    ax.set_title(f"Condition number against campaign size, every method — {robot_name}")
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
        ax.plot(x[ok] - 0.4 + width * (i + 0.5), std[ok], marker=_MARKERS[i % len(_MARKERS)], markersize=4,
                linestyle="none", color=_colour(i), label=method)
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels([n + " (rad)" if n == "gamma" else n for n in names], rotation=90,
                       fontsize=_tick_font(len(names)))
    ax.set_xlim(-0.7, len(names) - 0.3)
    for edge in x[:-1] + 0.5:   # separate the parameters so each column of markers reads as one
        ax.axvline(edge, color="0.9", linewidth=0.6, zorder=0)
    ax.set_xlabel("parameter (no marker: not identifiable by that method)")
    ax.set_ylabel("predicted σ (m; rad for gamma)")
    ax.set_title(f"Predicted standard deviation per parameter, every method — {robot_name}")
    ax.grid(axis="y", which="major", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return ax


# --- one calibration ----------------------------------------------------------------------------

def _num(x: float) -> str:
    """Three significant digits, without an exponent between 0.01 and a million."""
    if x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e6):
        return f"{x:.3g}"
    return f"{x:.{max(0, 2 - int(np.floor(np.log10(abs(x)))))}f}" if x != 0 else "0"


def layout_of(names) -> Layout:
    """The :class:`gcal.parameters.Layout` whose storage order is ``names`` (a result's parameters)."""
    layout = Layout(gamma="gamma" in names, encoder_offsets=tuple(n for n in names if n.startswith("t")),
                    n_legs=max(6, sum(n.startswith("qoff") for n in names)))
    if layout.names != tuple(names):
        raise ValueError(f"names must be a layout's storage order, got {', '.join(names)}")
    return layout


def _what(result) -> str:
    return f"{result.method}, {result.nominal.name}"


def plot_estimates(ax: Axes, result, truth=None) -> Axes:
    """Estimate − nominal per parameter with ±1σ error bars, in mm (mrad for angles).

    Held (non-identifiable) parameters are marked at 0. ``truth``: optional
    :class:`gcal.robot.Robot` whose deviation from nominal is drawn too
    (simulated campaigns).
    """
    names = list(result.names)
    scale = np.array([1e3] * len(names))   # m -> mm, rad -> mrad
    dev = (result.estimate - result.nominal_vector) * scale
    std = result.std * scale
    free = np.asarray(result.identifiable, dtype=bool)
    x = np.arange(len(names))
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    ax.errorbar(x[free], dev[free], yerr=std[free], fmt="o", markersize=3.5, capsize=2.5, color=IDENTIFIABLE_COLOUR,
                label="estimate − nominal ± 1σ")
    if (~free).any():
        ax.plot(x[~free], np.zeros((~free).sum()), marker="x", markersize=7, linestyle="none",
                color=NON_IDENTIFIABLE_COLOUR, label="held at nominal (non-identifiable)")
    if truth is not None:
        true_dev = (truth.vector(layout_of(result.names)) - result.nominal_vector) * scale
        ax.plot(x, true_dev, marker="_", markersize=10, markeredgewidth=1.5, linestyle="none", color="black",
                label="truth − nominal")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=90, fontsize=_tick_font(len(names)))
    for label, k in zip(ax.get_xticklabels(), free):
        label.set_color(IDENTIFIABLE_COLOUR if k else NON_IDENTIFIABLE_COLOUR)
    ax.set_xlim(-0.7, len(names) - 0.3)
    angles = [n for n in names if is_angle(n)]
    ax.set_ylabel("estimate − nominal (mm" + ("; mrad for " + ", ".join(angles) if angles else "") + ")")
    ax.set_xlabel("parameter (storage order)")
    ax.set_title(f"Calibrated parameters against nominal — {_what(result)}")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return ax


def plot_correlation(ax: Axes, result) -> Axes:
    """Heatmap of the correlation matrix of the estimated (identifiable) parameters, with a colour bar."""
    names = [n for n, k in zip(result.names, result.identifiable) if k]
    C = np.asarray(result.correlation)
    im = ax.imshow(C, cmap="RdBu_r", vmin=-1.0, vmax=1.0, interpolation="nearest")
    ticks = np.arange(len(names))
    size = _tick_font(len(names))
    ax.set_xticks(ticks)
    ax.set_xticklabels(names, rotation=90, fontsize=size)
    ax.set_yticks(ticks)
    ax.set_yticklabels(names, fontsize=size)
    ax.set_xlabel("parameter")
    ax.set_ylabel("parameter")
    ax.set_title(f"Correlation of the estimated parameters — {_what(result)}")
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label="correlation coefficient (dimensionless)")
    return ax


# Residual types: what residual_rms reports, the unit shown and the factor from SI to it.
RESIDUAL_UNITS = {"q": ("µm", 1e6), "position": ("µm", 1e6), "orientation": ("µrad", 1e6),
                  "angle": ("µrad", 1e6), "encoder": ("µrad", 1e6), "lock": ("µrad", 1e6)}
RESIDUAL_LABELS = {"q": "leg readings q", "position": "position", "orientation": "orientation",
                   "angle": "inclinometer angles", "encoder": "encoder angles", "lock": "locked joints"}


def residual_samples(result) -> dict:
    """``{type: (values (m,), configuration (m,), down-weighted (m,) bool)}`` of the residuals at the solution.

    Values are in metres or radians; a full-pose block splits into
    ``orientation`` and ``position`` as in :func:`gcal.calibrate.residual_rms`.
    """
    down = {(k, t) for k, t, _ in result.downweighted}
    out = {}

    def add(kind, type_name, rows, e):
        cfg = np.repeat(rows, e.shape[1])
        flag = np.array([(int(k), type_name) in down for k in cfg], dtype=bool)
        v, c, f = out.get(kind, (np.empty(0), np.empty(0, int), np.empty(0, bool)))
        out[kind] = (np.r_[v, e.ravel()], np.r_[c, cfg], np.r_[f, flag])

    for b in result.blocks:
        type_name = f"lock set {b.lock}" if b.kind == "lock" else b.kind
        if b.kind == "pose":
            add("orientation", type_name, b.rows, b.error[:, :3])
            add("position", type_name, b.rows, b.error[:, 3:])
        else:
            add(b.kind, type_name, b.rows, b.error)
    return out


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
                       label=f"±σ of the noise, {_num(s)} {unit}" if sign > 0 else None)
    rms = float(np.sqrt(np.mean(values**2))) * factor
    rms_kept = float(np.sqrt(np.mean(values[~flagged] ** 2))) * factor if flagged.any() and (~flagged).any() else None
    extra = f" ({_num(rms_kept)} {unit} without down-weighted)" if rms_kept is not None else ""
    ax.set_xlabel(f"residual ({unit})")
    ax.set_ylabel("count" + (" (log scale)" if flagged.any() else ""))
    ax.set_title(f"{RESIDUAL_LABELS.get(kind, kind)}: RMS {_num(rms)} {unit}{extra}\n{_what(result)}", fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def standardised_residuals(result, noise) -> dict:
    """Whitened residuals divided by their expected spread: ``{type: (z (m,), configuration (m,), leverage (m,))}``.

    ``noise``: the :class:`gcal.noise.Noise` the calibration weighted with (its
    blocks carry their σ; ``noise`` gives the σ of full-pose rows).
    A residual whitened by its σ has, at a consistent least-squares solution,
    the variance ``1 − h`` with ``h`` its leverage (the diagonal of the hat
    matrix ``J (JᵀJ)⁻¹ Jᵀ`` of the whitened Jacobian over every unknown: the
    poses, the free geometry and the lock set variables). Leg readings have a
    large leverage because each configuration's pose absorbs most of their
    noise; ``z = r / (σ √(1 − h))`` is then N(0, 1) for every type. The
    leverage is computed exactly from the block structure: the pose of
    configuration ``k`` only touches its own rows ``A_k``, so
    ``h = diag(A_k (A_kᵀA_k)⁻¹ A_kᵀ) + diag(C_k S⁻¹ C_kᵀ)`` with ``C_k`` the
    global columns projected off ``A_k`` and ``S = Σ C_kᵀC_k``. Robust
    weights are not applied. Rows with ``1 − h`` below 1e-9 (nothing to
    check them against) get ``z = NaN``. Types as :func:`residual_samples`.
    """
    from gcal.graph import row_sigmas
    free = np.flatnonzero(np.asarray(result.identifiable, dtype=bool))
    lock_cols, n_global = {}, free.size
    for b in result.blocks:
        if b.kind == "lock" and b.lock not in lock_cols:
            lock_cols[b.lock] = np.arange(n_global, n_global + b.H_lock.shape[2])
            n_global += b.H_lock.shape[2]
    per_config = {}          # k -> [(kind label, block index, element offset, e_w, A, B)]
    for bi, b in enumerate(result.blocks):
        sig = row_sigmas(b, noise)
        e = b.error / sig
        A = b.H_pose / sig[None, :, None]
        G = b.H_geom[:, :, free] / sig[None, :, None]
        for j, k in enumerate(b.rows):
            B = np.zeros((e.shape[1], n_global))
            B[:, :free.size] = G[j]
            if b.kind == "lock":
                B[:, lock_cols[b.lock]] = b.H_lock[j] / sig[:, None]
            per_config.setdefault(int(k), []).append((bi, j, e[j], A[j], B))
    S = np.zeros((n_global, n_global))
    projected = {}
    for k, parts in per_config.items():
        A = np.vstack([p[3] for p in parts])
        B = np.vstack([p[4] for p in parts])
        Q, _ = np.linalg.qr(A)
        C = B - Q @ (Q.T @ B)
        S += C.T @ C
        projected[k] = (np.sum(Q**2, axis=1), C)
    S_inv = np.linalg.pinv(S, hermitian=True)
    lev = [np.zeros(b.error.shape) for b in result.blocks]
    for k, parts in per_config.items():
        h_pose, C = projected[k]
        h = h_pose + np.einsum("ij,jk,ik->i", C, S_inv, C)
        start = 0
        for bi, j, e, _, _ in parts:
            lev[bi][j] = h[start:start + e.size]
            start += e.size
    out = {}

    def add(kind, rows, e_w, h):
        spread = np.sqrt(np.clip(1.0 - h, 0.0, None))
        z = np.where(spread > np.sqrt(1e-9), e_w / np.where(spread > 0, spread, 1.0), np.nan)
        cfg = np.repeat(rows, e_w.shape[1])
        old = out.get(kind, (np.empty(0), np.empty(0, int), np.empty(0)))
        out[kind] = (np.r_[old[0], z.ravel()], np.r_[old[1], cfg], np.r_[old[2], h.ravel()])

    for b, h in zip(result.blocks, lev):
        e_w = b.error / row_sigmas(b, noise)
        if b.kind == "pose":
            add("orientation", b.rows, e_w[:, :3], h[:, :3])
            add("position", b.rows, e_w[:, 3:], h[:, 3:])
        else:
            add(b.kind, b.rows, e_w, h)
    return out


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

    ``before``/``after``: :class:`gcal.accuracy.Accuracy` or None (at least
    one). A log scale is used when the values span more than 30×.
    """
    models = [(label, a) for label, a in (("nominal (before)", before), ("calibrated (after)", after))
              if a is not None]
    if not models:
        raise ValueError("plot_accuracy needs 'before' or 'after', got neither")
    stats = ("mean", "RMS", "max")
    x = np.arange(len(stats))
    width = 0.8 / len(models)
    colours = {"nominal (before)": "tab:orange", "calibrated (after)": "tab:green"}
    all_values = []
    for i, (label, a) in enumerate(models):
        values = 1e6 * np.array([a.position.mean, a.position.rms, a.position.max])
        all_values.extend(values)
        bars = ax.bar(x - 0.4 + width * (i + 0.5), values, width * 0.9, label=f"{label}: {a.robot}",
                      color=colours[label])
        ax.bar_label(bars, labels=[_num(v) for v in values], fontsize=8, padding=2)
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
    ax.set_title(f"Held-out accuracy, {n} configurations — {method}, {robot_name}")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(axis="y", which="both", alpha=0.3)
    return ax


def plot_error_maps(axes, positions: np.ndarray, before, after, method: str, robot_name: str):
    """Held-out configurations in x–y coloured by position error (µm), one panel per model.

    ``axes``: two Axes (before, after) of one figure; ``positions``:
    ``(n, 3)`` world positions of the held-out configurations (m), in the
    order of the accuracies' ``position_errors``. The panels share one
    logarithmic colour scale and one colour bar. Returns the colour bar.
    """
    axes = list(axes)
    models = [("before (nominal)", before), ("after (calibrated)", after)]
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
        ax.set_xlabel("x (mm, world frame)")
        ax.set_ylabel("y (mm, world frame)")
        ax.set_title(f"{label}: RMS {_num(1e6 * a.position.rms)} µm\n{method}, {robot_name}", fontsize=10)
        ax.grid(alpha=0.3)
    return axes[0].figure.colorbar(sc, ax=axes, label="position error (µm, log scale)", shrink=0.9)


def _magnification(displacement: float, size: float) -> float:
    """A round factor (1, 2 or 5 × 10^k) that makes ``displacement`` at most 20 % of ``size``."""
    if displacement <= 0:
        return 1.0
    raw = 0.2 * size / displacement
    k = np.floor(np.log10(raw))
    for m in (5, 2, 1):
        if m * 10**k <= raw:
            return float(m * 10**k)
    return float(10**k)


def robot_drawing(nominal, calibrated, q, magnify: float | None = None) -> dict:
    """The points of :func:`plot_robot_3d`: both robots at leg readings ``q`` (L,), displacements magnified.

    Returns ``{"nominal": (A (L, 3), P (L, 3)), "calibrated": (A, P), "magnify": factor}``
    with ``P`` the world S-joint centres from each robot's direct kinematics.
    """
    q = np.asarray(q, dtype=float).reshape(1, -1)
    points = {}
    for label, robot in (("nominal", nominal), ("calibrated", calibrated)):
        R, t, ok = direct_kinematics(q, robot)
        if not ok.all():
            raise GcalInputError(f"the direct kinematic model of {robot.name!r} found no pose for the drawn readings")
        points[label] = (np.array(robot.base), platform_points(R, t, robot.platform)[0])
    (A0, P0), (A1, P1) = points["nominal"], points["calibrated"]
    if magnify is None:
        size = float(np.ptp(np.vstack([A0, P0]), axis=0).max())
        magnify = _magnification(float(max(np.abs(A1 - A0).max(), np.abs(P1 - P0).max())), size)
    points["calibrated"] = (A0 + magnify * (A1 - A0), P0 + magnify * (P1 - P0))
    points["magnify"] = float(magnify)
    return points


def plot_robot_3d(ax, nominal, calibrated, q, method: str, magnify: float | None = None):
    """3-D drawing of the nominal robot at leg readings ``q`` and the calibration's corrections (a 3-D Axes).

    The nominal robot is drawn in grey; a red arrow from each joint centre
    shows where the calibrated robot puts it (``A_i``, and the S-joint centre
    reached by the direct kinematics at the same readings), magnified by the
    factor in the title and the legend; the calibrated platform and base are
    the dashed red outlines through the arrow tips. Joint numbers are set
    outside the outlines so that they do not cover each other or the legs.
    """
    d = robot_drawing(nominal, calibrated, q, magnify)
    (A0, P0), (A1, P1), m = d["nominal"], d["calibrated"], d["magnify"]
    grey, red = "0.45", "tab:red"
    for i in range(len(A0)):
        ax.plot(*np.c_[A0[i], P0[i]], color=grey, linewidth=1.2, label="nominal robot" if i == 0 else None)
    for ring, style in ((A0, dict(color=grey, linewidth=1.0)), (P0, dict(color=grey, linewidth=1.6)),
                        (A1, dict(color=red, linewidth=0.9, linestyle="--")),
                        (P1, dict(color=red, linewidth=0.9, linestyle="--"))):
        ax.plot(*np.r_[ring, ring[:1]].T, **style)
    ax.scatter(*np.r_[A0, P0].T, color=grey, s=14, depthshade=False)
    tails, arrows = np.r_[A0, P0], np.r_[A1 - A0, P1 - P0]
    ax.quiver(*tails.T, *arrows.T, color=red, linewidth=1.8, arrow_length_ratio=0.3,
              label=f"calibrated − nominal joint centre, ×{m:g} (1 mm is drawn {m:g} mm long)")
    ax.plot([], [], color=red, linestyle="--", linewidth=0.9, label=f"calibrated base and platform, ×{m:g}")
    size = float(np.ptp(np.r_[A0, P0], axis=0).max())
    for points, prefix, dz in ((A0, "A", -0.04), (P0, "B", 0.04)):
        centre = points.mean(axis=0)
        for i, p in enumerate(points):
            out = p - centre
            out[2] = 0.0
            out = out / max(np.linalg.norm(out), 1e-12)
            ax.text(*(p + 0.09 * size * out + [0, 0, dz * size]), f"{prefix}{i + 1}", fontsize=7, color="0.25",
                    ha="center", va="center")
    pts = np.r_[A0, P0, A1, P1]
    centre, half = pts.mean(axis=0), 0.6 * np.ptp(pts, axis=0).max()
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"Nominal robot and the calibration's corrections, drawn ×{m:g}\n{method}, {nominal.name}",
                 fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    return ax
