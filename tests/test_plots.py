"""Every plot of gcal.plots draws something, with a title naming method and robot, and labelled axes."""
import dataclasses
from functools import lru_cache

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from gcal import plots
from gcal.accuracy import accuracy, holdout_split
from gcal.calibrate import Robust, calibrate
from gcal.graph import Problem
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.paper import identify_method
from gcal.report import r_diagonal_figure
from gcal.robot import TABLE_1
from gcal.simulate import perturb_robot, simulate_campaign

SPEC = MethodSpec("position")


@lru_cache(maxsize=1)
def small_calibration():
    """A position campaign of 75 configurations with three gross position errors, calibrated robustly.

    Returns ``(result, problem, before, after, held_out, truth)``.
    """
    rng = np.random.default_rng(0)
    ident = identify_method(TABLE_1, SPEC)
    truth = perturb_robot(TABLE_1, SPEC.layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, SPEC, 75, rng, noise=Noise())
    train, test = holdout_split(campaign.n, 0.2, rng)
    position = campaign.position.copy()
    position[train[[2, 20, 40]]] += [[2e-4, 0, 0], [0, -3e-4, 0], [0, 0, 2.5e-4]]   # outliers, 20-30 σ
    campaign = dataclasses.replace(campaign, position=position)
    held_out = campaign.subset(test)
    problem = Problem(TABLE_1, campaign.subset(train), SPEC.layout(), Noise())
    result = calibrate(problem, method=SPEC.describe(), robust=Robust())
    return result, problem, accuracy(TABLE_1, held_out), accuracy(result.robot, held_out), held_out, truth


def _axes(projection=None, size=(8, 4)):
    fig = Figure(figsize=size, layout="constrained")
    return fig.add_subplot(projection=projection)


def _check_labelled(ax, *, must_name=()):
    assert ax.get_title(), "title missing"
    assert ax.get_xlabel() and ax.get_ylabel(), "axis label missing"
    for word in must_name:
        assert word in ax.get_title(), f"title {ax.get_title()!r} does not name {word!r}"
    assert ax.lines or ax.patches or ax.collections or ax.images, "nothing drawn"


def _labels_overlap(fig, labels) -> bool:
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in labels if t.get_text()]
    return any(a.overlaps(b) for a, b in zip(boxes, boxes[1:]))


@pytest.fixture(scope="module")
def ident():
    return identify_method(TABLE_1, SPEC)


def test_r_diagonal_marks_threshold_and_both_sets(ident):
    ax = plots.plot_r_diagonal(_axes(), ident, f"position — {TABLE_1.name}")
    _check_labelled(ax, must_name=("position", TABLE_1.name))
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
    ax = plots.plot_r_diagonal(_axes(), dataclasses.replace(ident, r_diag=d), "position — zero")
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("exactly 0" in t for t in legend)
    assert ax.get_ylim()[0] <= plots.R_FLOOR


def test_r_diagonal_tick_labels_do_not_overlap(ident):
    fig = r_diagonal_figure(ident, "position — paper-table-1")
    assert not _labels_overlap(fig, fig.axes[0].get_xticklabels())


def test_condition_vs_configurations_one_line_per_method():
    data = {"pose": ([7, 14, 28], [2e4, 1.6e3, 800.0]), "position": ([16, 31, 61], [9e4, 3e3, 2.4e3])}
    ax = plots.plot_condition_vs_configurations(_axes(), data, TABLE_1.name, paper={"pose": (28, 350.0)})
    _check_labelled(ax, must_name=(TABLE_1.name,))
    assert ax.get_xscale() == ax.get_yscale() == "log"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "pose" in legend and "position" in legend
    with pytest.raises(ValueError, match="data"):
        plots.plot_condition_vs_configurations(_axes(), {}, TABLE_1.name)


def test_predicted_std_skips_missing_parameters_and_names_units():
    names = ["xA1", "yA1", "gamma"]
    ax = plots.plot_predicted_std(_axes(), names, {"pose": np.array([1e-4, 2e-5, np.nan]),
                                                   "inclinometers": np.array([np.nan, 3e-5, 1e-4])}, TABLE_1.name)
    _check_labelled(ax, must_name=(TABLE_1.name,))
    assert "m" in ax.get_ylabel() and "rad" in ax.get_ylabel()
    assert ax.get_yscale() == "log"
    markers = [line for line in ax.lines if line.get_label() in ("pose", "inclinometers")]
    assert sum(len(line.get_xdata()) for line in markers) == 4      # NaN: no marker
    with pytest.raises(ValueError, match="shape"):
        plots.plot_predicted_std(_axes(), names, {"pose": np.ones(2)}, TABLE_1.name)


