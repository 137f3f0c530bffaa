"""The printed tables of the command line (gcal/cli/printing.py): columns stay apart whatever the values."""
import io
import re
from types import SimpleNamespace

import numpy as np
import pytest

from gcal.cli.printing import _cell, gap_text, print_calibration, print_montecarlo, print_paper_table
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.analysis.paper import PAPER_ROWS

HUGE = 102867278.41059218   # µm-sized values of the held-out table of a campaign in millimetres, ×1e6 below


@pytest.mark.parametrize("value", [0.0, 1.5, -1.5, 1e7, -1e12, 123456789.123])
def test_a_cell_always_has_a_space_before_its_value(value):
    text = _cell(value, ".1f", 10)
    assert text.startswith(" ") and float(text) == pytest.approx(round(value, 1))
    assert len(text) == max(10, len(format(value, ".1f")) + 1)


def _numbers(line):
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", line)]


def test_the_held_out_table_keeps_its_columns_apart_for_any_value():
    result = SimpleNamespace(
        method="position", nominal=SimpleNamespace(name="r"), robot=TABLE_1, message="m", iterations=1,
        seconds=0.1,
        fit=SimpleNamespace(reduced_chi2=None, advice="a"), rank=1, names=("xA2",), identifiable=(True,),
        measurement_frame=None, target_frame=None, nominal_vector=np.array([1e6]), estimate=np.array([-2e6]),
        std=np.array([3e3]), residual_rms={}, downweighted=(), noise_scale_applied=False)
    errors = SimpleNamespace(mean=HUGE, rms=2 * HUGE, max=3 * HUGE)
    before = SimpleNamespace(n=20, position=errors, orientation=None, registered=True)
    out = io.StringIO()
    print_calibration(result, before, before, out=out)
    lines = out.getvalue().splitlines()
    row = next(line for line in lines if line.startswith("  position    calibrated"))
    assert _numbers(row) == pytest.approx([HUGE * 1e6, 2 * HUGE * 1e6, 3 * HUGE * 1e6], rel=1e-12)
    parameter = next(line for line in lines if line.startswith("xA2"))
    assert _numbers(parameter)[1:] == pytest.approx([1e6, -2e6, -3e9, 3e9])


def test_the_monte_carlo_table_keeps_its_columns_apart():
    mc = SimpleNamespace(method="position", trials=2, n_configurations=3, names=("xA2",), rms_error=np.array([HUGE]),
                         predicted_std=np.array([HUGE / 7]), ratio=np.array([7.0]), nees_bounds=(1.0, 2.0),
                         nees_bounds_999=(0.5, 3.0), mean_nees=1.5, honest=True, inside_fraction=1.0)
    out = io.StringIO()
    print_montecarlo(mc, "r", Noise(), out=out)
    row = next(line for line in out.getvalue().splitlines() if line.startswith("xA2"))
    assert _numbers(row)[1:] == pytest.approx([HUGE * 1e6, HUGE / 7 * 1e6, 7.0], rel=1e-9)


@pytest.mark.parametrize("decades, text", [(None, "inf"), (float("inf"), "inf"), (8.6031, "8.6"), (10.22, ">10"),
                                           (12.17, ">10"), (12.41, ">10")])
def test_the_rank_gap_is_printed_only_to_digits_that_do_not_depend_on_the_build(decades, text):
    assert gap_text(decades) == text


def test_the_paper_table_keeps_its_columns_apart():
    row = PAPER_ROWS[1]
    ident = {"method": "position" * 6, "rank": 123456, "condition_number": 1.5e9, "rank_gap_decades": 12.3,
             "non_identifiable": ["yB2"]}
    out = io.StringIO()
    print_paper_table([row], {"rows": [ident]}, out=out)
    line = out.getvalue().splitlines()[1]
    assert line.split()[2:] == ["123456", "39", "1500000000", "2000", ">10", "yB2"]
