"""Simulated noise with a standard deviation of its own on every reading: a campaign's σ columns made true.

:func:`gcal.simulation.simulator.measure` draws the noise of each type with one σ
(``--noise``). :func:`rescale_noise` turns such a campaign into one whose
readings carry the noise of the σ columns (:mod:`gcal.io.campaign_sigmas`)
instead: each reading's drawn error ``noisy − exact`` is multiplied by
``σ_row / σ_noise``, so it is ``N(0, σ_row²)`` (for an orientation, the
rotation vector of its error; for an encoder angle, the wrapped difference).
Monte-Carlo runs use it to check the reported uncertainty of campaigns whose
σ varies from row to row.
"""
from dataclasses import replace

import numpy as np

from gcal.io.campaign import Campaign
from gcal.factors._custom import wrap_angle
from gcal.factors.registry import BY_NAME, with_field
from gcal.model.lie import expmap, logmap, matrix_to_quaternion, quaternion_to_matrix
from gcal.io.noise import Noise


def _ratios(sigmas: dict, names, default: np.ndarray, n: int) -> np.ndarray | None:
    """``(n, k)`` σ_row / σ_noise of the columns ``names`` (1 where no σ is given); None when none is."""
    if not any(name in sigmas for name in names):
        return None
    out = np.ones((n, len(names)))
    for j, name in enumerate(names):
        if name in sigmas:
            out[:, j] = np.where(np.isfinite(sigmas[name]), sigmas[name] / default[j], 1.0)
    return out


def _orientation(exact: np.ndarray, noisy: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Quaternions ``(n, 4)`` whose error rotation vector is that of ``noisy`` times ``ratio (n,)``."""
    rows = np.all(np.isfinite(noisy), axis=1)
    out = noisy.copy()
    R0, R1 = quaternion_to_matrix(exact[rows]), quaternion_to_matrix(noisy[rows])
    nu = np.array([logmap(a.T @ b) for a, b in zip(R0, R1)]).reshape(-1, 3)
    out[rows] = matrix_to_quaternion(R0 @ expmap(nu * ratio[rows, None]))
    return out


def rescale_noise(exact: Campaign, noisy: Campaign, noise: Noise, sigmas: dict) -> Campaign:
    """``noisy`` (``exact`` plus noise drawn with ``noise``) with each reading's noise scaled to ``sigmas``.

    ``sigmas``: ``{σ column: (n,) m or rad}`` as :attr:`Campaign.sigmas`; NaN
    or absent keeps the ``noise`` value. The result carries ``sigmas``.
    """
    n, n_legs = noisy.n, noisy.n_legs
    legs = BY_NAME["q"]
    q = noisy.q.copy()
    ratio = _ratios(sigmas, legs.sigma_columns(n_legs), legs.row_sigmas(noise, n_legs), n)
    if ratio is not None:
        q = exact.q + (noisy.q - exact.q) * ratio
    measurements = dict(noisy.measurements)
    for m in with_field():
        names = m.sigma_columns(n_legs)
        ratio = _ratios(sigmas, names, m.row_sigmas(noise, len(names)), n)
        if ratio is None:
            continue
        a, b = exact.measurements[m.field], noisy.measurements[m.field]
        if m.field == "orientation":       # residual rows: orientation (3), then the position's own columns
            measurements[m.field] = _orientation(a, b, ratio[:, 0])
        elif m.field == "encoders":
            measurements[m.field] = wrap_angle(a + wrap_angle(b - a) * ratio)
        else:
            measurements[m.field] = a + (b - a) * ratio
    return replace(noisy, q=q, measurements=measurements, sigmas=sigmas)
