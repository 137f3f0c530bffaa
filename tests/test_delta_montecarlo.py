"""The full model of a linear delta is honest about its σ: mean NEES over 200 simulated calibrations inside
the exact 99.9 % interval of the mean of χ²(b)/b (b the identifiable parameters), for the position method."""
from pathlib import Path

import pytest

from gcal.arguments import method_spec
from gcal.io.robot_file import load_robot_file
from gcal.planning.monte_carlo import montecarlo

ROBOT = Path(__file__).resolve().parent.parent / "robots" / "delta_printer.toml"


@pytest.mark.slow
def test_mean_nees_of_the_full_delta_model_from_positions_over_200_trials():
    robot = load_robot_file(ROBOT)
    # A printer's joints within 0.1 mm of its file (the default 1 mm leaves the weak rod-shift directions, held at
    # nominal, visible enough to bias the fit: mean NEES 42.6 outside [30.2, 33.9], docs/model.md).
    mc = montecarlo(robot, method_spec("position", robot.n_legs, robot.architecture), 200, seed=1,
                    length_error=1e-4, angle_error=1e-4)
    assert len(mc.names) == 32
    lo, hi = mc.nees_bounds_999
    assert lo <= mc.mean_nees <= hi, (mc.mean_nees, lo, hi)
