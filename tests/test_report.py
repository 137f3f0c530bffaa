"""The paper's page renders headless, embeds every figure, refers only to itself and shows the numbers it is given."""
import json

import matplotlib

matplotlib.use("Agg")

import pytest

from gcal.analysis.paper import PAPER_ROWS
from gcal.report.paper_report import paper_page, paper_report
from gcal.model.robot import TABLE_1
from tests.conftest import check_self_contained


@pytest.fixture(scope="module")
def paper(tmp_path_factory, small_paper_analysis):
    path = tmp_path_factory.mktemp("paper") / "paper.html"
    analysis, steps = small_paper_analysis
    data = paper_report(path, analysis)
    return path, data, steps, analysis


def test_paper_report_embeds_every_figure(paper):
    path, data, *_ = paper
    page = check_self_contained(path)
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
    """The page shows the analysis it is handed: a changed rank and verdict appear as given (one row, drawn)."""
    path, *_, analysis = paper
    first = analysis["rows"][0]
    method = first["method"]
    one = dict(analysis, rows=[dict(first, rank=17, rank_agrees=False)], ident={method: analysis["ident"][method]},
               condition_vs_configurations={method: analysis["condition_vs_configurations"][method]},
               predicted_std={method: analysis["predicted_std"][method]})
    text = paper_page(one)
    assert '<td class="num">17</td>' in text and '<td class="bad">no' in text and text.count("<img") == 3
    assert '<td class="num">17</td>' not in path.read_text(encoding="utf-8")


