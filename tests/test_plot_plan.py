"""Figures of a plan: σ against the campaign size (plan and random), and the planned poses in visiting order.

That ``write_plots`` writes both files is checked through ``gcal plan --plots`` (tests/test_plan.py).
"""
import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from gcal.planning.plan import make_plan
from gcal.report.plan_plots import draw_planned_poses, draw_sigma_curves, write_plots
from gcal.model.robot import TABLE_1
from tests.conftest import PLAN_SPECS, axes, check_labelled


@pytest.fixture(scope="module")
def plan():
    return make_plan(TABLE_1, PLAN_SPECS["position"], 20, pool_size=300, criterion="d", seed=2)


def test_sigma_curves_draw_plan_and_random_in_micrometres(plan):
    curves = {"n": np.array([10, 20, 40]), "plan": np.array([4e-4, 2e-4, 1e-4]),
              "random_median": np.array([9e-4, 6e-4, 3e-4]), "random_low": np.array([5e-4, 4e-4, 2e-4]),
              "random_high": np.array([2e-3, 9e-4, 5e-4])}
    ax = draw_sigma_curves(axes(), curves, plan)
    check_labelled(ax, must_name=("position", TABLE_1.name))
    assert ax.get_yscale() == "log" and "µm" in ax.get_ylabel()
    planned = next(line for line in ax.lines if line.get_label().startswith("plan"))
    np.testing.assert_allclose(planned.get_ydata(), curves["plan"] * 1e6)
    if plan.equivalent_random is not None:
        assert f"≈ {plan.equivalent_random} random" in ax.texts[0].get_text()


def test_planned_poses_are_coloured_in_visiting_order(plan):
    ax = axes(projection="3d")
    points = draw_planned_poses(ax, plan, plan.curves["pool_t"])
    assert np.array_equal(points.get_array(), np.arange(1, len(plan.rows) + 1))
    assert "20 planned configurations" in ax.get_title() and ax.get_zlabel() == "z (m, base frame)"
    bar = points.colorbar                      # the colour bar explains the colours, and is labelled
    assert bar is not None and bar.ax.get_ylabel() == "visiting order (1 = measured first)"
    assert bar.vmin == 1 and bar.vmax == len(plan.rows)
