"""The residuals of a calibration by measurement type, raw and standardised (leverage-corrected).

What the residual figures and the report's verdict draw: arrays computed
from a :class:`gcal.estimation.calibration.CalibrationResult`'s blocks, in metres or
radians (raw) or dimensionless (standardised).
"""
from dataclasses import replace

import numpy as np

from gcal.factors.registry import BY_NAME, residual_displays
from gcal.estimation.graph import row_sigmas

# Residual types (what residual_rms reports), as the measurement registry declares them:
# the unit shown and the factor from metres or radians to it, and the label of plots and reports.
RESIDUAL_UNITS = {name: (units, scale) for name, (_, units, scale) in residual_displays().items()}
RESIDUAL_LABELS = {name: label for name, (label, _, _) in residual_displays().items()}


def _split(b, values):
    """``[(type, (n_b, m') part of values)]``: a block's columns by residual type (a full pose splits in two)."""
    return BY_NAME[b.kind].summary(replace(b, error=values))


def residual_samples(result) -> dict:
    """``{type: (values (m,), configuration (m,), down-weighted (m,) bool)}`` of the residuals at the solution.

    Values are in metres or radians; a full-pose block splits into
    ``orientation`` and ``position`` as in :func:`gcal.estimation.calibration.residual_rms`.
    """
    down = {(k, t) for k, t, _ in result.downweighted}
    out = {}

    def add(kind, type_name, rows, e):
        cfg = np.repeat(rows, e.shape[1])
        flag = np.array([(int(k), type_name) in down for k in cfg], dtype=bool)
        v, c, f = out.get(kind, (np.empty(0), np.empty(0, int), np.empty(0, bool)))
        out[kind] = (np.r_[v, e.ravel()], np.r_[c, cfg], np.r_[f, flag])

    for b in result.blocks:
        type_name = f"lock set {b.lock}" if b.kind == "lock" else b.kind
        for kind, e in _split(b, b.error):
            add(kind, type_name, b.rows, e)
    return out


def standardised_residuals(result, noise) -> dict:
    """Whitened residuals divided by their expected spread: ``{type: (z (m,), configuration (m,), leverage (m,))}``.

    ``noise``: the :class:`gcal.io.noise.Noise` the calibration weighted with (its
    blocks carry their σ; ``noise`` gives the σ of full-pose rows).
    A residual whitened by its σ has, at a consistent least-squares solution,
    the variance ``1 − h`` with ``h`` its leverage (the diagonal of the hat
    matrix ``J (JᵀJ)⁻¹ Jᵀ`` of the whitened Jacobian over every unknown: the
    poses, the free geometry and the lock set variables). Leg readings have a
    large leverage because each configuration's pose absorbs most of their
    noise; ``z = r / (σ √(1 − h))`` is then N(0, 1) for every type. The
    leverage is computed exactly from the block structure: the pose of
    configuration ``k`` only touches its own rows ``A_k`` (the two poses of a
    distance: their rows together, on both poses' 12 columns), so
    ``h = diag(A_k (A_kᵀA_k)⁻¹ A_kᵀ) + diag(C_k S⁻¹ C_kᵀ)`` with ``C_k`` the
    global columns projected off ``A_k`` and ``S = Σ C_kᵀC_k``. Robust
    weights are not applied. Rows with ``1 − h`` below 1e-9 (nothing to
    check them against) get ``z = NaN``. Types as :func:`residual_samples`.
    """
    lev = leverages(result, noise)
    out = {}

    def add(kind, rows, e_w, h):
        spread = np.sqrt(np.clip(1.0 - h, 0.0, None))
        z = np.where(spread > np.sqrt(1e-9), e_w / np.where(spread > 0, spread, 1.0), np.nan)
        cfg = np.repeat(rows, e_w.shape[1])
        old = out.get(kind, (np.empty(0), np.empty(0, int), np.empty(0)))
        out[kind] = (np.r_[old[0], z.ravel()], np.r_[old[1], cfg], np.r_[old[2], h.ravel()])

    for b, h in zip(result.blocks, lev):
        e_w = b.error / row_sigmas(b, noise)
        for (kind, e), (_, h_part) in zip(_split(b, e_w), _split(b, h)):
            add(kind, b.rows, e, h_part)
    return out


def leverages(result, noise) -> list[np.ndarray]:
    """Leverage ``h`` of every residual of ``result``'s blocks: one array per block, shaped as its ``error``.

    The diagonal of the hat matrix of the whitened Jacobian over every
    unknown (poses, free geometry, lock set variables), computed per
    configuration as :func:`standardised_residuals` explains. Dimensionless, in [0, 1].
    """
    free = np.flatnonzero(np.asarray(result.identifiable, dtype=bool))
    lock_cols, n_global = {}, free.size
    for b in result.blocks:
        if b.kind == "lock" and b.lock not in lock_cols:
            lock_cols[b.lock] = np.arange(n_global, n_global + b.H_lock.shape[2])
            n_global += b.H_lock.shape[2]
    # The two poses of a distance are one group: their rows are projected on both poses' columns together.
    leader, half = {}, {}
    for b in result.blocks:
        if b.partner is not None:
            leader.update(zip(b.partner.tolist(), b.rows.tolist()))
            half.update(dict.fromkeys(b.rows.tolist(), 0) | dict.fromkeys(b.partner.tolist(), 1))
    per_config = {}          # group -> [(block index, element offset, e_w, A, B)]
    for bi, b in enumerate(result.blocks):
        sig = row_sigmas(b, noise)
        e = b.error / sig
        A = b.H_pose / sig[..., None]
        A2 = None if b.partner is None else b.H_partner / sig[..., None]
        G = b.geom_free(free) / sig[..., None]
        for j, k in enumerate(b.rows.tolist()):
            B = np.zeros((e.shape[1], n_global))
            B[:, :free.size] = G[j]
            if b.kind == "lock":
                B[:, lock_cols[b.lock]] = b.H_lock[j] / sig[j][:, None]
            pose = A[j]
            if k in half:                            # columns [ξ_first, ξ_second] of its pair
                pose = np.zeros((e.shape[1], 12))
                pose[:, 6 * half[k]:6 * half[k] + 6] = A[j]
                if A2 is not None:
                    pose[:, 6:] = A2[j]
            per_config.setdefault(leader.get(k, k), []).append((bi, j, e[j], pose, B))
    S = np.zeros((n_global, n_global))
    projected = {}
    for k, parts in per_config.items():
        A = np.vstack([p[3] for p in parts])
        B = np.vstack([p[4] for p in parts])
        Q, _ = np.linalg.qr(A)
        C = B - Q @ (Q.T @ B)
        S += C.T @ C
        projected[k] = (np.sum(Q**2, axis=1), C)
    S_inv = np.linalg.pinv(S, hermitian=True)
    lev = [np.zeros(b.error.shape) for b in result.blocks]
    for k, parts in per_config.items():
        h_pose, C = projected[k]
        h = h_pose + np.einsum("ij,jk,ik->i", C, S_inv, C)
        start = 0
        for bi, j, e, _, _ in parts:
            lev[bi][j] = h[start:start + e.size]
            start += e.size
    return lev
