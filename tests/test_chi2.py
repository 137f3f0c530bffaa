"""The χ² law of gcal.estimation.chi2: the same numbers as scipy.stats.chi2, and a start-up without scipy.stats."""
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy import special, stats

from gcal.estimation import chi2

ROOT = Path(__file__).resolve().parents[1]
DOFS = [0.5, 1, 2, 3, 5, 7.5, 10, 30, 100, 1000, 6000]


def _close(a, b):
    return a == b or abs(a - b) <= 1e-12 * max(1.0, abs(b))     # a == b: both infinite (quantile of 1)


def test_cdf_sf_and_quantile_equal_scipy_stats_on_a_grid():
    for k in DOFS:
        xs = stats.chi2.ppf(np.linspace(0.001, 0.999, 41), k).tolist() + [0.0, 1e-8, k / 10, k, 10 * k + 50]
        for x in xs:
            assert _close(chi2.cdf(x, k), stats.chi2.cdf(x, k)), (x, k)
            assert _close(chi2.sf(x, k), stats.chi2.sf(x, k)), (x, k)
        for p in (0.0, 1e-9, 0.0005, 0.025, 0.1, 0.5, 0.9, 0.975, 0.9995, 1.0):
            assert _close(chi2.quantile(p, k), stats.chi2.ppf(p, k)), (p, k)


def test_quantile_inverts_the_incomplete_gamma_function_and_the_upper_tail_keeps_its_digits():
    for k in range(1, 101):
        for p in (0.0005, 0.025, 0.5, 0.975, 0.9995):
            assert abs(special.gammainc(k / 2, chi2.quantile(p, k) / 2) - p) < 1e-9   # the CDF, computed independently
    # The Wilson-Hilferty approximation gave 0.181 here.
    assert abs(chi2.quantile(0.025, 3) - 0.2158) < 1e-4
    # χ²(2) has sf(x) = exp(-x/2) in closed form: 1 - cdf would be 0 here.
    assert abs(chi2.sf(100.0, 2) / np.exp(-50.0) - 1.0) < 1e-12


def test_the_montecarlo_command_does_not_import_scipy_stats():
    code = "import sys, gcal.cli, gcal.planning.monte_carlo, gcal.estimation.calibration; print('scipy.stats' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]
