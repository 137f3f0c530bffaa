"""The batched elimination's own pieces: the stacked 6×6 inverses and the blocked QR."""
import numpy as np

from gcal.estimation.schur import spd_inverse, tsqr
from tests.tolerances import EPS


def test_spd_inverse_equals_lapacks_on_a_stack_of_poorly_scaled_matrices():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(300, 9, 6)) * np.logspace(-3, 3, 6)          # columns six decades apart
    H = A.transpose(0, 2, 1) @ A
    reference = np.linalg.inv(H)
    inverse = spd_inverse(H)
    scale = np.sqrt(np.einsum("nii->ni", reference))
    error = np.abs((inverse - reference) / scale[:, :, None] / scale[:, None, :]).max(axis=(1, 2))
    # Both inverses are backward stable, so each is off by about n²·EPS times the condition number of the
    # matrix scaled to a unit diagonal (the scaling is exact up to rounding and does not change the inverse's
    # relative error); 8 n² EPS κ covers every OpenBLAS kernel tried (the largest seen was 62 EPS κ).
    unit_diagonal = H / np.sqrt(np.einsum("nii->ni", H))[:, :, None] / np.sqrt(np.einsum("nii->ni", H))[:, None, :]
    assert np.all(error < 8 * 6**2 * EPS * np.linalg.cond(unit_diagonal))


def test_spd_inverse_gives_nan_for_a_matrix_that_is_not_positive_definite():
    H = np.stack([np.eye(6), np.diag([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])])
    inverse = spd_inverse(H)
    assert np.allclose(inverse[0], np.eye(6)) and np.isnan(inverse[1]).any()


def test_tsqr_gives_the_r_of_the_whole_matrix():
    X = np.random.default_rng(1).normal(size=(10000, 12))
    R = tsqr(X)
    assert R.shape == (12, 12) and np.allclose(np.triu(R), R)
    assert np.allclose(R.T @ R, X.T @ X, rtol=1e-12, atol=1e-9)
