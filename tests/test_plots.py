"""Every calibration plot of gcal.report.plots draws something, with a title naming method and robot, and labelled axes."""
import matplotlib

matplotlib.use("Agg")

import pytest
from matplotlib.figure import Figure

from gcal.report import plots
from gcal.model.robot import TABLE_1
from tests.conftest import axes, check_labelled, labels_overlap, small_calibration


def test_estimates_mark_held_parameters_and_truth():
    result, *_, truth = small_calibration()
    ax = plots.plot_estimates(axes(size=(12, 4.5)), result, truth=truth)
    check_labelled(ax, must_name=("position", TABLE_1.name))
    assert "mm" in ax.get_ylabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("held at nominal" in t for t in legend) and any("truth" in t for t in legend)


def test_correlation_heatmap_has_names_and_colour_bar():
    result, *_ = small_calibration()
    ax = plots.plot_correlation(axes(size=(9, 8)), result)
    check_labelled(ax, must_name=("position", TABLE_1.name))
    names = [n for n, k in zip(result.names, result.identifiable) if k]
    assert [t.get_text() for t in ax.get_xticklabels()] == names
    assert [t.get_text() for t in ax.get_yticklabels()] == names
    assert len(ax.figure.axes) == 2                        # the heatmap and its colour bar
    assert not labels_overlap(ax.figure, ax.get_xticklabels())


def test_residual_histograms_mark_down_weighted_measurements():
    result, problem, *_ = small_calibration()
    assert result.downweighted, "the injected outliers should be down-weighted"
    samples = plots.residual_samples(result)
    assert set(samples) == {"q", "position"}
    assert samples["position"][2].sum() == 3 * len(result.downweighted)
    ax = plots.plot_residual_histogram(axes(), result, "position", sigma=problem.noise.position)
    check_labelled(ax, must_name=("position", TABLE_1.name))
    assert "µm" in ax.get_xlabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("down-weighted" in t for t in legend)
    ax = plots.plot_residual_histogram(axes(), result, "q")
    assert "µm" in ax.get_xlabel()
    with pytest.raises(ValueError, match="kind"):
        plots.plot_residual_histogram(axes(), result, "angle")


def test_accuracy_bars_before_and_after():
    result, _, before, after, *_ = small_calibration()
    ax = plots.plot_accuracy(axes(), before, after, result.method, TABLE_1.name)
    check_labelled(ax, must_name=("position", TABLE_1.name))
    assert "µm" in ax.get_ylabel()
    assert len(ax.patches) == 6
    assert ax.get_yscale() == "log"                       # millimetres before, micrometres after
    ax = plots.plot_accuracy(axes(), None, after, result.method, TABLE_1.name)
    assert len(ax.patches) == 3
    with pytest.raises(ValueError):
        plots.plot_accuracy(axes(), None, None, result.method, TABLE_1.name)


def test_error_maps_share_one_colour_scale():
    result, _, before, after, held_out, _ = small_calibration()
    fig = Figure(figsize=(11, 5), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    cbar = plots.plot_error_maps(axes, before.predicted_positions, before, after, result.method, TABLE_1.name)
    for ax in axes:
        check_labelled(ax, must_name=("position", TABLE_1.name))
        assert "mm" in ax.get_xlabel()
    norms = {id(ax.collections[0].norm) for ax in axes}
    assert len(norms) == 1
    assert "µm" in cbar.ax.get_ylabel()
    with pytest.raises(ValueError, match="positions"):
        plots.plot_error_maps(axes, before.predicted_positions[:3], before, after, result.method, TABLE_1.name)


