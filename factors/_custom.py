"""Glue between the vectorised residual functions and ``gtsam.CustomFactor``."""
import gtsam
import numpy as np


def pose_arrays(values: gtsam.Values, key: int):
    """One ``Pose3`` from ``values`` as a batch of one: ``(1, 3, 3)``, ``(1, 3)``."""
    T = values.atPose3(key)
    return T.rotation().matrix()[None], np.asarray(T.translation())[None]


def custom_factor(noise_model, keys, evaluate):
    """A ``CustomFactor`` whose error is ``evaluate(values) -> (error, [H per key])``.

    ``evaluate`` works on a batch of one configuration; the Jacobians are only
    copied out when GTSAM asks for them.
    """
    def error(this, values, H):
        e, jacobians = evaluate(values)
        if H is not None:
            for i, J in enumerate(jacobians):
                H[i] = np.ascontiguousarray(J[0])
        return np.ascontiguousarray(e[0])

    return gtsam.CustomFactor(noise_model, list(keys), error)


def geometry_columns(n_rows: int, n: int, size: int):
    """A zero geometry Jacobian ``(n, n_rows, size)`` to scatter into."""
    return np.zeros((n, n_rows, size))


def wrap_angle(a):
    """Angles to ``(−π, π]``."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)
