"""Noise drawn with the σ of each reading: its spread per row is that σ (a χ² test that fails otherwise)."""
import numpy as np

from gcal.estimation.chi2 import quantile
from gcal.model.lie import logmap, quaternion_to_matrix
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.row_noise import rescale_noise
from gcal.simulation.simulator import measure, sample_poses


def _inside(z: np.ndarray) -> bool:
    """``z`` standard normal: Σz² within its 99.9 % χ² interval."""
    k = z.size
    return quantile(0.0005, k) <= float(np.sum(z**2)) <= quantile(0.9995, k)


def test_each_reading_gets_the_noise_of_its_own_sigma():
    rng = np.random.default_rng(8)
    n = 3000
    R, t = sample_poses(TABLE_1, n, rng)
    spec = MethodSpec("pose")
    exact = measure(TABLE_1, spec, R, t)
    noisy = measure(TABLE_1, spec, R, t, rng, Noise())
    sigma = np.exp(rng.uniform(np.log(2e-6), np.log(12e-6), n))          # 6× between rows
    s_o = np.exp(rng.uniform(np.log(5e-6), np.log(30e-6), n))
    s_q = np.full(n, np.nan)
    s_q[::2] = 6 * Noise().q                                             # half the rows keep --noise q
    out = rescale_noise(exact, noisy, Noise(), {"sigma_px": sigma, "sigma_py": sigma, "sigma_pz": 2 * sigma,
                                                "sigma_orientation": s_o, "sigma_q1": s_q})
    z = (out.position - exact.position) / np.c_[sigma, sigma, 2 * sigma]
    assert _inside(z)
    assert not _inside((noisy.position - exact.position) / np.c_[sigma, sigma, 2 * sigma])   # the test can fail
    nu = np.array([logmap(a.T @ b) for a, b in zip(quaternion_to_matrix(exact.orientation),
                                                   quaternion_to_matrix(out.orientation))])
    assert _inside(nu / s_o[:, None])
    q_sigma = np.where(np.isfinite(s_q), s_q, Noise().q)
    assert _inside((out.q[:, 0] - exact.q[:, 0]) / q_sigma)
    assert np.array_equal(out.q[:, 1:], noisy.q[:, 1:])                  # no σ column: the noise as drawn
    assert set(out.sigmas) == {"sigma_px", "sigma_py", "sigma_pz", "sigma_orientation", "sigma_q1"}
