"""The report of one calibration: figures as PNG files and one self-contained ``report.html``.

The page shows the verdict (status, χ² consistency, held-out accuracy
against the noise floor), the estimates with their σ, the correlated pairs,
the residuals per measurement type, the inputs and versions it was computed
from, and the figures drawn with :mod:`gcal.report.plots` (embedded, see
:mod:`gcal.report.html`).
"""
import math
from pathlib import Path

import numpy as np

from gcal import __version__

from gcal.report import plots
from gcal.io.campaign_sigmas import rms_position_sigma
from gcal.factors.registry import geometry_vector, noise_keys
from gcal.estimation.graph import Problem
from gcal.io.noise import Noise
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES, is_angle
from gcal.report.html import escape_html, new_figure, img_tag, html_page, png_bytes
from gcal.report.frames import displayed, frame_name, gauge_html, poses_html
from gcal.report.repeat_plots import repeat_figure
from gcal.estimation.repeats import repeated_configurations
from gcal.model.robot import Robot
from gcal.report.style import plain


def _held_out_positions(before, held_out_campaign):
    """World positions of the configurations of ``before`` (measured if the campaign is given, else predicted)."""
    if held_out_campaign is not None:
        rows = np.flatnonzero(held_out_campaign.has_position & (held_out_campaign.lock_set < 0))
        if rows.size == before.n:
            return held_out_campaign.position[rows]
    return before.predicted_positions


def _in_base_frame(result, positions):
    """Measured positions ``(n, 3)`` carried into the base frame by the estimated instrument frame (if any)."""
    frames = result.frames
    if frames is None:
        return positions
    return (positions - frames.instrument_t_base) @ frames.instrument_R_base     # Rᵀ(p − t), row by row


def calibration_figures(result, problem: Problem, before=None, after=None, held_out_campaign=None,
                        truth: Robot | None = None, report_frame=None) -> dict:
    """``{file stem: Figure}`` of one calibration (what :func:`calibration_report` writes).

    ``report_frame``: base joints whose best-fit frame the estimates and the
    robot drawing are shown in (:func:`gcal.report.frames.parse_report_frame`; None: the robot's).
    """
    method, name = result.method, result.nominal.name
    shown = displayed(result, report_frame)
    figs = {}
    panels = plots.estimate_panels(result)
    fig = new_figure(12.5 + 3.0 * (len(panels) - 1), 5.2)
    axes = np.atleast_1d(fig.subplots(1, len(panels), width_ratios=[4, 1][:len(panels)]))
    for ax, angles in zip(axes, panels):
        plots.plot_estimates(ax, shown, truth=truth, angles=angles,
                             frame="" if report_frame is None else frame_name(report_frame, result.nominal.n_legs))
    figs["estimates"] = fig

    n = int(result.rank)
    side = min(max(6.0, 0.2 * n + 2.5), 14.0)
    fig = new_figure(side + 1.2, side)
    plots.plot_correlation(fig.add_subplot(), result)
    figs["correlation"] = fig

    samples = plots.standardised_residuals(result, problem.noise)
    kinds = [k for k, (z, _, _) in samples.items() if np.isfinite(z).any()]
    cols = min(3, len(kinds))
    rows = math.ceil(len(kinds) / cols)
    fig = new_figure(4.8 * cols, 3.9 * rows)
    for i, kind in enumerate(kinds):
        plots.plot_standardised_residuals(fig.add_subplot(rows, cols, i + 1), samples, kind,
                                          f"{method}, {plain(name)}")
    figs["residuals"] = fig

    if before is not None or after is not None:
        fig = new_figure(7.5, 4.6)
        plots.plot_accuracy(fig.add_subplot(), before, after, method, name)
        figs["accuracy"] = fig
    if before is not None and after is not None:
        fig = new_figure(11.0, 5.0)
        axes = fig.subplots(1, 2, sharex=True, sharey=True)
        fig.get_layout_engine().set(h_pad=0.15, hspace=0.0)
        plots.plot_error_maps(axes, _in_base_frame(result, _held_out_positions(before, held_out_campaign)), before,
                              after, method, name)
        figs["error_map"] = fig

    repeats = repeated_configurations(problem.campaign, problem.noise)
    if repeats is not None:
        figs["repeats"] = repeat_figure(repeats, new_figure(11.0, 4.4), f"{method}, {name}")
    q = (held_out_campaign if held_out_campaign is not None else problem.campaign).q[0]
    fig = new_figure(7.5, 7.0)
    plots.plot_robot_3d(fig.add_subplot(projection="3d"), result.nominal, shown.robot, q, method)
    figs["robot_3d"] = fig
    return figs


