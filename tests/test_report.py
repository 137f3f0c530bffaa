"""The reports render headless, write every image, and refer only to what they embed."""
import json
from html.parser import HTMLParser

import matplotlib

matplotlib.use("Agg")

import pytest

from gcal.paper import PAPER_ROWS, paper_analysis
from gcal.report import calibration_report, paper_page, paper_report
from gcal.robot import TABLE_1
from tests.test_plots import small_calibration

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _Refs(HTMLParser):
    """Every src/href value, every id and every <img> of a page."""

    def __init__(self):
        super().__init__()
        self.refs, self.ids, self.images = [], set(), 0

    def handle_starttag(self, tag, attrs):
        for key, value in attrs:
            if key in ("src", "href"):
                self.refs.append(value or "")
            if key == "id":
                self.ids.add(value)
        self.images += tag == "img"


def _check_self_contained(path) -> _Refs:
    text = path.read_text(encoding="utf-8")
    page = _Refs()
    page.feed(text)
    for ref in page.refs:
        if ref.startswith("#"):
            assert ref[1:] in page.ids, f"in-page link {ref} has no target"
        else:
            assert ref.startswith("data:image/png;base64,"), f"external reference {ref[:60]!r}"
    assert "url(" not in text and "@import" not in text
    return page


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    path = tmp_path_factory.mktemp("paper") / "paper.html"
    steps = []
    analysis = paper_analysis(TABLE_1, seed=0, progress=steps.append, n_points=3, max_multiple=2.0)
    data = paper_report(path, analysis)
    return path, data, steps, analysis


def test_paper_report_embeds_every_figure(paper):
    path, data, *_ = paper
    page = _check_self_contained(path)
    assert page.images == len(PAPER_ROWS) + 2      # one |R_jj| per row, condition vs n, σ
    text = path.read_text(encoding="utf-8")
    assert TABLE_1.name in text and "leg Jacobian condition" in text   # robot and workspace named


def test_paper_report_returns_what_it_computed(paper):
    _, data, steps, _ = paper
    json.dumps(data)                                # ready for the CLI's --json
    assert [r["rank"] for r in data["rows"]] == [row.rank for row in PAPER_ROWS]
    assert all(r["rank_agrees"] and r["set_agrees"] for r in data["rows"])
    methods = [row.spec.describe() for row in PAPER_ROWS]
    assert list(data["condition_vs_configurations"]) == methods
    for m, curve in data["condition_vs_configurations"].items():
        assert len(curve["n"]) == len(curve["condition_number"]) >= 2
        assert curve["n"] == sorted(curve["n"])
    position = data["predicted_std"]["position"]
    assert len(position) == 39 and "yB2" not in position
    assert all(0 < s < 1e-2 for s in position.values())     # metres, with 10 µm position noise
    assert "gamma" in data["predicted_std"]["inclinometers"]
    assert any(s.startswith("identifiability") for s in steps) and steps[-1] == f"predicted σ: {methods[-1]}"


def test_paper_page_draws_the_numbers_it_is_given_and_computes_none(paper):
    """The page shows the analysis it is handed: a changed rank and verdict appear as given."""
    *_, analysis = paper
    changed = dict(analysis, rows=[dict(analysis["rows"][0], rank=17, rank_agrees=False)] + analysis["rows"][1:])
    text = paper_page(changed)
    assert '<td class="num">17</td>' in text and '<td class="bad">no' in text
    assert '<td class="num">17</td>' not in paper_page(analysis)


def test_calibration_report_writes_every_figure(tmp_path):
    result, problem, before, after, held_out, truth = small_calibration()
    paths = calibration_report(tmp_path / "out", result, problem, before, after, held_out, truth=truth)
    names = [p.name for p in paths]
    assert names == ["estimates.png", "correlation.png", "residuals.png", "accuracy.png", "error_map.png",
                     "robot_3d.png", "report.html"]
    for p in paths[:-1]:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000, f"{p.name} looks empty ({len(data)} bytes)"
    page = _check_self_contained(paths[-1])
    assert page.images == len(paths) - 1
    text = paths[-1].read_text(encoding="utf-8")
    for must in ("held at nominal", "Down-weighted", "RMS (µm)", result.message, "yB2"):
        assert must in text


def test_calibration_report_without_accuracy_or_html(tmp_path):
    result, problem, *_ = small_calibration()
    paths = calibration_report(tmp_path, result, problem, write_html=False)
    assert [p.name for p in paths] == ["estimates.png", "correlation.png", "residuals.png", "robot_3d.png"]
    assert not (tmp_path / "report.html").exists()
