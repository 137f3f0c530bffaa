"""Reports a user opens in a browser: the paper's table reproduced, and one calibration.

Each report is one self-contained HTML file: the figures are embedded as
base64 PNG ``data:`` URIs and the page links only to its own anchors, so it
can be mailed or archived on its own. A report draws and writes what it is
given: the paper's numbers come from :func:`gcal.analysis.paper.paper_analysis`, a
calibration's from :func:`gcal.estimation.calibration.calibrate`; the figures are drawn
with :mod:`gcal.report.plots`. This module holds the paper's page; one
calibration's report is in :mod:`gcal.report.calibration_report` (its names are
importable from here too).
"""
import math

import numpy as np
from matplotlib.figure import Figure

from gcal.report import plots
from gcal.io.files import atomic_write_text
from gcal.model.parameters import geometry_names
from gcal.report.style import plain
from gcal.report.calibration_report import (CALIBRATION_FILES, CORRELATION_LIMIT, FLOOR_RATIO,  # noqa: F401 (re-exported)
                                     verdict_html, calibration_figures, calibration_report, correlated_pairs,
                                     provenance_of, sha256_of)
from gcal.report.html import DPI, escape_html, new_figure, number_text, img_tag, html_page, png_bytes  # noqa: F401 (DPI re-exported)


def _gap(decades):
    """The rank gap of ``Identifiability.to_json()``: ``None`` there means nothing was dropped."""
    return math.inf if decades is None else decades


def r_diagonal_figure(ident, title: str) -> Figure:
    fig = new_figure(10.5, 4.4)
    plots.plot_r_diagonal(fig.add_subplot(), ident, title)
    return fig


def condition_figure(data: dict, robot_name: str, paper: dict | None = None) -> Figure:
    fig = new_figure(10.5, 5.2)
    plots.plot_condition_vs_configurations(fig.add_subplot(), data, robot_name, paper=paper)
    return fig


def std_figure(names, std_by_method: dict, robot_name: str) -> Figure:
    fig = new_figure(12.5, 5.2)
    plots.plot_predicted_std(fig.add_subplot(), names, std_by_method, robot_name)
    return fig


# --- the paper's table -----------------------------------------------------------------------------

def _grouping_html(grouping: dict) -> str:
    if not grouping:
        return "—"
    lines = []
    for name, terms in grouping.items():
        expr = escape_html(name) + "".join(f" {'−' if b < 0 else '+'} {abs(b):.3g}·{escape_html(n)}" for n, b in terms.items())
        lines.append(expr)
    return (f"<details><summary>{len(lines)} relation{'s' if len(lines) != 1 else ''}</summary>"
            + "<br>".join(lines) + "</details>")


def _verdict(ok, what: str = "") -> str:
    note = f'<br><span class="note">{escape_html(what)}</span>' if what else ""
    return (f'<td class="ok">yes{note}</td>' if ok else f'<td class="bad">no{note}</td>')


def _cond(x: float) -> str:
    """A condition number to three significant digits, without an exponent."""
    return f"{float(f'{x:.3g}'):.0f}" if 1 <= x < 1e9 else number_text(x)


def paper_report(path, data: dict) -> dict:
    """Write :func:`paper_page` of ``data`` (:func:`gcal.analysis.paper.paper_analysis`) to ``path`` atomically;
    returns ``data`` without its ``"ident"`` objects (JSON-friendly)."""
    atomic_write_text(path, paper_page(data))
    return {k: v for k, v in data.items() if k != "ident"}


