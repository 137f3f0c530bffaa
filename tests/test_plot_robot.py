"""The 3-D drawing of a robot and a calibration's magnified corrections."""
import matplotlib

matplotlib.use("Agg")

import numpy as np

from gcal.report import plots
from gcal.report.robot_plots import _magnification
from gcal.model.robot import TABLE_1
from tests.conftest import axes, check_labelled, small_calibration


def test_robot_3d_names_the_magnification():
    result, problem, *_ = small_calibration()
    ax = plots.plot_robot_3d(axes(projection="3d", size=(7, 7)), result.nominal, result.robot,
                             problem.campaign.q[0], result.method)
    check_labelled(ax, must_name=("position", TABLE_1.name, "×"))
    assert ax.get_zlabel() == "z (m)"
    d = plots.robot_drawing(result.nominal, result.robot, problem.campaign.q[0], magnify=50)
    assert d["magnify"] == 50
    A0, P0 = d["nominal"]
    A1, _ = d["calibrated"]
    np.testing.assert_allclose(A1 - A0, 50 * (result.robot.base - result.nominal.base), atol=1e-12)
    assert P0.shape == (6, 3)


def test_robot_figure_has_three_legend_entries_and_no_overlapping_labels():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    result, problem, *_ = small_calibration()
    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    ax = plots.plot_robot_3d(fig.add_subplot(projection="3d"), result.nominal, result.robot,
                             problem.campaign.q[0], result.method)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    magnify = plots.robot_drawing(result.nominal, result.robot, problem.campaign.q[0])["magnify"]
    assert len(legend) == 3 and all(f"×{magnify:g}" in t for t in legend[1:])
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    boxes = [t.get_window_extent(canvas.get_renderer()) for t in ax.texts]
    assert len(boxes) == 12
    overlaps = [(a.get_text(), b.get_text()) for i, (a, ba) in enumerate(zip(ax.texts, boxes))
                for b, bb in zip(ax.texts[i + 1:], boxes[i + 1:]) if ba.overlaps(bb)]
    assert not overlaps, overlaps


def test_the_magnification_is_round_and_makes_the_corrections_visible():
    for displacement, size in ((1e-4, 1.0), (3e-3, 0.8), (2e-6, 1.2)):
        m = _magnification(displacement, size)
        assert m * displacement <= 0.2 * size < 10 * m * displacement
        assert f"{m:.0e}"[0] in "125"
    assert _magnification(0.0, 1.0) == 1.0
