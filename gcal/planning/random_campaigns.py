"""Random campaigns drawn from the same pool: what a plan is compared with.

The equivalent random campaign size (how many random configurations give a
plan's largest σ) and the σ curves against the campaign size.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.planning.information import Information, geometry_covariance
from gcal.planning.search import optimise

RANDOM_DRAWS = 20       # random campaigns per size for the equivalent random campaign size


class RandomCampaigns:
    """``RANDOM_DRAWS`` random orders of the pool; a campaign of ``n`` is the first ``n`` of one order.

    Lock methods: the campaign's configurations are split as evenly as
    possible between the lock sets (as ``gcal simulate`` does), each set's
    taken in its own random order. Each draw grows by prefixes, so the
    largest σ of a draw never grows with ``n``, and nor does the median.
    """

    def __init__(self, info: Information, rng: np.random.Generator, draws: int = RANDOM_DRAWS):
        self.info = info
        groups = [np.flatnonzero(info.lock_of == s) for s in np.unique(info.lock_of)]
        self.orders = [[g[rng.permutation(g.size)] for g in groups] for _ in range(draws)]
        self.max_n = len(groups) * min(g.size for g in groups) if len(groups) > 1 else groups[0].size
        self._cache = {}

    def rows(self, n: int, draw: int) -> np.ndarray:
        groups = self.orders[draw]
        sizes = [n // len(groups) + (s < n % len(groups)) for s in range(len(groups))]
        return np.concatenate([g[:m] for g, m in zip(groups, sizes)])

    def largest_std(self, n: int) -> np.ndarray:
        """``(draws,)`` largest scaled σ of each random campaign of ``n`` (inf where it identifies too little)."""
        if n not in self._cache:
            out = []
            for d in range(len(self.orders)):
                cov = geometry_covariance(self.info, self.rows(n, d))
                out.append(np.inf if cov is None else float(np.sqrt(np.max(np.diag(cov)))))
            self._cache[n] = np.array(out)
        return self._cache[n]

    def median(self, n: int) -> float:
        return float(np.median(self.largest_std(n)))

    def equivalent_size(self, target: float, start: int) -> int | None:
        """Smallest ``n`` whose median largest σ is at most ``target``; None if the whole pool is not enough.

        Doubling from ``start``, then bisection (the median does not grow with ``n``).
        """
        lo, hi = 0, max(1, min(start, self.max_n))
        while self.median(hi) > target:
            if hi == self.max_n:
                return None
            lo, hi = hi, min(2 * hi, self.max_n)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (lo, mid) if self.median(mid) <= target else (mid, hi)
        return hi


def sigma_curves(plan, sizes=None) -> dict:
    """Predicted largest σ of a :class:`gcal.planning.plan.Plan` (m or rad, of the largest parameter in prior units)
    against ``n``.

    Returns ``{"n": (m,), "plan": (m,), "random_median": (m,), "random_low": (m,), "random_high": (m,)}``:
    a plan optimised for each ``n`` (NaN where ``n`` cannot identify the
    parameters) and the median, 10 % and 90 % quantiles of the random draws.
    """
    info = plan.curves["info"]
    n = len(plan.rows)
    if sizes is None:
        sizes = sorted({max(2, round(x)) for x in np.linspace(max(2, n // 3), 3 * n, 8)} | {n})
    randoms = RandomCampaigns(info, np.random.default_rng(1))
    unit = float(np.median(info.scale))
    out = {k: [] for k in ("n", "plan", "random_median", "random_low", "random_high")}
    for m in sizes:
        if m > randoms.max_n:
            continue
        try:
            cov = geometry_covariance(info, optimise(info, m, plan.criterion).rows)
            planned = float(np.sqrt(np.max(np.diag(cov)))) if cov is not None else np.nan
        except GcalInputError:
            planned = np.nan
        r = randoms.largest_std(m)
        out["n"].append(m)
        out["plan"].append(planned * unit)
        for key, p in (("random_median", 50), ("random_low", 10), ("random_high", 90)):
            out[key].append(float(np.percentile(r, p, method="nearest")) * unit)
    return {k: np.array(v, dtype=float) for k, v in out.items()}
