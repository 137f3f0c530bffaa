"""The goodness of fit of a calibration, and the advice in words when it fails.

χ² against the stated noise (or each reading's own σ), its degrees of freedom
(each pose's six unknowns take their share of the redundancy by leverage), the
two-sided p-value, the ±1σ linearity verdict, and where the residuals give it
away the likely cause: units (degrees, millimetres), outliers, or the
measurement type whose noise looks understated.
"""
import math

import numpy as np

from gcal.factors.locked_joint import lock_dimension
from gcal.estimation.chi2 import cdf as chi2_cdf, sf as chi2_sf
from gcal.estimation.fit import CONSISTENT_NOISE_SCALE, LINEARITY_TOLERANCE, Fit, finite_or_none
from gcal.estimation.graph import Block, Problem, initial_state, residual_blocks
from gcal.estimation.repeats import drift_advice
from gcal.estimation.lm import Robust, block_norms, all_finite, whitening_factors
from gcal.estimation.schur import spd_inverse
from gcal.factors.registry import BY_NAME


def goodness_of_fit(problem: Problem, blocks: list[Block], free: np.ndarray,
                    robust: Robust | None, rises: tuple[float, float], status: str) -> Fit:
    """χ², degrees of freedom, p-value and advice at the solution (see :class:`Fit`).

    ``rises``: the smallest and largest cost rise at ±1σ (:func:`linearity_rises`).
    """
    if not all_finite(blocks):
        return Fit(chi2=None, dof=0, reduced_chi2=None, noise_scale=None, p_value=None, consistent=False,
                   linear=False, advice="a residual or Jacobian is NaN or infinite: no fit to judge")
    # Each pose's 6 unknowns take their share of the redundancy of its rows by leverage.
    chi2, m, by_type = 0.0, 0, {}                   # type -> (χ², redundancy after the poses)
    for b, leverage in zip(blocks, _pose_leverages(problem, blocks)):
        r = block_norms(problem, b)
        keep = np.ones(r.shape, bool) if robust is None else r <= 2.0 * robust.threshold
        kind = "lock" if b.kind == "lock" else b.kind
        x, k = float(np.sum(r[keep] ** 2)), int(keep.sum()) * b.error.shape[1]
        chi2, m = chi2 + x, m + k
        total = by_type.get(kind, (0.0, 0.0))
        by_type[kind] = (total[0] + x, total[1] + float(np.sum(1.0 - leverage[keep])))
    shared = sum(lock_dimension(kind) for kind, _, _ in problem.lock_sets.values()) + free.size
    unknowns = 6 * problem.campaign.n + shared
    dof = m - unknowns
    left = sum(red for _, red in by_type.values())
    by_type = {t: (x, red * (1.0 - shared / left) if left > 0 else 0.0) for t, (x, red) in by_type.items()}
    linear = all(abs(rise / 0.5 - 1.0) <= LINEARITY_TOLERANCE for rise in rises)
    if not math.isfinite(chi2) or dof <= 0:
        why = ("a residual is not finite" if not math.isfinite(chi2) else
               f"the campaign has {m} measurements for {unknowns} unknowns: nothing is left to check the fit with")
        return Fit(chi2=finite_or_none(chi2), dof=dof, reduced_chi2=None, noise_scale=None, p_value=None,
                   consistent=False, linear=linear, advice=why)
    reduced = chi2 / dof
    scale = math.sqrt(reduced)
    p = min(1.0, 2.0 * min(chi2_cdf(chi2, dof), chi2_sf(chi2, dof)))
    lo, hi = CONSISTENT_NOISE_SCALE
    consistent = lo <= scale <= hi
    advice = []
    if scale > hi:
        advice.append(f"residuals are {scale:.3g}× larger than the stated noise: check --noise, the robot file, "
                      "or outliers")
        drifted = None if problem.layout.drift else drift_advice(problem.campaign, problem.noise)
        advice += [drifted] if drifted else _likely_causes(problem, blocks, robust, by_type)
    elif scale < lo:
        advice.append(f"residuals are {1 / scale:.3g}× smaller than the stated noise: σ is too pessimistic; give "
                      "--noise closer to the sensors' noise, or --noise-scale estimate")
    if not all(math.isfinite(rise) for rise in rises):
        advice.append("σ could not be computed: the free parameters are not determined at this estimate")
    elif not linear and (status == "converged" or consistent):   # far from the minimum it says nothing
        advice.append("the problem is not linear at the scale of its uncertainty (the cost at ±1σ rises by "
                      f"{rises[0]:.3g} to {rises[1]:.3g} instead of 0.5), so σ cannot be trusted: add "
                      "configurations, or for a locked joint a second lock set")
    return Fit(chi2=chi2, dof=dof, reduced_chi2=reduced, noise_scale=scale, p_value=float(p), consistent=consistent,
               linear=linear, advice="; ".join(advice))