_RESIDUAL_UNITS = {k: u for k, (u, _) in plots.RESIDUAL_UNITS.items()}

CORRELATION_LIMIT = 0.9      # pairs of estimates more correlated than this are listed
FLOOR_RATIO = 1.5            # held-out RMS up to this multiple of the noise floor counts as at the floor


def _gtsam_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("gtsam")
    except PackageNotFoundError:
        return "unknown"


def sha256_of(path) -> str:
    """SHA-256 of a file's bytes, hex."""
    import hashlib
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def provenance_of(inputs: dict, noise: Noise, command: list[str] | None = None) -> dict:
    """What a calibration was computed from, for its report.

    ``inputs``: ``{role: path or None}``, e.g. ``{"campaign": "c.csv", "robot": None}``
    (None: the built-in Table 1 robot). ``command``: the arguments after ``gcal``.
    Returns ``{"inputs": [{"role", "file", "sha256"}], "noise": {type: σ}, "command",
    "gcal", "gtsam", "date"}`` (σ in m or rad, date in UTC).
    """
    import shlex
    from dataclasses import asdict
    from datetime import datetime, timezone
    files = []
    for role, path in inputs.items():
        if path is None:
            files.append({"role": role, "file": "built-in: the paper's Table 1 robot", "sha256": None})
        else:
            files.append({"role": role, "file": str(path), "sha256": sha256_of(path)})
    return {"inputs": files, "noise": asdict(noise),
            "command": None if command is None else shlex.join(["gcal", *command]),
            "gcal": __version__, "gtsam": _gtsam_version(),
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")}


_NOISE_UNITS = {k.name: f"{k.unit} — {k.meaning}" for k in noise_keys()}   # the registry's --noise keys


def _provenance_html(prov: dict) -> str:
    rows = "".join(f"<tr><td>{escape_html(f['role'])}</td><td><code>{escape_html(f['file'])}</code></td>"
                   f"<td><code>{escape_html(f['sha256'] or '—')}</code></td></tr>" for f in prov["inputs"])
    noise = "; ".join(f"{escape_html(k)} = {v:g} {escape_html(_NOISE_UNITS.get(k, ''))}" for k, v in prov["noise"].items())
    command = f"<code>{escape_html(prov['command'])}</code>" if prov["command"] else "— (called from Python)"
    return (("<table><tr><th>input</th><th>file</th><th>SHA-256</th></tr>" + rows + "</table>" if rows else
             "<p>No input files were named (called from Python).</p>")
            + f"<p>Noise model (1 σ): {noise}.<br>Command: {command}.<br>gcal {escape_html(prov['gcal'])}, "
              f"gtsam {escape_html(prov['gtsam'])}; computed {escape_html(prov['date'])}.</p>")


def _sigmas_html(campaign) -> str:
    """A line on the campaign's σ columns, which weigh their readings instead of the noise model."""
    if not campaign.sigmas:
        return ""
    parts = []
    for name, s in campaign.sigmas.items():
        given = s[np.isfinite(s)]
        if given.size:
            parts.append(f"<code>{escape_html(name)}</code> on {given.size} rows ({given.min():.3g} to {given.max():.3g})")
    return "" if not parts else ("<p>Readings with a σ of their own (m or rad), which weigh them instead of the "
                                 f"noise model: {'; '.join(parts)}.</p>")


def correlated_pairs(result, limit: float = CORRELATION_LIMIT) -> list[tuple[str, str, float]]:
    """Pairs of estimated parameters with ``|correlation| > limit``, most correlated first."""
    names = [n for n, k in zip(result.names, result.identifiable) if k]
    C = np.asarray(result.correlation)
    i, j = np.triu_indices(len(names), k=1)
    big = np.abs(C[i, j]) > limit
    pairs = [(names[a], names[b], float(C[a, b])) for a, b in zip(i[big], j[big])]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def verdict_html(result, problem: Problem, after, samples: dict) -> str:
    """The verdict box: status, χ² consistency, held-out RMS against the instrument's noise floor."""
    fit = getattr(result, "fit", None)            # bridge until CalibrationResult.fit lands
    status = getattr(result, "status", None)      # bridge until CalibrationResult.fit lands
    trusted = getattr(result, "trusted", None)    # bridge until CalibrationResult.fit lands
    if status is None:
        status = "converged" if result.converged else "not converged"
    items = [f"<li><b>Status</b>: {escape_html(status)} after {result.iterations} iterations ({escape_html(result.message)}).</li>"]
    if fit is not None:
        items.append(
            f"<li><b>χ² consistency</b>: χ² = {fit.chi2:.1f} for {fit.dof} degrees of freedom, reduced χ² "
            f"{fit.reduced_chi2:.3f}, noise scale {fit.noise_scale:.3f} (√ reduced χ²), p = {fit.p_value:.3g}: "
            + ("<span class='ok'>consistent with the stated noise</span>" if fit.consistent else
               "<span class='bad'>not consistent with the stated noise</span>") + ".</li>")
        if fit.advice:
            items.append(f"<li><b>Advice</b>: {escape_html(fit.advice)}.</li>")
        if getattr(result, "noise_scale_applied", False):    # bridge until CalibrationResult.fit lands
            items.append(f"<li>The reported σ are multiplied by the noise scale {fit.noise_scale:.3f} "
                         "(<code>--noise-scale estimate</code>).</li>")
    else:
        items.append("<li><b>χ² consistency</b>: not computed by this version of gcal.</li>")
    spreads = ", ".join(f"{escape_html(plots.RESIDUAL_LABELS.get(k, k))} {np.nanstd(z):.2f}"
                        for k, (z, _, _) in samples.items() if np.isfinite(z).any())
    items.append(f"<li><b>Standardised residuals</b> (1 expected for each type): {spreads}.</li>")
    if after is not None:
        sigma = rms_position_sigma(problem.campaign, problem.noise.position)   # the σ columns where given
        floor = math.sqrt(3.0) * sigma
        ratio = after.position.rms / floor
        at_floor = ratio <= FLOOR_RATIO
        items.append(
            f"<li><b>Held-out accuracy</b>: position RMS {1e6 * after.position.rms:.3g} µm on {after.n} "
            f"configurations against the instrument's noise floor of {1e6 * floor:.3g} µm (√3 × the position σ "
            f"{1e6 * sigma:.3g} µm{' (RMS of the points’ own σ)' if 'sigma_px' in problem.campaign.sigmas else ''}: "
            f"the RMS of the measurement error alone), ratio {ratio:.2f}: "
            + (f"<span class='ok'>at the noise floor</span> (ratio ≤ {FLOOR_RATIO:g})" if at_floor else
               f"<span class='bad'>above the noise floor</span> (ratio > {FLOOR_RATIO:g}): errors the model does "
               "not describe remain, or the stated position noise is too small") + ".</li>")
    else:
        items.append("<li><b>Held-out accuracy</b>: no configurations were held out (<code>--holdout</code>).</li>")
    head, cls = verdict_line(result, trusted)
    return (f'<div class="verdict"><p class="{cls}"><b>Verdict: {escape_html(head)}</b></p><ul>{"".join(items)}</ul>'
            "</div>")


def verdict_line(result, trusted) -> tuple[str, str]:
    """``(the one verdict, its CSS class)``: whether the calibrated robot, and then its σ, can be used."""
    fit = getattr(result, "fit", None)
    if trusted is None:
        return ("converged; χ² not checked" if result.converged else "not converged"), "note"
    if not result.converged:
        return f"not to be trusted: the solver did not converge ({result.status})", "bad"
    advice = getattr(result, "frame_advice", None)
    if advice:
        return f"not to be trusted: {advice}", "bad"
    if not trusted:
        return "not to be trusted: the residuals disagree with the stated noise", "bad"
    if fit is not None and not fit.linear:
        return ("the calibrated robot is to be trusted, its σ is not: the cost is not quadratic at the scale "
                "of σ"), "note"
    return "to be trusted: converged, and the residuals agree with the stated noise", "ok"


def _accuracy_rows(before, after) -> str:
    rows = []
    for label, a in ((plots.before_label(before), before), ("calibrated (after)", after)):
        if a is None:
            continue
        orient = ("—" if a.orientation is None else
                  f"{1e6 * a.orientation.mean:.3g} / {1e6 * a.orientation.rms:.3g} / {1e6 * a.orientation.max:.3g}")
        rows.append(f"<tr><td>{label}</td><td>{escape_html(a.robot)}</td><td class='num'>{a.n}</td>"
                    f"<td class='num'>{1e6 * a.position.mean:.3g}</td><td class='num'>{1e6 * a.position.rms:.3g}</td>"
                    f"<td class='num'>{1e6 * a.position.max:.3g}</td><td class='num'>{orient}</td></tr>")
    return ("<table><tr><th>model</th><th>robot</th><th>held-out configurations</th><th>mean (µm)</th>"
            "<th>RMS (µm)</th><th>max (µm)</th><th>orientation mean / RMS / max (µrad)</th></tr>"
            + "".join(rows) + "</table>")


CALIBRATION_FILES = ("estimates.png", "correlation.png", "residuals.png", "accuracy.png", "error_map.png",
                     "robot_3d.png", "repeats.png", "report.html")   # what calibration_report may write


def calibration_report(out_dir, result, problem: Problem, before=None, after=None, held_out_campaign=None,
                       write_html: bool = True, truth: Robot | None = None,
                       provenance: dict | None = None, report_frame=None) -> list[Path]:
    """Write the figures of one calibration as PNG into ``out_dir`` and, if ``write_html``, ``report.html``.

    ``before``/``after``: :class:`gcal.analysis.accuracy.Accuracy` of the nominal and
    calibrated robot on held-out configurations (either may be None);
    ``held_out_campaign``: those configurations, for the error map and the
    3-D drawing (else the first calibration configuration is drawn);
    ``truth``: the true robot of a simulated campaign, drawn on the estimates;
    ``provenance``: :func:`provenance_of` the inputs (else the page says none were named);
    ``report_frame``: the base joints whose best-fit frame the estimates are shown in
    (:func:`gcal.report.frames.parse_report_frame`; None: the robot file's frame).
    Returns the paths written, the HTML last. Files are written in place;
    to replace an old report as a whole, write through
    :class:`gcal.io.files.OutputUnit` (as ``gcal calibrate --plots`` does).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs = calibration_figures(result, problem, before, after, held_out_campaign, truth, report_frame)
    written, pngs = [], {}
    for stem, fig in figs.items():
        png = png_bytes(fig)
        p = out_dir / f"{stem}.png"
        p.write_bytes(png)      # plain writes: the CLI gives a hidden temporary directory, committed whole
        written.append(p)
        pngs[stem] = png
    if not write_html:
        return written
    p = out_dir / "report.html"
    p.write_text(calibration_page(result, problem, pngs, before, after, truth, provenance, report_frame),
                 encoding="utf-8")
    written.append(p)
    return written


def _parameters_html(result, truth: Robot | None) -> str:
    """The table of parameters: nominal, estimate, deviation, σ (and the truth's deviation, if known)."""
    true_vector = None
    if truth is not None:
        true_vector = geometry_vector(truth, plots.layout_of(result.names))
    params = []
    for j, pname in enumerate(result.names):
        if pname in INSTRUMENT_FRAME_NAMES or pname in TARGET_FRAME_NAMES:
            continue            # chart coordinates about the start registration: the frames are shown as poses
        small = "µrad" if is_angle(pname, result.robot.architecture) else "µm"
        held = not result.identifiable[j]
        true_cell = ("" if true_vector is None else
                     f"<td class='num'>{1e6 * (true_vector[j] - result.nominal_vector[j]):+.2f}</td>")
        params.append(f"<tr><td>{escape_html(pname)}</td><td class='num'>{result.nominal_vector[j]:.6f}</td>"
                      f"<td class='num'>{result.estimate[j]:.6f}</td>"
                      f"<td class='num'>{1e6 * (result.estimate[j] - result.nominal_vector[j]):+.2f}</td>"
                      f"<td class='num'>{'—' if held else f'{1e6 * result.std[j]:.3g}'}</td>{true_cell}"
                      f"<td>{small}</td><td>{'held at nominal' if held else 'yes'}</td></tr>")
    param_head = ("<tr><th>parameter</th><th>nominal (m; rad)</th><th>estimate (m; rad)</th>"
                  "<th>estimate − nominal</th><th>σ</th>" + ("" if true_vector is None else "<th>truth − nominal</th>")
                  + "<th>unit of deviation and σ</th><th>identifiable</th></tr>")
    return f"<table>{param_head}{''.join(params)}</table>"


def _residuals_html(result) -> tuple[str, str]:
    """The table of residual RMS per measurement type, and the list of down-weighted measurements."""
    resid = "".join(f"<tr><td>{escape_html(plots.RESIDUAL_LABELS.get(k, k))}</td>"
                    f"<td class='num'>{plots.RESIDUAL_UNITS[k][1] * v:.3g}</td><td>{_RESIDUAL_UNITS[k]}</td></tr>"
                    for k, v in result.residual_rms.items())
    if result.downweighted:
        down = ("<table><tr><th>configuration</th><th>measurement</th><th>robust weight</th></tr>"
                + "".join(f"<tr><td class='num'>{k + 1}</td><td>{escape_html(t)}</td><td class='num'>{w:.3g}</td></tr>"
                          for k, t, w in result.downweighted) + "</table>")
    else:
        down = "<p>None (no robust kernel, or no measurement had a whitened residual above twice the kernel threshold).</p>"
    return f"<table><tr><th>measurement</th><th>RMS</th><th>unit</th></tr>{resid}</table>", down


def _pairs_html(result) -> str:
    """The table of the pairs of estimates correlated beyond ±CORRELATION_LIMIT, or a sentence saying none are."""
    pairs = correlated_pairs(result)
    pairs_html = ("<table><tr><th>parameter</th><th>parameter</th><th>correlation</th></tr>"
                  + "".join(f"<tr><td>{escape_html(a)}</td><td>{escape_html(b)}</td><td class='num'>{c:+.3f}</td></tr>"
                            for a, b, c in pairs) + "</table>" if pairs else
                  f"<p>None: no two estimates are correlated beyond ±{CORRELATION_LIMIT:g}.</p>")
    return pairs_html


def calibration_page(result, problem: Problem, pngs: dict, before=None, after=None, truth: Robot | None = None,
                     provenance: dict | None = None, report_frame=None) -> str:
    """The ``report.html`` of :func:`calibration_report`: ``pngs`` ``{file stem: PNG bytes}`` embedded in order."""
    shown = displayed(result, report_frame)
    method, name = result.method, result.nominal.name
    captions = {"estimates": "Estimate ± σ against nominal", "correlation": "Correlation of the estimates",
                "residuals": "Standardised residuals per measurement type",
                "accuracy": "Held-out accuracy before and after",
                "error_map": "Position error over the sampled workspace",
                "robot_3d": "Nominal robot and the calibration's corrections",
                "repeats": "Repeated configurations against time and temperature"}
    figures = "".join(f'<h3 id="fig-{stem}">{captions[stem]}</h3>\n{img_tag(png, captions[stem])}\n'
                      for stem, png in pngs.items())
    contents = " · ".join(f'<a href="#fig-{stem}">{captions[stem].lower()}</a>' for stem in pngs)
    prov = provenance or provenance_of({}, problem.noise)
    samples = plots.standardised_residuals(result, problem.noise)
    pairs_html = _pairs_html(result)
    resid_html, down = _residuals_html(result)
    status = "Converged" if result.converged else f"Did not converge ({result.status})"
    accuracy_html = (_accuracy_rows(before, after) if (before or after) else
                     "<p>No held-out configurations were given.</p>")
    body = f"""<h1>Calibration of {escape_html(name)} — method {escape_html(method)}</h1>
<p><b>{status}</b> after {result.iterations} iterations in {result.seconds:.2f} s ({escape_html(result.message)}).
Rank {result.rank} of {len(result.names)}; {problem.campaign.n} configurations; final cost
{result.cost:.4g} (½Σ of squared whitened residuals).</p>
{verdict_html(result, problem, after, samples)}
<p class="note">Contents: <a href="#provenance">inputs</a> · <a href="#parameters">parameters</a> ·
<a href="#correlated">correlated pairs</a> · <a href="#residuals">residuals</a> ·
<a href="#accuracy">accuracy</a> · {contents}</p>
<h2 id="provenance">Inputs and versions</h2>
{_provenance_html(prov)}{_sigmas_html(problem.campaign)}
<h2 id="parameters">Parameters</h2>
{gauge_html(result, report_frame)}
<p class="note">Nominal and estimate in m (rad for the angles: gamma, encoder offsets, axis angles, a crank's zero); deviation and σ in µm (µrad).
Non-identifiable parameters are held at their nominal values (the paper's convention). Base coordinates are shown
in {escape_html(frame_name(report_frame, result.nominal.n_legs))}.</p>
{_parameters_html(shown, truth)}
{poses_html(result)}
<h2 id="correlated">Estimates correlated beyond ±{CORRELATION_LIMIT:g}</h2>
{pairs_html}
<h2 id="residuals">Residual RMS per measurement type</h2>
{resid_html}
<h3>Down-weighted measurements</h3>
{down}
<h2 id="accuracy">Held-out accuracy</h2>
{accuracy_html}
<h2>Figures</h2>
{figures}
"""
    return html_page(f"gcal calibration report — {name}, {method}", body)
