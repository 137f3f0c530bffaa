"""Identifiability figures: |R_jj| of one method, condition number and predicted σ of every method."""
import dataclasses

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from gcal.report import plots
from gcal.analysis.design import identify_method
from gcal.io.methods import MethodSpec
from gcal.report.paper_report import r_diagonal_figure
from gcal.model.robot import TABLE_1
from tests.conftest import axes, check_labelled, labels_overlap

SPEC = MethodSpec("position")


@pytest.fixture(scope="module")
def ident():
    return identify_method(TABLE_1, SPEC)


def test_r_diagonal_marks_threshold_and_both_sets(ident):
    ax = plots.plot_r_diagonal(axes(), ident, f"position — {TABLE_1.name}")
    check_labelled(ax, must_name=("position", TABLE_1.name))
    assert ax.get_yscale() == "log"
    assert ax.get_ylabel() == "|R_jj| (unit-norm columns)"
    assert [t.get_text() for t in ax.get_xticklabels()] == list(ident.priority_order)
    assert len(ax.patches) == len(ident.priority_order)   # one bar per parameter
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("threshold" in t for t in legend)
    assert "identifiable (39)" in legend and "non-identifiable (3)" in legend


def test_r_diagonal_draws_exact_zeros_at_the_floor_and_says_so(ident):
    d = ident.r_diag.copy()
    d[-1] = 0.0
    ax = plots.plot_r_diagonal(axes(), dataclasses.replace(ident, r_diag=d), "position — zero")
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("exactly 0" in t for t in legend)
    assert ax.get_ylim()[0] <= plots.R_FLOOR


def test_r_diagonal_tick_labels_do_not_overlap(ident):
    fig = r_diagonal_figure(ident, "position — paper-table-1")
    assert not labels_overlap(fig, fig.axes[0].get_xticklabels())


def test_condition_vs_configurations_one_line_per_method():
    data = {"pose": ([7, 14, 28], [2e4, 1.6e3, 800.0]), "position": ([16, 31, 61], [9e4, 3e3, 2.4e3])}
    ax = plots.plot_condition_vs_configurations(axes(), data, TABLE_1.name, paper={"pose": (28, 350.0)})
    check_labelled(ax, must_name=(TABLE_1.name,))
    assert ax.get_xscale() == ax.get_yscale() == "log"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "pose" in legend and "position" in legend
    with pytest.raises(ValueError, match="data"):
        plots.plot_condition_vs_configurations(axes(), {}, TABLE_1.name)


def test_predicted_std_skips_missing_parameters_and_names_units():
    names = ["xA1", "yA1", "gamma"]
    ax = plots.plot_predicted_std(axes(), names, {"pose": np.array([1e-4, 2e-5, np.nan]),
                                                   "inclinometers": np.array([np.nan, 3e-5, 1e-4])}, TABLE_1.name)
    check_labelled(ax, must_name=(TABLE_1.name,))
    assert "m" in ax.get_ylabel() and "rad" in ax.get_ylabel()
    assert ax.get_yscale() == "log"
    markers = [line for line in ax.lines if line.get_label() in ("pose", "inclinometers")]
    assert sum(len(line.get_xdata()) for line in markers) == 4      # NaN: no marker
    with pytest.raises(ValueError, match="shape"):
        plots.plot_predicted_std(axes(), names, {"pose": np.ones(2)}, TABLE_1.name)
