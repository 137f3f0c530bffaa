"""Reports a user opens in a browser: the paper's table reproduced, and one calibration.

Each report is one self-contained HTML file: the figures are embedded as
base64 PNG ``data:`` URIs and the page links only to its own anchors, so it
can be mailed or archived on its own. The numbers are computed first
(:func:`paper_analysis`), then drawn with :mod:`gcal.plots` on
``matplotlib.figure.Figure`` objects (no pyplot, no screen needed).
"""
import base64
import html
import io
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from gcal import __version__, plots
from gcal.graph import Problem, initial_state
from gcal.identify import geometry_jacobian
from gcal.io_util import atomic_write_text
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.paper import INCLINOMETER_GAUGE, PaperRow, expected_non_identifiable, identify_method, paper_rows
from gcal.parameters import frame_names, geometry_names, is_angle
from gcal.robot import Robot
from gcal.simulate import Workspace, simulate_campaign

DPI = 110


# --- figures and HTML pieces ---------------------------------------------------------------------

def _figure(width: float, height: float, **kw) -> Figure:
    return Figure(figsize=(width, height), layout="constrained", **kw)


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'


def _esc(x) -> str:
    return html.escape(str(x))


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.{digits}g}"


def _gap(decades):
    """The rank gap of ``Identifiability.to_json()``: ``None`` there means nothing was dropped."""
    return math.inf if decades is None else decades


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f2f2f2; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.ok { color: #1a7f37; } td.bad { color: #c62828; font-weight: bold; }
img { max-width: 100%; display: block; margin: 0.5em 0 1.5em; }
details summary { cursor: pointer; }
.note { color: #555; font-size: 0.9em; }
.verdict { border: 2px solid #888; border-radius: 6px; padding: 0.3em 1em; margin: 1em 0; background: #fafafa; }
.verdict .ok, span.ok { color: #1a7f37; } .verdict .bad, span.bad { color: #c62828; font-weight: bold; }
"""


def _page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{_esc(title)}</title>\n'
            f"<style>{_STYLE}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")


def r_diagonal_figure(ident, title: str) -> Figure:
    fig = _figure(10.5, 4.4)
    plots.plot_r_diagonal(fig.add_subplot(), ident, title)
    return fig


def condition_figure(data: dict, robot_name: str, paper: dict | None = None) -> Figure:
    fig = _figure(10.5, 5.2)
    plots.plot_condition_vs_configurations(fig.add_subplot(), data, robot_name, paper=paper)
    return fig


def std_figure(names, std_by_method: dict, robot_name: str) -> Figure:
    fig = _figure(12.5, 5.2)
    plots.plot_predicted_std(fig.add_subplot(), names, std_by_method, robot_name)
    return fig


# --- the paper's table -----------------------------------------------------------------------------

def _minimum_configurations(spec: MethodSpec, rank: int) -> int:
    """Fewest configurations with as many equations as identifiable parameters (legs exact)."""
    n = math.ceil(rank / spec.equations_per_configuration)
    if spec.method == "locked":
        n += len(spec.locked)           # each lock set spends one configuration on its shared unknown
        n = max(n, 2 * len(spec.locked))
    return n


def condition_curve(robot: Robot, spec: MethodSpec, full_rank: int, *, seed: int = 0,
                    workspace: Workspace = Workspace(), n_points: int = 6, max_multiple: float = 8.0,
                    progress=None) -> dict:
    """Condition number of the identifiable columns of W against the number of configurations.

    The sizes run geometrically from the smallest campaign that reaches
    ``full_rank`` to ``max_multiple`` × the default (four equations per
    parameter). Returns ``{"n": [...], "condition_number": [...], "rank": [...]}``.
    """
    n_lo = _minimum_configurations(spec, full_rank)
    n_hi = max(int(round(max_multiple * spec.default_configurations())), n_lo + 1)
    first = None
    for n in range(n_lo, n_lo + 10):    # a random minimal campaign may miss the rank by chance
        ident = identify_method(robot, spec, n, seed, workspace)
        if ident.rank >= full_rank:
            n_lo, first = n, ident
            break
    sizes = sorted(set(int(round(x)) for x in np.geomspace(n_lo, n_hi, max(n_points, 2))))
    out = {"n": [], "condition_number": [], "rank": []}
    for n in sizes:
        if progress:
            progress(f"condition number: {spec.describe()}, {n} configurations")
        ident = first if (first is not None and n == n_lo) else identify_method(robot, spec, n, seed, workspace)
        out["n"].append(n)
        out["condition_number"].append(ident.condition_number)
        out["rank"].append(ident.rank)
    return out


def predicted_std(robot: Robot, spec: MethodSpec, ident, *, seed: int = 0, workspace: Workspace = Workspace(),
                  noise: Noise = Noise()) -> dict:
    """Predicted 1-σ of each identifiable parameter, ``{name: σ}`` (m, rad for angles).

    The campaign of :func:`gcal.paper.identify_method` (same size and seed) is
    linearized at the nominal robot with every measurement weighted by
    ``noise``; the poses and lock set variables are eliminated
    (:func:`gcal.identify.geometry_jacobian`) and ``σ = sqrt(diag((W₁ᵀW₁)⁻¹))``
    over the identifiable columns ``W₁`` (the others held at nominal).
    """
    campaign, _, _ = simulate_campaign(robot, spec, ident.n_configurations, np.random.default_rng(seed),
                                       workspace=workspace)
    problem = Problem(robot, campaign, spec.layout(), noise)
    W = geometry_jacobian(problem, initial_state(problem))
    free = problem.layout.indices(ident.identifiable)
    R = np.linalg.qr(W[:, free], mode="r")
    Rinv = np.linalg.solve(R, np.eye(len(free)))
    std = np.sqrt(np.sum(Rinv**2, axis=1))       # diag(R⁻¹R⁻ᵀ)
    return {name: float(s) for name, s in zip(ident.identifiable, std)}


def _set_check(row: PaperRow, ident, expected) -> tuple[bool, str]:
    """Whether our non-identifiable set is the one docs/model.md states, and what was checked."""
    non = set(ident.non_identifiable)
    if expected is not None:
        return non == expected, "the set stated in docs/model.md" if expected else "none, as docs/model.md states"
    if row.spec.method == "inclinometers":
        return ident.admissible_gauge(INCLINOMETER_GAUGE), "the paper's gauge (eqs. 16-17) is admissible"
    # A single locked joint: eqs. 23-24 and one more parameter, of the base (U) or the platform (S).
    point_set, where = ("A", "base") if row.spec.locked[0].startswith("U") else ("B", "platform")
    frame = set(frame_names(row.spec.n_legs))
    extra = non - frame
    ok = frame <= non and len(extra) == 1 and next(iter(extra))[1] == point_set
    return ok, f"eqs. 23-24 and one more {where} parameter"


def paper_analysis(robot: Robot, seed: int = 0, workspace: Workspace = Workspace(), progress=None, *,
                   n_points: int = 6, max_multiple: float = 8.0, rows=None) -> dict:
    """The numbers of :func:`paper_report`, without drawing. JSON-friendly except for ``"ident"``.

    Returns ``{"robot", "workspace", "seed", "noise", "rows": [...], "condition_vs_configurations":
    {method: {"n", "condition_number", "rank"}}, "predicted_std": {method: {name: σ}}}``; each row holds
    the paper's numbers, ours (``Identifiability.to_json()``), and whether they agree.
    ``rows``: default :func:`gcal.paper.paper_rows` for the robot's legs.
    """
    rows = paper_rows(robot.n_legs) if rows is None else rows
    noise = Noise()
    result = {"robot": robot.name, "workspace": workspace.describe(), "seed": seed,
              "noise": {"q": noise.q, "position": noise.position, "orientation": noise.orientation,
                        "angle": noise.angle, "lock": noise.lock},
              "rows": [], "condition_vs_configurations": {}, "predicted_std": {}, "ident": {}}
    for row in rows:
        method = row.spec.describe()
        if progress:
            progress(f"identifiability: {method}")
        ident = identify_method(robot, row.spec, None, seed, workspace)
        expected = expected_non_identifiable(row)
        agrees_set, set_check = _set_check(row, ident, expected)
        result["rows"].append({
            "section": row.section, "title": row.title, "slug": row.slug, "method": method,
            "paper_rank": row.rank, "paper_condition": row.paper_condition,
            "paper_non_identifiable": row.non_identifiable,
            "expected_non_identifiable": None if expected is None else sorted(expected),
            "rank_agrees": ident.rank == row.rank, "set_agrees": agrees_set, "set_check": set_check,
            **ident.to_json(),
        })
        result["ident"][method] = ident
        result["condition_vs_configurations"][method] = condition_curve(
            robot, row.spec, ident.rank, seed=seed, workspace=workspace, n_points=n_points,
            max_multiple=max_multiple, progress=progress)
        if progress:
            progress(f"predicted σ: {method}")
        result["predicted_std"][method] = predicted_std(robot, row.spec, ident, seed=seed, workspace=workspace,
                                                        noise=noise)
    return result


def _grouping_html(grouping: dict) -> str:
    if not grouping:
        return "—"
    lines = []
    for name, terms in grouping.items():
        expr = _esc(name) + "".join(f" {'−' if b < 0 else '+'} {abs(b):.3g}·{_esc(n)}" for n, b in terms.items())
        lines.append(expr)
    return (f"<details><summary>{len(lines)} relation{'s' if len(lines) != 1 else ''}</summary>"
            + "<br>".join(lines) + "</details>")


def _verdict(ok, what: str = "") -> str:
    note = f'<br><span class="note">{_esc(what)}</span>' if what else ""
    return (f'<td class="ok">yes{note}</td>' if ok else f'<td class="bad">no{note}</td>')


def _cond(x: float) -> str:
    """A condition number to three significant digits, without an exponent."""
    return f"{float(f'{x:.3g}'):.0f}" if 1 <= x < 1e9 else _fmt(x)


def paper_report(path, robot: Robot, seed: int = 0, workspace: Workspace = Workspace(), progress=None, *,
                 n_points: int = 6, max_multiple: float = 8.0) -> dict:
    """Write :func:`paper_page` to ``path`` atomically; returns its dict."""
    page, data = paper_page(robot, seed, workspace, progress, n_points=n_points, max_multiple=max_multiple)
    atomic_write_text(path, page)
    return data


def paper_page(robot: Robot, seed: int = 0, workspace: Workspace = Workspace(), progress=None, *,
               n_points: int = 6, max_multiple: float = 8.0) -> tuple[str, dict]:
    """The paper's identifiability table, reproduced on ``robot``, as one self-contained HTML page.

    Every row of :data:`gcal.paper.PAPER_ROWS` is analysed with
    :func:`gcal.paper.identify_method` (four equations per parameter); the
    condition number is followed over ``n_points`` campaign sizes up to
    ``max_multiple`` × the default; the predicted σ uses the default
    :class:`gcal.noise.Noise`. ``progress``: optional ``callable(step: str)``.
    Returns ``(html, data)``: the page and :func:`paper_analysis`'s dict without the ``"ident"`` objects.
    """
    data = paper_analysis(robot, seed, workspace, progress, n_points=n_points, max_multiple=max_multiple)
    idents = data.pop("ident")
    name = robot.name
    if progress:
        progress("drawing figures")

    head = ("<tr><th rowspan=2>§</th><th rowspan=2>method</th><th colspan=3>paper</th>"
            "<th colspan=7>gcal</th><th rowspan=2>rank agrees</th><th rowspan=2>set agrees (docs/model.md)</th></tr>"
            "<tr><th>rank</th><th>non-identifiable</th><th>cond.</th>"
            "<th>configs</th><th>equations</th><th>rank</th><th>non-identifiable (QR order)</th>"
            "<th>grouping relations</th><th>cond.</th><th>rank gap (decades)</th></tr>")
    rows_html, sections = [], []
    for r in data["rows"]:
        anchor = "row-" + r["slug"].replace(".", "_")
        rows_html.append(
            f'<tr><td>{_esc(r["section"])}</td><td><a href="#{anchor}">{_esc(r["title"])}</a><br>'
            f'<code>{_esc(r["method"])}</code></td>'
            f'<td class="num">{r["paper_rank"]}</td><td>{_esc(r["paper_non_identifiable"])}</td>'
            f'<td class="num">{_cond(float(r["paper_condition"]))}</td>'
            f'<td class="num">{r["n_configurations"]}</td><td class="num">{r["n_equations"]}</td>'
            f'<td class="num">{r["rank"]}</td><td>{_esc(" ".join(r["non_identifiable"]) or "none")}</td>'
            f'<td>{_grouping_html(r["grouping"])}</td>'
            f'<td class="num">{_cond(r["condition_number"])}</td><td class="num">{_fmt(_gap(r["rank_gap_decades"]))}</td>'
            f'{_verdict(r["rank_agrees"])}{_verdict(r["set_agrees"], r["set_check"])}</tr>')
        ident = idents[r["method"]]
        png = _png(r_diagonal_figure(ident, f"|R_jj| in priority order, §{r['section']} {r['title']} "
                                            f"({r['method']}) — {name}"))
        sections.append(f'<h3 id="{anchor}">§{_esc(r["section"])} {_esc(r["title"])} (<code>{_esc(r["method"])}</code>)'
                        f"</h3>\n<p>rank {r['rank']} of {r['n_params']} from {r['n_configurations']} configurations "
                        f"({r['n_equations']} equations); non-identifiable: "
                        f"{_esc(' '.join(r['non_identifiable']) or 'none')}.</p>\n"
                        + _img(png, f"|R_jj| per parameter, {r['method']}"))

    curves = {m: (c["n"], c["condition_number"]) for m, c in data["condition_vs_configurations"].items()}
    paper_points = {r["method"]: (r["n_configurations"], float(r["paper_condition"])) for r in data["rows"]}
    cond_png = _png(condition_figure(curves, name, paper=paper_points))

    std_names = list(geometry_names(robot.n_legs)) + (["gamma"] if any("gamma" in s for s in data["predicted_std"].values()) else [])
    std_by_method = {m: np.array([s.get(n, np.nan) for n in std_names]) for m, s in data["predicted_std"].items()}
    std_png = _png(std_figure(std_names, std_by_method, name))

    nz = data["noise"]
    body = f"""<h1>Identifiable parameters of a Stewart-Gough robot: the paper's table reproduced</h1>
<p>Robot: <b>{_esc(name)}</b>. Workspace sampled: {_esc(data["workspace"])}. Seed {seed}.
Each row is a noise-free campaign of random configurations with about four equations per parameter,
analysed by QR of the observation matrix W in the paper's priority order (leg readings exact, unit
weights, as in the paper). The condition number is that of the identifiable columns of W.</p>
<p class="note">Contents: <a href="#table">table</a> · <a href="#condition">condition number against campaign
size</a> · <a href="#std">predicted standard deviations</a> · <a href="#rdiag">|R_jj| per method</a></p>
<h2 id="table">The paper's table beside ours</h2>
<table>{head}{"".join(rows_html)}</table>
<p class="note">Rank gap: log10 of the smallest kept |R_jj| over the largest dropped one (unit-norm columns);
∞ when nothing is dropped. Set agrees: the check made is written under each verdict; where docs/model.md gives only a
count or a gauge, QR in the priority order may name other, equivalent parameters.
Grouping relations: each identifiable parameter absorbs β × the listed non-identifiable ones (R₁⁻¹R₂).</p>
<h2 id="condition">Condition number against the number of configurations</h2>
<p>Open markers: the paper's condition number, placed at the campaign size of the table row.</p>
{_img(cond_png, "condition number against number of configurations")}
<h2 id="std">Predicted standard deviation per parameter</h2>
<p>From the same campaigns, every measurement weighted by the default noise (leg readings {nz["q"]:g} m,
positions {nz["position"]:g} m, orientations {nz["orientation"]:g} rad, angles {nz["angle"]:g} rad, locked joints
{nz["lock"]:g} rad); non-identifiable parameters held at nominal have no marker.</p>
{_img(std_png, "predicted standard deviation per parameter and method")}
<h2 id="rdiag">|R_jj| per method</h2>
{"".join(sections)}
"""
    return _page(f"gcal paper report — {name}", body), data


# --- one calibration -----------------------------------------------------------------------------

def _held_out_positions(before, held_out_campaign):
    """World positions of the configurations of ``before`` (measured if the campaign is given, else predicted)."""
    if held_out_campaign is not None:
        rows = np.flatnonzero(held_out_campaign.has_position & (held_out_campaign.lock_set < 0))
        if rows.size == before.n:
            return held_out_campaign.position[rows]
    return before.predicted_positions


def calibration_figures(result, problem: Problem, before=None, after=None, held_out_campaign=None,
                        truth: Robot | None = None) -> dict:
    """``{file stem: Figure}`` of one calibration (what :func:`calibration_report` writes)."""
    method, name = result.method, result.nominal.name
    figs = {}
    fig = _figure(12.5, 4.8)
    plots.plot_estimates(fig.add_subplot(), result, truth=truth)
    figs["estimates"] = fig

    n = int(result.rank)
    side = min(max(6.0, 0.2 * n + 2.5), 14.0)
    fig = _figure(side + 1.2, side)
    plots.plot_correlation(fig.add_subplot(), result)
    figs["correlation"] = fig

    samples = plots.standardised_residuals(result, problem.noise)
    kinds = [k for k, (z, _, _) in samples.items() if np.isfinite(z).any()]
    cols = min(3, len(kinds))
    rows = math.ceil(len(kinds) / cols)
    fig = _figure(4.8 * cols, 3.9 * rows)
    for i, kind in enumerate(kinds):
        plots.plot_standardised_residuals(fig.add_subplot(rows, cols, i + 1), samples, kind,
                                          f"{method}, {name}")
    figs["residuals"] = fig

    if before is not None or after is not None:
        fig = _figure(7.5, 4.6)
        plots.plot_accuracy(fig.add_subplot(), before, after, method, name)
        figs["accuracy"] = fig
    if before is not None and after is not None:
        fig = _figure(11.0, 5.0)
        axes = fig.subplots(1, 2, sharex=True, sharey=True)
        fig.get_layout_engine().set(h_pad=0.15, hspace=0.0)
        plots.plot_error_maps(axes, _held_out_positions(before, held_out_campaign), before, after, method, name)
        figs["error_map"] = fig

    q = (held_out_campaign if held_out_campaign is not None else problem.campaign).q[0]
    fig = _figure(7.5, 7.0)
    plots.plot_robot_3d(fig.add_subplot(projection="3d"), result.nominal, result.robot, q, method)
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


_NOISE_UNITS = {"q": "m (leg readings)", "position": "m (positions)", "orientation": "rad (orientations)",
                "angle": "rad (inclinometer and encoder angles)", "lock": "rad (play of a locked joint)"}


def _provenance_html(prov: dict) -> str:
    rows = "".join(f"<tr><td>{_esc(f['role'])}</td><td><code>{_esc(f['file'])}</code></td>"
                   f"<td><code>{_esc(f['sha256'] or '—')}</code></td></tr>" for f in prov["inputs"])
    noise = ", ".join(f"{_esc(k)} {v:g} {_esc(_NOISE_UNITS.get(k, ''))}" for k, v in prov["noise"].items())
    command = f"<code>{_esc(prov['command'])}</code>" if prov["command"] else "— (called from Python)"
    return (("<table><tr><th>input</th><th>file</th><th>SHA-256</th></tr>" + rows + "</table>" if rows else
             "<p>No input files were named (called from Python).</p>")
            + f"<p>Noise model (1 σ): {noise}.<br>Command: {command}.<br>gcal {_esc(prov['gcal'])}, "
              f"gtsam {_esc(prov['gtsam'])}; computed {_esc(prov['date'])}.</p>")


def correlated_pairs(result, limit: float = CORRELATION_LIMIT) -> list[tuple[str, str, float]]:
    """Pairs of estimated parameters with ``|correlation| > limit``, most correlated first."""
    names = [n for n, k in zip(result.names, result.identifiable) if k]
    C = np.asarray(result.correlation)
    i, j = np.triu_indices(len(names), k=1)
    big = np.abs(C[i, j]) > limit
    pairs = [(names[a], names[b], float(C[a, b])) for a, b in zip(i[big], j[big])]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def _verdict_html(result, problem: Problem, after, samples: dict) -> str:
    """The verdict box: status, χ² consistency, held-out RMS against the instrument's noise floor."""
    fit = getattr(result, "fit", None)            # bridge until CalibrationResult.fit lands
    status = getattr(result, "status", None)      # bridge until CalibrationResult.fit lands
    trusted = getattr(result, "trusted", None)    # bridge until CalibrationResult.fit lands
    if status is None:
        status = "converged" if result.converged else "not converged"
    items = [f"<li><b>Status</b>: {_esc(status)} after {result.iterations} iterations ({_esc(result.message)}).</li>"]
    if fit is not None:
        items.append(
            f"<li><b>χ² consistency</b>: χ² = {fit.chi2:.1f} for {fit.dof} degrees of freedom, reduced χ² "
            f"{fit.reduced_chi2:.3f}, noise scale {fit.noise_scale:.3f} (√ reduced χ²), p = {fit.p_value:.3g}: "
            + ("<span class='ok'>consistent with the stated noise</span>" if fit.consistent else
               "<span class='bad'>not consistent with the stated noise</span>")
            + ("" if fit.linear else "; the linearized σ cannot be trusted")
            + (f". {_esc(fit.advice)}" if fit.advice else "") + "</li>")
        if getattr(result, "noise_scale_applied", False):    # bridge until CalibrationResult.fit lands
            items.append(f"<li>The reported σ are multiplied by the noise scale {fit.noise_scale:.3f} "
                         "(<code>--noise-scale estimate</code>).</li>")
    else:
        items.append("<li><b>χ² consistency</b>: not computed by this version of gcal.</li>")
    spreads = ", ".join(f"{_esc(plots.RESIDUAL_LABELS.get(k, k))} {np.nanstd(z):.2f}"
                        for k, (z, _, _) in samples.items() if np.isfinite(z).any())
    items.append(f"<li><b>Standardised residuals</b> (1 expected for each type): {spreads}.</li>")
    if after is not None:
        floor = math.sqrt(3.0) * problem.noise.position
        ratio = after.position.rms / floor
        at_floor = ratio <= FLOOR_RATIO
        items.append(
            f"<li><b>Held-out accuracy</b>: position RMS {1e6 * after.position.rms:.3g} µm on {after.n} "
            f"configurations against the instrument's noise floor of {1e6 * floor:.3g} µm (√3 × the position σ "
            f"{1e6 * problem.noise.position:.3g} µm: the RMS of the measurement error alone), ratio {ratio:.2f}: "
            + (f"<span class='ok'>at the noise floor</span> (ratio ≤ {FLOOR_RATIO:g})" if at_floor else
               f"<span class='bad'>above the noise floor</span> (ratio > {FLOOR_RATIO:g}): errors the model does "
               "not describe remain, or the stated position noise is too small") + ".</li>")
    else:
        items.append("<li><b>Held-out accuracy</b>: no configurations were held out (<code>--holdout</code>).</li>")
    if trusted is None:
        head, cls = ("converged; χ² not checked" if result.converged else "not converged"), "note"
    else:
        head, cls = ("to be trusted", "ok") if trusted else ("not to be trusted", "bad")
    return (f'<div class="verdict"><p class="{cls}"><b>Verdict: {_esc(head)}</b></p><ul>{"".join(items)}</ul>'
            "</div>")


def _accuracy_rows(before, after) -> str:
    rows = []
    for label, a in (("nominal (before)", before), ("calibrated (after)", after)):
        if a is None:
            continue
        orient = ("—" if a.orientation is None else
                  f"{1e6 * a.orientation.mean:.3g} / {1e6 * a.orientation.rms:.3g} / {1e6 * a.orientation.max:.3g}")
        rows.append(f"<tr><td>{label}</td><td>{_esc(a.robot)}</td><td class='num'>{a.n}</td>"
                    f"<td class='num'>{1e6 * a.position.mean:.3g}</td><td class='num'>{1e6 * a.position.rms:.3g}</td>"
                    f"<td class='num'>{1e6 * a.position.max:.3g}</td><td class='num'>{orient}</td></tr>")
    return ("<table><tr><th>model</th><th>robot</th><th>held-out configurations</th><th>mean (µm)</th>"
            "<th>RMS (µm)</th><th>max (µm)</th><th>orientation mean / RMS / max (µrad)</th></tr>"
            + "".join(rows) + "</table>")


CALIBRATION_FILES = ("estimates.png", "correlation.png", "residuals.png", "accuracy.png", "error_map.png",
                     "robot_3d.png", "report.html")   # what calibration_report may write


def _fit_html(result) -> str:
    """Goodness of fit and linearity of one calibration, in words (one paragraph)."""
    fit = result.fit
    if fit.reduced_chi2 is None:
        return f"<p><b>Goodness of fit:</b> {_esc(fit.advice)}</p>"
    verdict = "agree" if fit.consistent else "<b>disagree</b>"
    scaled = (f" σ is scaled by the noise scale {fit.noise_scale:.3g} (--noise-scale estimate)."
              if result.noise_scale_applied else "")
    linear = ("The linearized σ can be trusted (the cost rises by about ½ at ±1σ)." if fit.linear else
              "<b>The linearized σ cannot be trusted</b>: the cost is not quadratic at the scale of σ.")
    advice = f"<br>{_esc(fit.advice)}" if fit.advice else ""
    return (f"<p><b>Goodness of fit:</b> χ² {fit.chi2:.1f} for {fit.dof} degrees of freedom (reduced "
            f"{fit.reduced_chi2:.3g}, noise scale {fit.noise_scale:.3g}, two-sided "
            f"{f'p = {fit.p_value:.2g}' if fit.p_value >= 1e-16 else 'p < 1e-16'}): the "
            f"residuals {verdict} with the stated noise.{scaled} {linear}{advice}</p>")


def calibration_report(out_dir, result, problem: Problem, before=None, after=None, held_out_campaign=None,
                       write_html: bool = True, truth: Robot | None = None,
                       provenance: dict | None = None) -> list[Path]:
    """Write the figures of one calibration as PNG into ``out_dir`` and, if ``write_html``, ``report.html``.

    ``before``/``after``: :class:`gcal.accuracy.Accuracy` of the nominal and
    calibrated robot on held-out configurations (either may be None);
    ``held_out_campaign``: those configurations, for the error map and the
    3-D drawing (else the first calibration configuration is drawn);
    ``truth``: the true robot of a simulated campaign, drawn on the estimates;
    ``provenance``: :func:`provenance_of` the inputs (else the page says none were named).
    Returns the paths written, the HTML last. Files are written in place;
    to replace an old report as a whole, write through
    :class:`gcal.io_util.OutputUnit` (as ``gcal calibrate --plots`` does).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs = calibration_figures(result, problem, before, after, held_out_campaign, truth)
    written, pngs = [], {}
    for stem, fig in figs.items():
        png = _png(fig)
        p = out_dir / f"{stem}.png"
        p.write_bytes(png)      # plain writes: the CLI gives a hidden temporary directory, committed whole
        written.append(p)
        pngs[stem] = png
    if not write_html:
        return written

    method, name = result.method, result.nominal.name
    true_vector = None
    if truth is not None:
        true_vector = truth.vector(plots.layout_of(result.names))
    params = []
    for j, pname in enumerate(result.names):
        small = "µrad" if is_angle(pname) else "µm"
        held = not result.identifiable[j]
        true_cell = ("" if true_vector is None else
                     f"<td class='num'>{1e6 * (true_vector[j] - result.nominal_vector[j]):+.2f}</td>")
        params.append(f"<tr><td>{_esc(pname)}</td><td class='num'>{result.nominal_vector[j]:.6f}</td>"
                      f"<td class='num'>{result.estimate[j]:.6f}</td>"
                      f"<td class='num'>{1e6 * (result.estimate[j] - result.nominal_vector[j]):+.2f}</td>"
                      f"<td class='num'>{'—' if held else f'{1e6 * result.std[j]:.3g}'}</td>{true_cell}"
                      f"<td>{small}</td><td>{'held at nominal' if held else 'yes'}</td></tr>")
    param_head = ("<tr><th>parameter</th><th>nominal (m; rad)</th><th>estimate (m; rad)</th>"
                  "<th>estimate − nominal</th><th>σ</th>" + ("" if true_vector is None else "<th>truth − nominal</th>")
                  + "<th>unit of deviation and σ</th><th>identifiable</th></tr>")
    resid = "".join(f"<tr><td>{_esc(plots.RESIDUAL_LABELS.get(k, k))}</td>"
                    f"<td class='num'>{1e6 * v:.3g}</td><td>{_RESIDUAL_UNITS.get(k, '')}</td></tr>"
                    for k, v in result.residual_rms.items())
    if result.downweighted:
        down = ("<table><tr><th>configuration</th><th>measurement</th><th>robust weight</th></tr>"
                + "".join(f"<tr><td class='num'>{k + 1}</td><td>{_esc(t)}</td><td class='num'>{w:.3g}</td></tr>"
                          for k, t, w in result.downweighted) + "</table>")
    else:
        down = "<p>None (no robust kernel, or no measurement had a whitened residual above twice the kernel threshold).</p>"
    captions = {"estimates": "Estimate ± σ against nominal", "correlation": "Correlation of the estimates",
                "residuals": "Standardised residuals per measurement type",
                "accuracy": "Held-out accuracy before and after",
                "error_map": "Position error over the sampled workspace",
                "robot_3d": "Nominal robot and the calibration's corrections"}
    figures = "".join(f'<h3 id="fig-{stem}">{captions[stem]}</h3>\n{_img(png, captions[stem])}\n'
                      for stem, png in pngs.items())
    contents = " · ".join(f'<a href="#fig-{stem}">{captions[stem].lower()}</a>' for stem in pngs)
    prov = provenance or provenance_of({}, problem.noise)
    samples = plots.standardised_residuals(result, problem.noise)
    pairs = correlated_pairs(result)
    pairs_html = ("<table><tr><th>parameter</th><th>parameter</th><th>correlation</th></tr>"
                  + "".join(f"<tr><td>{_esc(a)}</td><td>{_esc(b)}</td><td class='num'>{c:+.3f}</td></tr>"
                            for a, b, c in pairs) + "</table>" if pairs else
                  f"<p>None: no two estimates are correlated beyond ±{CORRELATION_LIMIT:g}.</p>")
    status = "Converged" if result.converged else f"Did not converge ({result.status})"
    accuracy_html = (_accuracy_rows(before, after) if (before or after) else
                     "<p>No held-out configurations were given.</p>")
    body = f"""<h1>Calibration of {_esc(name)} — method {_esc(method)}</h1>
<p><b>{status}</b> after {result.iterations} iterations in {result.seconds:.2f} s ({_esc(result.message)}).
Rank {result.rank} of {len(result.names)}; {problem.campaign.n} configurations; final cost
{result.cost:.4g} (½Σ of squared whitened residuals).</p>
{_verdict_html(result, problem, after, samples)}
{_fit_html(result)}
<p class="note">Contents: <a href="#provenance">inputs</a> · <a href="#parameters">parameters</a> ·
<a href="#correlated">correlated pairs</a> · <a href="#residuals">residuals</a> ·
<a href="#accuracy">accuracy</a> · {contents}</p>
<h2 id="provenance">Inputs and versions</h2>
{_provenance_html(prov)}
<h2 id="parameters">Parameters</h2>
<p class="note">Nominal and estimate in m (rad for gamma and encoder offsets); deviation and σ in µm (µrad).
Non-identifiable parameters are held at their nominal values (the paper's convention).</p>
<table>{param_head}{"".join(params)}</table>
<h2 id="correlated">Estimates correlated beyond ±{CORRELATION_LIMIT:g}</h2>
{pairs_html}
<h2 id="residuals">Residual RMS per measurement type</h2>
<table><tr><th>measurement</th><th>RMS</th><th>unit</th></tr>{resid}</table>
<h3>Down-weighted measurements</h3>
{down}
<h2 id="accuracy">Held-out accuracy</h2>
{accuracy_html}
<h2>Figures</h2>
{figures}
"""
    p = out_dir / "report.html"
    p.write_text(_page(f"gcal calibration report — {name}, {method}", body), encoding="utf-8")
    written.append(p)
    return written