def _table_html(data: dict, name: str) -> tuple[str, list[str]]:
    """The paper's table beside ours (``<table>``), and one section with the |R_jj| figure per row."""
    idents = data["ident"]
    head = ("<tr><th rowspan=2>§</th><th rowspan=2>method</th><th colspan=3>paper</th>"
            "<th colspan=7>gcal</th><th rowspan=2>rank agrees</th><th rowspan=2>set agrees (docs/model.md)</th></tr>"
            "<tr><th>rank</th><th>non-identifiable</th><th>cond.</th>"
            "<th>configs</th><th>equations</th><th>rank</th><th>non-identifiable (QR order)</th>"
            "<th>grouping relations</th><th>cond.</th><th>rank gap (decades)</th></tr>")
    rows_html, sections = [], []
    for r in data["rows"]:
        anchor = "row-" + r["slug"].replace(".", "_")
        rows_html.append(
            f'<tr><td>{escape_html(r["section"])}</td><td><a href="#{anchor}">{escape_html(r["title"])}</a><br>'
            f'<code>{escape_html(r["method"])}</code></td>'
            f'<td class="num">{r["paper_rank"]}</td><td>{escape_html(r["paper_non_identifiable"])}</td>'
            f'<td class="num">{_cond(float(r["paper_condition"]))}</td>'
            f'<td class="num">{r["n_configurations"]}</td><td class="num">{r["n_equations"]}</td>'
            f'<td class="num">{r["rank"]}</td><td>{escape_html(" ".join(r["non_identifiable"]) or "none")}</td>'
            f'<td>{_grouping_html(r["grouping"])}</td>'
            f'<td class="num">{_cond(r["condition_number"])}</td><td class="num">{number_text(_gap(r["rank_gap_decades"]))}</td>'
            f'{_verdict(r["rank_agrees"])}{_verdict(r["set_agrees"], r["set_check"])}</tr>')
        ident = idents[r["method"]]
        png = png_bytes(r_diagonal_figure(ident, f"|R_jj| in priority order, §{r['section']} {r['title']} "
                                            f"({r['method']}) — {plain(name)}"))
        sections.append(f'<h3 id="{anchor}">§{escape_html(r["section"])} {escape_html(r["title"])} (<code>{escape_html(r["method"])}</code>)'
                        f"</h3>\n<p>rank {r['rank']} of {r['n_params']} from {r['n_configurations']} configurations "
                        f"({r['n_equations']} equations); non-identifiable: "
                        f"{escape_html(' '.join(r['non_identifiable']) or 'none')}.</p>\n"
                        + img_tag(png, f"|R_jj| per parameter, {r['method']}"))
    return f"<table>{head}{''.join(rows_html)}</table>", sections


def paper_page(data: dict) -> str:
    """The paper's identifiability table, reproduced on a robot, as one self-contained HTML page.

    ``data``: :func:`gcal.analysis.paper.paper_analysis` (with its ``"ident"`` objects,
    drawn as |R_jj| figures); nothing is computed here but the figures.
    """
    name = data["robot"]
    table, sections = _table_html(data, name)
    curves = {m: (c["n"], c["condition_number"]) for m, c in data["condition_vs_configurations"].items()}
    paper_points = {r["method"]: (r["n_configurations"], float(r["paper_condition"])) for r in data["rows"]}
    cond_png = png_bytes(condition_figure(curves, name, paper=paper_points))

    n_legs = data.get("n_legs", 6)
    std_names = list(geometry_names(n_legs)) + (["gamma"] if any("gamma" in s for s in data["predicted_std"].values()) else [])
    std_by_method = {m: np.array([s.get(n, np.nan) for n in std_names]) for m, s in data["predicted_std"].items()}
    std_png = png_bytes(std_figure(std_names, std_by_method, name))

    nz = data["noise"]
    body = f"""<h1>Identifiable parameters of a Stewart-Gough robot: the paper's table reproduced</h1>
<p>Robot: <b>{escape_html(name)}</b>. Workspace sampled: {escape_html(data["workspace"])}. Seed {data["seed"]}.
Each row is a noise-free campaign of random configurations with about four equations per parameter,
analysed by QR of the observation matrix W in the paper's priority order (leg readings exact, unit
weights, as in the paper). The condition number is that of the identifiable columns of W.</p>
<p class="note">Contents: <a href="#table">table</a> · <a href="#condition">condition number against campaign
size</a> · <a href="#std">predicted standard deviations</a> · <a href="#rdiag">|R_jj| per method</a></p>
<h2 id="table">The paper's table beside ours</h2>
{table}
<p class="note">Rank gap: log10 of the smallest kept |R_jj| over the largest dropped one (unit-norm columns);
∞ when nothing is dropped. Set agrees: the check made is written under each verdict; where docs/model.md gives only a
count or a gauge, QR in the priority order may name other, equivalent parameters.
Grouping relations: each identifiable parameter absorbs β × the listed non-identifiable ones (R₁⁻¹R₂).</p>
<h2 id="condition">Condition number against the number of configurations</h2>
<p>Open markers: the paper's condition number, placed at the campaign size of the table row.</p>
{img_tag(cond_png, "condition number against number of configurations")}
<h2 id="std">Predicted standard deviation per parameter</h2>
<p>From the same campaigns, every measurement weighted by the default noise (leg readings {nz["q"]:g} m,
positions {nz["position"]:g} m, orientations {nz["orientation"]:g} rad, angles {nz["angle"]:g} rad, locked joints
{nz["lock"]:g} rad); non-identifiable parameters held at nominal have no marker.</p>
{img_tag(std_png, "predicted standard deviation per parameter and method")}
<h2 id="rdiag">|R_jj| per method</h2>
{"".join(sections)}
"""
    return html_page(f"gcal paper report — {name}", body)
