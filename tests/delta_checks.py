"""Checks shared by the linear and the rotary delta's tests."""
import numpy as np

from gcal.model.lie import expmap

EPS = np.finfo(float).eps


def assert_closure_jacobian_matches_central_differences(delta, tool, h=1e-6):
    """The six closures' derivatives by ``[q_a, q_b, q_c, ω]`` (``delta.closure(…, jacobian=True)``) against
    central differences at the readings and rotations that put the tool at ``tool`` (n, 3)."""
    q, R = delta.readings_at(tool)
    _, jac = delta.closure(q, R, tool, jacobian=True)
    for k in range(6):
        e = h * np.eye(6)[k]

        def at(d):
            return delta.closure(q + d[:3], np.einsum("nij,jk->nik", R, expmap(d[3:])), tool)
        num = (at(e) - at(-e)) / (2 * h)
        # truncation h²·|r'''| (m per unit³ below 1) and rounding 1 m·eps/h
        assert np.max(np.abs(jac[:, :, k] - num)) <= h ** 2 + 16 * EPS / h