def test_estimates_mark_held_parameters_and_truth():
    result, *_, truth = small_calibration()
    ax = plots.plot_estimates(_axes(size=(12, 4.5)), result, truth=truth)
    _check_labelled(ax, must_name=("position", TABLE_1.name))
    assert "mm" in ax.get_ylabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("held at nominal" in t for t in legend) and any("truth" in t for t in legend)


def test_correlation_heatmap_has_names_and_colour_bar():
    result, *_ = small_calibration()
    ax = plots.plot_correlation(_axes(size=(9, 8)), result)
    _check_labelled(ax, must_name=("position", TABLE_1.name))
    names = [n for n, k in zip(result.names, result.identifiable) if k]
    assert [t.get_text() for t in ax.get_xticklabels()] == names
    assert [t.get_text() for t in ax.get_yticklabels()] == names
    assert len(ax.figure.axes) == 2                        # the heatmap and its colour bar
    assert not _labels_overlap(ax.figure, ax.get_xticklabels())


def test_residual_histograms_mark_down_weighted_measurements():
    result, problem, *_ = small_calibration()
    assert result.downweighted, "the injected outliers should be down-weighted"
    samples = plots.residual_samples(result)
    assert set(samples) == {"q", "position"}
    assert samples["position"][2].sum() == 3 * len(result.downweighted)
    ax = plots.plot_residual_histogram(_axes(), result, "position", sigma=problem.noise.position)
    _check_labelled(ax, must_name=("position", TABLE_1.name))
    assert "µm" in ax.get_xlabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("down-weighted" in t for t in legend)
    ax = plots.plot_residual_histogram(_axes(), result, "q")
    assert "µm" in ax.get_xlabel()
    with pytest.raises(ValueError, match="kind"):
        plots.plot_residual_histogram(_axes(), result, "angle")


def test_accuracy_bars_before_and_after():
    result, _, before, after, *_ = small_calibration()
    ax = plots.plot_accuracy(_axes(), before, after, result.method, TABLE_1.name)
    _check_labelled(ax, must_name=("position", TABLE_1.name))
    assert "µm" in ax.get_ylabel()
    assert len(ax.patches) == 6
    assert ax.get_yscale() == "log"                       # millimetres before, micrometres after
    ax = plots.plot_accuracy(_axes(), None, after, result.method, TABLE_1.name)
    assert len(ax.patches) == 3
    with pytest.raises(ValueError):
        plots.plot_accuracy(_axes(), None, None, result.method, TABLE_1.name)


def test_error_maps_share_one_colour_scale():
    result, _, before, after, held_out, _ = small_calibration()
    fig = Figure(figsize=(11, 5), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    cbar = plots.plot_error_maps(axes, before.predicted_positions, before, after, result.method, TABLE_1.name)
    for ax in axes:
        _check_labelled(ax, must_name=("position", TABLE_1.name))
        assert "mm" in ax.get_xlabel()
    norms = {id(ax.collections[0].norm) for ax in axes}
    assert len(norms) == 1
    assert "µm" in cbar.ax.get_ylabel()
    with pytest.raises(ValueError, match="positions"):
        plots.plot_error_maps(axes, before.predicted_positions[:3], before, after, result.method, TABLE_1.name)


def test_robot_3d_names_the_magnification():
    result, problem, *_ = small_calibration()
    ax = plots.plot_robot_3d(_axes(projection="3d", size=(7, 7)), result.nominal, result.robot,
                             problem.campaign.q[0], result.method)
    _check_labelled(ax, must_name=("position", TABLE_1.name, "×"))
    assert ax.get_zlabel() == "z (m)"
    d = plots.robot_drawing(result.nominal, result.robot, problem.campaign.q[0], magnify=50)
    assert d["magnify"] == 50
    A0, P0 = d["nominal"]
    A1, _ = d["calibrated"]
    np.testing.assert_allclose(A1 - A0, 50 * (result.robot.base - result.nominal.base), atol=1e-12)
    assert P0.shape == (6, 3)
