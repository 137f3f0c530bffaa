"""The search for a design: which ``N`` candidates make a criterion of the predicted covariance best.

Search: a greedy D-optimal start from a small ridge, then exchange passes
(Fedorov's exchange, the modified form of Cook & Nachtsheim): each design
point in turn is removed and the best candidate put in its place, until a pass
changes nothing. ``C = M⁻¹`` and ``G_k = F_k C`` of every candidate are kept
up to date by rank-r Sherman-Morrison-Woodbury updates, so a scan of the whole
pool costs ``O(K r² (b+L))`` and nothing is refactored per candidate.
"""
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.planning.information import CRITERIA, Information, geometry_covariance_of

SHORTLIST = 32          # candidates evaluated exactly by the spectral criteria after a D and an A screen
MAX_PASSES = 100
RIDGE = 1e-6            # greedy start: M = RIDGE·(mean diagonal of one candidate's information)·I


def _loss_of_eigenvalues(criterion, mu):
    """Loss (smaller is better) from the ascending eigenvalues ``mu`` ``(..., b)`` of covariances."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if criterion == "e":
            loss = -1.0 / np.sqrt(mu[..., -1])
        elif criterion == "o2":
            loss = -np.sqrt(mu[..., 0] / mu[..., -1])
        elif criterion == "o4":
            loss = -np.sqrt(mu[..., 0]) / mu[..., -1]
        else:   # o5
            loss = -1.0 / np.sum(np.sqrt(mu), axis=-1)
    return np.where(mu[..., 0] > 0, loss, np.inf)


class Design:
    """A design (a set of candidates) with ``M``, ``C = M⁻¹`` and ``G_k = F_k·C`` kept up to date."""

    def __init__(self, info: Information, criterion: str):
        self.F, self.b, self.criterion = info.F, info.b, criterion
        self.K, self.r, self.p = info.F.shape
        self.lock_of = info.lock_of
        self.W = info.position_weight
        self.keep_G = criterion != "d"
        self.lock_cols = np.arange(self.b, self.p)
        self.chosen = np.zeros(self.K, dtype=bool)
        self.members = []                        # design points, in the order they were chosen

    def reset(self, M):
        """Set ``M`` and recompute ``C`` and every ``G_k`` from it (once per pass, against drift)."""
        self.M = M.copy()
        self.C = np.linalg.inv(M)
        self.C = 0.5 * (self.C + self.C.T)
        G = (self.F.reshape(-1, self.p) @ self.C).reshape(self.K, self.r, self.p)
        self.Q = np.einsum("kap,kcp->kac", G, self.F)               # F_k C F_kᵀ, (K, r, r)
        self.G = G if self.keep_G else None                         # D-optimality needs Q only
        L = self.lock_cols
        self.D_lock = np.linalg.inv(M[np.ix_(L, L)]) if L.size else np.zeros((0, 0))

    def information(self, rows=None):
        rows = np.flatnonzero(self.chosen) if rows is None else rows
        Fs = self.F[rows].reshape(-1, self.p)
        return Fs.T @ Fs

    def update(self, k: int, sign: int):
        """Add (``sign`` +1) or remove (−1) candidate ``k``: rank-r Woodbury on ``C`` and every ``G``."""
        f, g = self.F[k], self.F[k] @ self.C                         # (r, p)
        S_inv = np.linalg.inv(np.eye(self.r) + sign * g @ f.T)
        self.C -= sign * g.T @ S_inv @ g
        K, r, p = self.K, self.r, self.p
        W = (self.F.reshape(-1, p) @ g.T).reshape(K, r, r)            # F_j C f_kᵀ (one GEMM for the pool)
        WS = (W.reshape(-1, r) @ S_inv).reshape(K, r, r)
        if self.keep_G:
            self.G -= sign * (WS.reshape(-1, r) @ g).reshape(K, r, p)
        self.Q -= sign * np.einsum("kab,kcb->kac", WS, W)
        self.M += sign * f.T @ f
        L = self.lock_cols
        if L.size:
            fl = f[:, L]
            self.D_lock -= sign * (self.D_lock @ fl.T) @ np.linalg.inv(
                np.eye(self.r) + sign * fl @ self.D_lock @ fl.T) @ (fl @ self.D_lock)
        self.chosen[k] = sign > 0
        if sign > 0:
            self.members.append(k)
        else:
            self.members.remove(k)

    def loss(self) -> float:
        """The criterion of the current design (smaller is better)."""
        return self._loss_of_covariance(self.C[:self.b, :self.b])

    def _loss_of_covariance(self, cov):
        if self.criterion == "d":
            sign, logdet = np.linalg.slogdet(cov)
            return logdet / self.b if sign > 0 else np.inf
        if self.criterion == "a":
            return float(np.mean(np.diag(cov)))
        if self.criterion == "max-std":
            return float(np.sqrt(np.max(np.diag(cov))))
        if self.criterion == "i":
            return float(np.sum(self.W * cov))
        return float(_loss_of_eigenvalues(self.criterion, np.linalg.eigvalsh(cov)))

    def exchange_losses_d(self, k: int, rows) -> np.ndarray:
        """D-loss of the design with point ``k`` replaced by each candidate of ``rows``, nothing updated.

        Removing ``k`` changes ``F_j C F_jᵀ`` to ``Q_j + W_j S⁻¹ W_jᵀ`` (``W_j = F_j C f_kᵀ``,
        ``S = I − f_k C f_kᵀ``) and the lock block's inverse likewise: one pass over the pool,
        where removing and re-adding ``k`` would take two updates.
        """
        f = self.F[k]
        g = f @ self.C
        S_inv = np.linalg.inv(np.eye(self.r) - g @ f.T)
        K, r = self.K, self.r
        W = (self.F.reshape(-1, self.p) @ g.T).reshape(K, r, r)[rows]   # one GEMM over the pool
        WS = (W.reshape(-1, r) @ S_inv).reshape(W.shape)
        Q = self.Q[rows] + np.einsum("kab,kcb->kac", WS, W)
        removed = self.scan(np.array([k]), -1)[0]
        change = np.linalg.slogdet(np.eye(self.r) + Q)[1]
        L = self.lock_cols
        if L.size:
            fl = f[:, L]
            D = self.D_lock + (self.D_lock @ fl.T) @ np.linalg.inv(
                np.eye(self.r) - fl @ self.D_lock @ fl.T) @ (fl @ self.D_lock)
            FL = self.F[rows, :, self.b:]           # the lock columns, last
            change = change - np.linalg.slogdet(np.eye(self.r) + FL @ D @ np.swapaxes(FL, -1, -2))[1]
        return removed - change / self.b

    def scan(self, rows, sign: int = 1, criterion: str | None = None) -> np.ndarray:
        """Loss after adding (or removing) each candidate of ``rows`` alone; inf where it is not possible."""
        criterion = criterion or self.criterion
        S = np.eye(self.r) + sign * self.Q[rows]                             # I ± F C Fᵀ
        s_sign, logdet_S = np.linalg.slogdet(S)
        feasible = (s_sign > 0) & (logdet_S > -25.0)       # removing a point must leave M nonsingular
        if criterion == "d":
            base = self.loss()
            change = logdet_S
            L = self.lock_cols
            if L.size:
                FL = self.F[rows, :, self.b:]           # the lock columns, last
                T = np.eye(self.r) + sign * FL @ self.D_lock @ np.swapaxes(FL, -1, -2)
                change = change - np.linalg.slogdet(T)[1]
            return np.where(feasible, base - change / self.b, np.inf)
        Gg = self.G[rows, :, :self.b]
        S_inv = np.linalg.inv(np.where(feasible[:, None, None], S, np.eye(self.r)))
        X = np.einsum("kac,kcj->kaj", S_inv, Gg)                            # S⁻¹ G_g
        if criterion == "i":
            Y = (Gg.reshape(-1, self.b) @ self.W).reshape(Gg.shape)
            change = np.einsum("kab,kcb,kca->k", Y, Gg, S_inv)              # tr(S⁻¹ G_g W G_gᵀ)
            return np.where(feasible, self.loss() - sign * change, np.inf)
        if criterion in ("a", "max-std"):
            var = np.diag(self.C)[:self.b] - sign * np.einsum("kab,kab->kb", Gg, X)
            with np.errstate(invalid="ignore"):
                loss = np.mean(var, axis=1) if criterion == "a" else np.sqrt(np.max(var, axis=1))
            return np.where(feasible & (var.min(axis=1) > 0), loss, np.inf)
        # Spectral criteria: exact eigenvalues on a shortlist screened by the D and A criteria.
        out = np.full(len(rows), np.inf)
        screen = np.unique(np.r_[np.argsort(self.scan(rows, sign, "d"), kind="stable")[:SHORTLIST],
                                 np.argsort(self.scan(rows, sign, "a"), kind="stable")[:SHORTLIST]])
        screen = screen[feasible[screen]]
        if screen.size:
            cov = self.C[:self.b, :self.b] - sign * np.swapaxes(Gg[screen], -1, -2) @ X[screen]
            out[screen] = _loss_of_eigenvalues(criterion, np.linalg.eigvalsh(cov))
        return out


def _allowed_sets_of(design: Design, k: int) -> np.ndarray:
    """Candidates that may replace design point ``k``: a lock set keeps at least two points."""
    free = ~design.chosen
    s = design.lock_of[k]
    if s >= 0 and np.count_nonzero(design.chosen & (design.lock_of == s)) <= 2:
        free &= design.lock_of == s
    return free


@dataclass(frozen=True)
class Search:
    """What the search did."""

    rows: np.ndarray     # (N,) chosen candidates, in the order chosen (exchanges replace in place)
    loss: float          # final criterion as a loss (smaller is better)
    passes: int          # exchange passes run (the last one changed nothing)
    exchanges: int       # accepted exchanges


def optimise(info: Information, n: int, criterion: str = "d") -> Search:
    """Greedy D-optimal start, then exchange passes on ``criterion`` until no exchange improves it.

    Raises :class:`GcalInputError` when ``n`` configurations of the pool
    cannot identify every parameter. Deterministic: ties go to the lowest index.
    """
    if criterion not in CRITERIA:
        raise GcalInputError(f"--criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    K = info.F.shape[0]
    if not 1 <= n <= K:
        raise GcalInputError(f"--configs must be between 1 and the pool size {K}, got {n}")
    sets = np.unique(info.lock_of[info.lock_of >= 0])
    if sets.size:
        small = [int(s) for s in sets if np.count_nonzero(info.lock_of == s) < 2]
        if n < 2 * sets.size or small:
            raise GcalInputError(f"--configs must allow two configurations in each of the {sets.size} lock sets")
    design = Design(info, criterion)
    _greedy_start(design, info, sets, n)
    exchanges, passes = 0, 0
    for passes in range(1, MAX_PASSES + 1):
        design.reset(design.information())
        accepted = _exchange_pass(design, criterion)
        exchanges += accepted
        if not accepted:
            break
    design.reset(design.information())
    return Search(np.array(design.members), design.loss(), passes, exchanges)


def _greedy_start(design: Design, info: Information, sets: np.ndarray, n: int):
    """Fill ``design`` with ``n`` points, each the best D-optimal addition; lock sets first get two each."""
    K = info.F.shape[0]
    # Greedy start, D-optimal for every criterion: the others are flat or undefined while
    # the information is rank-deficient. The ridge is a small fraction of one candidate's information.
    ridge = RIDGE * float(np.einsum("kap,kap->", info.F, info.F)) / (K * design.p)
    design.reset(ridge * np.eye(design.p))
    for s in sets:                                   # lock sets first get their two configurations
        for _ in range(2):
            rows = np.flatnonzero(~design.chosen & (info.lock_of == s))
            design.update(int(rows[np.argmin(design.scan(rows, 1, "d"))]), 1)
    while len(design.members) < n:
        rows = np.flatnonzero(~design.chosen)
        design.update(int(rows[np.argmin(design.scan(rows, 1, "d"))]), 1)
    M = design.information()
    _check_identifies(info, M, n)
    design.reset(M)


def _exchange_pass(design: Design, criterion: str) -> int:
    """One pass over the design points: each replaced by the best candidate if that improves the criterion.

    Returns the number of accepted exchanges (0: the design is a local optimum).
    """
    current, exchanges = design.loss(), 0
    for k in list(design.members):
        allowed = _allowed_sets_of(design, k)
        if not np.isfinite(design.scan(np.array([k]), -1)[0]):
            continue                             # removing k alone would make M singular
        position = design.members.index(k)
        rows = np.flatnonzero(allowed)
        if criterion == "d":                     # scored without moving: only an accepted exchange updates
            losses = design.exchange_losses_d(k, rows)
        else:
            design.update(k, -1)
            losses = design.scan(rows)
        best = int(np.argmin(losses)) if rows.size else -1
        if best >= 0 and losses[best] < current - 1e-10 * max(abs(current), 1e-300):
            if criterion == "d":
                design.update(k, -1)
            design.update(int(rows[best]), 1)
            current = float(losses[best])
            exchanges += 1
        elif criterion != "d":
            design.update(k, 1)
        else:
            continue
        design.members.insert(position, design.members.pop())   # the new point takes k's place
    return exchanges


def _check_identifies(info: Information, M, n):
    if geometry_covariance_of(M, info.b) is None:
        raise GcalInputError(f"--configs {n}: no {n} configurations of the pool identify all {info.b} identifiable "
                             "parameters; plan more configurations")
