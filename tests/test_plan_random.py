"""Random campaigns from the same pool: the equivalent random size and the σ curves against the size."""
import numpy as np
import pytest

from gcal.planning import plan as P
from gcal.planning.random_campaigns import sigma_curves
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot
from tests.conftest import PLAN_SPECS as SPECS, ROOT

SECOND = load_robot(ROOT / "robots" / "second_hexapod.toml")


@pytest.mark.parametrize("robot", [TABLE_1, SECOND], ids=["table-1", "second"])
def test_equivalent_random_size_is_the_smallest_random_campaign_as_good(robot):
    plan = P.make_plan(robot, SPECS["encoders"], 42, pool_size=1500, criterion="d", seed=1)
    info = plan.curves["info"]
    randoms = P.RandomCampaigns(info, np.random.default_rng([1, 1]))
    n, target = plan.equivalent_random, plan.indices["max-std"]
    assert randoms.median(n) <= target < randoms.median(n - 1)
    assert n >= 3 * 42                              # the benchmark's target for d on encoders


def test_sigma_curves_put_the_plan_below_the_median_random_campaign_of_each_size():
    plan = P.make_plan(TABLE_1, SPECS["position"], 20, pool_size=300, criterion="d", seed=2, compare=False)
    curves = sigma_curves(plan, sizes=[20, 30, 40])
    assert list(curves["n"]) == [20, 30, 40]
    assert np.all(curves["random_low"] <= curves["random_median"])
    assert np.all(curves["random_median"] <= curves["random_high"])
    assert np.all(np.diff(curves["random_median"]) <= 0)          # a random draw only grows by prefixes
    assert np.all(curves["plan"] <= curves["random_median"])