def _pose_leverages(problem: Problem, blocks: list[Block]) -> list[np.ndarray]:
    """Per block, ``(n_b, m)`` leverages ``h = aᵀ(Σ AᵀA)⁻¹a`` of its whitened rows ``a`` on the poses they touch.

    The sum runs over a configuration's whitened pose rows; the two poses of a distance have one
    12×12 information, inverted whole.
    """
    info = np.zeros((problem.campaign.n, 6, 6))
    whitened = [b.H_pose * whitening_factors(problem, b, None)[..., None] for b in blocks]
    partner = [None if b.partner is None else b.H_partner * whitening_factors(problem, b, None)[..., None]
               for b in blocks]
    for b, A, B in zip(blocks, whitened, partner):
        info[b.rows] += A.transpose(0, 2, 1) @ A
        if B is not None:
            info[b.partner] += B.transpose(0, 2, 1) @ B
    info_inv, pair_inv = _pose_inverse(info), {}
    for i, (b, A, B) in enumerate(zip(blocks, whitened, partner)):
        if B is not None:
            pair = np.block([[info[b.rows], A.transpose(0, 2, 1) @ B], [B.transpose(0, 2, 1) @ A, info[b.partner]]])
            pair_inv[i] = _pose_inverse(pair)
            info_inv[b.rows], info_inv[b.partner] = pair_inv[i][:, :6, :6], pair_inv[i][:, 6:, 6:]
    out = []
    for i, (b, A, B) in enumerate(zip(blocks, whitened, partner)):
        if B is None:
            out.append(np.sum((A @ info_inv[b.rows]) * A, axis=-1))
        else:
            AB = np.concatenate([A, B], axis=-1)
            out.append(np.sum((AB @ pair_inv[i]) * AB, axis=-1))
    return out


def _pose_inverse(info: np.ndarray) -> np.ndarray:
    """``(n, 6, 6)`` inverses of the poses' information; the pseudo-inverse where a pose is not determined."""
    inv = spd_inverse(info)
    bad = ~np.isfinite(inv).all(axis=(1, 2))
    if bad.any():
        inv[bad] = np.linalg.pinv(info[bad])
    return inv


def _likely_causes(problem: Problem, blocks: list[Block], robust, by_type: dict) -> list[str]:
    """Plain-English guesses at why the residuals are too large, from the patterns that give them away.

    Units: measured inclinometer angles about 57.3× (degrees) or positions about
    1000× (millimetres) the values predicted at the nominal robot, or spread 1000× as
    widely about their centroid (in an instrument frame the registration takes the offset). Outliers:
    the worst 2 % of the measurements hold over half of χ².
    Otherwise the measurement type with the largest misfit is named.
    ``by_type``: ``{type: (χ², redundancy)}`` (:func:`goodness_of_fit`).
    """
    causes = []
    c = problem.campaign
    for b in residual_blocks(problem, initial_state(problem)):
        if b.kind not in ("angle", "position"):
            continue
        measured = (c.alpha if b.kind == "angle" else c.position)[b.rows]
        ratio = float(np.linalg.norm(measured) / max(np.linalg.norm(measured + b.error), 1e-300))
        if b.kind == "angle" and abs(ratio / math.degrees(1.0) - 1) < 0.15:
            causes.append(f"the inclinometer angles look like degrees ({ratio:.3g}× the values predicted at the "
                          "nominal robot): give them in radians")
        if b.kind == "position":
            # In an instrument's own frame the registration's translation takes up the size of the values, so
            # their spread over the configurations is compared too: it does not depend on where the frame is.
            spread = _spread(measured) / max(_spread(measured + b.error), 1e-300)
            unit = next((r for r in (ratio, spread) if abs(r / 1000.0 - 1) < 0.15), None)
            if unit is not None:
                causes.append(f"the positions look like millimetres while the robot file is in metres "
                              f"({unit:.4g}× the values predicted from the leg readings at the nominal robot): "
                              "give the positions in metres")
    if robust is None and not causes:
        r2 = np.sort(np.concatenate([block_norms(problem, b) ** 2 for b in blocks]))[::-1]
        few = max(1, r2.size // 50)                     # the worst 2 % of the measurements
        if r2[:few].sum() > 0.5 * r2.sum():             # hold over half of χ² (about a tenth for Gaussian noise)
            causes.append(f"the worst {few} of {r2.size} measurements hold {100 * r2[:few].sum() / r2.sum():.0f} % "
                          "of χ²: outliers? try --robust huber")
    if not causes:
        share = {k: x / red for k, (x, red) in by_type.items() if red > 0.5}
        worst = max(share, key=share.get)
        scale = math.sqrt(share[worst])
        key = BY_NAME[worst].noise_key() if worst in BY_NAME else None
        own = [c for c in BY_NAME[worst].sigma_columns(problem.campaign.n_legs) if c in problem.campaign.sigmas] \
            if worst in BY_NAME else []
        if scale < 10 and own:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there): if that "
                          f"is their noise, their σ columns ({', '.join(dict.fromkeys(own))}) are {scale:.3g} times "
                          "too small (for an import, check --coverage-factor)")
        elif scale < 10 and key is not None:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there): if that "
                          f"is their noise, give --noise {key}={scale * getattr(problem.noise, key):.2g}")
        else:
            causes.append(f"the largest misfit is in the {worst} residuals (noise scale {scale:.3g} there); a "
                          "wrong robot file (--robot), swapped or mislabelled columns, or wrong units give this")
    return causes


def _spread(points: np.ndarray) -> float:
    """RMS distance of ``points`` (n, 3) from their centroid."""
    return float(np.sqrt(np.mean(np.sum((points - points.mean(axis=0)) ** 2, axis=1))))
