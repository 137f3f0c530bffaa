"""The χ² law with ``k`` degrees of freedom: CDF, survival function and quantile, exact.

The same scipy.special functions that ``scipy.stats.chi2`` calls (its
``cdf``, ``sf`` and ``ppf``), without importing scipy.stats: that import
costs most of a second at the start of every command (scipy.special alone
about a quarter of one). scipy.special itself is imported on the first call,
so a command that computes no p-value or quantile never loads scipy. ``k``
may be any positive real; arguments are scalars, results Python floats.
"""


def cdf(x: float, k: float) -> float:
    """P(X ≤ x) for X ~ χ²(k): the regularised lower incomplete gamma function P(k/2, x/2)."""
    from scipy import special
    return float(special.chdtr(k, x))


def sf(x: float, k: float) -> float:
    """P(X > x) for X ~ χ²(k), accurate far into the upper tail (not ``1 - cdf``)."""
    from scipy import special
    return float(special.chdtrc(k, x))


def quantile(p: float, k: float) -> float:
    """The ``x`` with ``cdf(x, k) = p``, for 0 ≤ p ≤ 1: 2·P⁻¹(k/2, p), as ``scipy.stats.chi2.ppf``."""
    from scipy import special
    return float(2.0 * special.gammaincinv(k / 2.0, p))
