"""The χ² law of gcal.estimation.chi2: the same numbers as scipy.stats.chi2, and a start-up without scipy.stats."""
import math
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


def test_large_degrees_of_freedom_and_far_tails_equal_scipy():
    # A calibration of 100000 positions has about 300000 degrees of freedom. Q(a, y) moves by a relative
    # |y - a|·δ when y moves by a relative δ, so two correct codes can differ by a few ε·|y − a|; the
    # series and the continued fraction take O(√a) steps, each rounded once; below a = 30 the exponent
    # a·log y − y − log Γ(a) is a sum of terms up to a few hundred here, each rounded. The bound allows
    # 32 ε for each unit of 200 + |y − a| + √a. scipy's own far tails lose digits at a million degrees
    # of freedom (3e-7 at P = 1e-10, k = 2e6), so there only the central quantiles.
    for k in (59, 60, 61, 1e5, 3e5, 2e6, 2e7):
        xs = stats.chi2.ppf(np.linspace(0.001, 0.999, 21), k).tolist() + [k, k + 2, k + 1.99, k + 2.01]
        if k <= 1e5:
            xs += stats.chi2.isf([1e-10, 1e-100, 1e-250], k).tolist() + stats.chi2.ppf([1e-10, 1e-100], k).tolist()
        for x in xs:
            bound = _bound(k / 2, x / 2)
            for mine, ref in ((chi2.cdf(x, k), special.chdtr(k, x)), (chi2.sf(x, k), special.chdtrc(k, x))):
                assert abs(mine - ref) <= bound * abs(ref), (x, k, mine, ref)


def test_the_series_and_the_continued_fraction_agree_where_both_converge():
    # P by the series and Q by the continued fraction, at the same point at or above the switch (y = a + 1;
    # far below it the fraction converges too slowly to be used): two independent computations whose sum
    # must be 1, to the rounding bound of the test above.
    for a in (0.5, 3.0, 29.5, 30.0, 1e3, 1e5, 1e6, 1e7):
        for y in (a + 0.5, a + 1, a + 1.5, a + 1 + math.sqrt(a)):
            limit = int(1000 + 100 * math.sqrt(a))
            total = chi2._lower_series(a, y, limit) + chi2._upper_fraction(a, y, limit)
            assert abs(total - 1) <= _bound(a, y), (a, y, total)


def _bound(a, y):
    """The relative rounding bound of P(a, y) and Q(a, y) (see the test above)."""
    return 32 * np.finfo(float).eps * (200.0 + abs(y - a) + math.sqrt(a))


def test_edges():
    assert (chi2.cdf(0.0, 3), chi2.sf(0.0, 3)) == (0.0, 1.0)
    assert (chi2.cdf(-1.0, 3), chi2.sf(-1.0, 3)) == (0.0, 1.0)
    assert (chi2.cdf(math.inf, 3), chi2.sf(math.inf, 3)) == (1.0, 0.0)
    assert math.isnan(chi2.cdf(math.nan, 3)) and math.isnan(chi2.sf(1.0, -2))


def test_a_calibration_does_not_import_scipy():
    code = "import sys, gcal.cli, gcal.estimation.calibration; print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]


def test_the_montecarlo_command_does_not_import_scipy_stats():
    code = "import sys, gcal.cli, gcal.planning.monte_carlo, gcal.estimation.calibration; print('scipy.stats' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]
