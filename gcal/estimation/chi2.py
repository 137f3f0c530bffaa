"""The χ² law with ``k`` degrees of freedom: CDF, survival function and quantile.

The CDF and the survival function are the regularised incomplete gamma
functions P(k/2, x/2) and Q(k/2, x/2), computed here in plain Python: the
series of P below ``x/2 < k/2 + 1``, the continued fraction of Q above it
(Numerical Recipes, 3rd ed., §6.2, ``gser`` and ``gcf``), each to a relative
step of machine epsilon. So the goodness-of-fit test of every calibration
needs no scipy, whose import costs a fifth of a second or more at the start
of a command. The prefactor x^a e^(-x) / Γ(a) is taken from Stirling's series
for a ≥ 30, so that a large ``k`` (millions of degrees of freedom) keeps its
digits: a log Γ of 10^7 would lose seven of them. The quantile, which only
the Monte Carlo intervals need, is ``scipy.special.gammaincinv``, as
``scipy.stats.chi2.ppf`` computes it, imported on its first call. ``k`` may
be any positive real; arguments are scalars, results Python floats.
"""
import math

EPSILON = 2.0 ** -52
TINY = 1e-300                      # Lentz's guard against a zero denominator
STIRLING = (1 / 12, -1 / 360, 1 / 1260, -1 / 1680)   # log Γ(a) − Stirling's formula, in powers 1/a, 1/a³, …


def cdf(x: float, k: float) -> float:
    """P(X ≤ x) for X ~ χ²(k): the regularised lower incomplete gamma function P(k/2, x/2)."""
    return _gamma_pq(k / 2.0, x / 2.0)[0]


def sf(x: float, k: float) -> float:
    """P(X > x) for X ~ χ²(k), accurate far into the upper tail (not ``1 - cdf``)."""
    return _gamma_pq(k / 2.0, x / 2.0)[1]


def quantile(p: float, k: float) -> float:
    """The ``x`` with ``cdf(x, k) = p``, for 0 ≤ p ≤ 1: 2·P⁻¹(k/2, p), as ``scipy.stats.chi2.ppf``."""
    from scipy import special
    return float(2.0 * special.gammaincinv(k / 2.0, p))


def _gamma_pq(a: float, x: float) -> tuple[float, float]:
    """``(P(a, x), Q(a, x))``, the one of them below ½ or so computed directly, the other as 1 − it."""
    if math.isnan(x) or math.isnan(a) or a <= 0:
        return math.nan, math.nan
    if x <= 0:
        return 0.0, 1.0
    if math.isinf(x):
        return 1.0, 0.0
    limit = int(100 + 50 * math.sqrt(a))        # both converge in O(√a) steps; far more is a failure
    if x < a + 1.0:
        p = _lower_series(a, x, limit)
        return p, 1.0 - p
    q = _upper_fraction(a, x, limit)
    return 1.0 - q, q


def _log_prefactor(a: float, x: float) -> float:
    """log(x^a e^(-x) / Γ(a)); for a ≥ 30 as a·(log(x/a) − t) + ½·log(a/2π) − c(a), t = (x − a)/a.

    Near x = a, log(x/a) − t is log1p(t) − t, which keeps its digits where the
    two terms nearly cancel.
    """
    if a < 30.0:
        return a * math.log(x) - x - math.lgamma(a)
    t = (x - a) / a
    log_ratio = math.log1p(t) if abs(t) < 0.5 else math.log(x / a)
    correction = sum(c / a ** (2 * i + 1) for i, c in enumerate(STIRLING))   # next term < 1e-15 at a = 30
    return a * (log_ratio - t) + 0.5 * math.log(a / (2.0 * math.pi)) - correction


def _lower_series(a: float, x: float, limit: int) -> float:
    """P(a, x) = x^a e^(-x) / Γ(a) · Σ_n x^n / (a (a+1) … (a+n)), for x < a + 1."""
    term = total = 1.0 / a
    for n in range(1, limit):
        term *= x / (a + n)
        total += term
        if term < total * EPSILON:
            return min(1.0, total * math.exp(_log_prefactor(a, x)))
    raise ArithmeticError(f"the series of P({a}, {x}) did not converge in {limit} terms")


def _upper_fraction(a: float, x: float, limit: int) -> float:
    """Q(a, x) = x^a e^(-x) / Γ(a) · 1/(x+1−a− 1·(1−a)/(x+3−a− …)), for x ≥ a + 1 (modified Lentz)."""
    b = x + 1.0 - a
    c, d = 1.0 / TINY, 1.0 / b
    h = d
    for i in range(1, limit):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = TINY if abs(d) < TINY else d
        c = b + an / c
        c = TINY if abs(c) < TINY else c
        d = 1.0 / d
        step = d * c
        h *= step
        if abs(step - 1.0) < EPSILON:
            return min(1.0, h * math.exp(_log_prefactor(a, x)))
    raise ArithmeticError(f"the continued fraction of Q({a}, {x}) did not converge in {limit} steps")
