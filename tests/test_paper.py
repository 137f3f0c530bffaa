"""The paper's table (§4): its rows, the sets docs/model.md states, and the analysis that checks them."""
import json

from gcal.analysis.paper import INCLINOMETER_GAUGE, PAPER_ROWS, _set_check, expected_non_identifiable
from gcal.model.parameters import FRAME_NAMES


def test_the_rows_are_the_papers_table():
    assert [(r.section, r.rank) for r in PAPER_ROWS] == [("4.1", 42), ("4.2", 39), ("4.3", 36), ("4.4.1", 29),
                                                        ("4.4.2", 29), ("4.4.3", 30), ("4.5", 30), ("4.5", 30)]
    assert len({r.slug for r in PAPER_ROWS}) == len(PAPER_ROWS)
    assert all(" " not in r.slug and "," not in r.slug for r in PAPER_ROWS)   # usable as an HTML anchor


def test_expected_sets_are_stated_exactly_where_docs_model_gives_them():
    expected = {r.spec.describe(): expected_non_identifiable(r) for r in PAPER_ROWS}
    assert expected["pose"] == set() and expected["position"] == {"yB2", "zB2", "zB6"}
    assert expected["inclinometers"] is None and expected["locked U1"] is None and expected["locked S4"] is None
    assert expected["locked U1,S4"] == set(FRAME_NAMES) == expected["encoders 1.1"]


def test_the_analysis_agrees_with_the_paper_on_every_row(small_paper_analysis):
    data, steps = small_paper_analysis
    json.dumps({k: v for k, v in data.items() if k != "ident"})        # the CLI's --json
    assert [r["method"] for r in data["rows"]] == [row.spec.describe() for row in PAPER_ROWS]
    for row, r in zip(PAPER_ROWS, data["rows"]):
        assert r["rank"] == r["paper_rank"] == row.rank and r["rank_agrees"] and r["set_agrees"], r["method"]
        assert r["n_params"] - r["rank"] == len(r["non_identifiable"])
    assert steps[0] == "identifiability: pose" and steps[-1].startswith("predicted σ:")


def test_a_wrong_set_is_not_taken_for_the_papers(small_paper_analysis):
    idents = small_paper_analysis[0]["ident"]
    by_method = {row.spec.describe(): (row, idents[row.spec.describe()]) for row in PAPER_ROWS}
    row, ident = by_method["inclinometers"]
    assert _set_check(row, ident, None)[0] and ident.admissible_gauge(INCLINOMETER_GAUGE)
    assert not _set_check(row, ident, {"xA1"})[0]
    row, ident = by_method["locked U1"]
    ok, what = _set_check(row, ident, None)
    assert ok and "base parameter" in what
    row, ident = by_method["position"]
    assert not _set_check(row, ident, {"yB2", "zB2"})[0]
