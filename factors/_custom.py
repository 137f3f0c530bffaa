"""Glue between the vectorised residual functions and ``gtsam.CustomFactor``."""
import gtsam
import numpy as np

from gcal.model.lie import Frames, chart, wrap_angle  # noqa: F401 (wrap_angle: the factors' name for it)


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


def pose_geometry_factor(noise_model, pose_key, geometry_key, residual):
    """A ``CustomFactor`` on (``Pose3``, geometry ``Vector``) of ``residual(R, t, g) -> (e, H_pose, H_geom)``.

    ``residual`` takes a batch of one pose ``(1, 3, 3)``, ``(1, 3)`` and the geometry ``(P,)``.
    """
    def evaluate(values):
        R, t = pose_arrays(values, pose_key)
        e, H_pose, H_geom = residual(R, t, values.atVector(geometry_key))
        return e, (H_pose, H_geom)

    return custom_factor(noise_model, (pose_key, geometry_key), evaluate)


def geometry_columns(n_rows: int, n: int, size: int):
    """A zero geometry Jacobian ``(n, n_rows, size)`` to scatter into."""
    return np.zeros((n, n_rows, size))


def no_geometry(shape) -> np.ndarray:
    """The ``H_geom`` of a measurement of the pose alone: read-only zeros of ``shape`` that take no memory."""
    return np.broadcast_to(np.zeros(()), shape)


def frame_of(layout, g, origin: Frames | None):
    """The instrument and target transforms at the geometry ``g``, with their chart Jacobians.

    Returns ``((R_I, t_I, C_I), (R_T, t_T, C_T))``; the target is the
    origin's (identity by default) with ``C_T = None`` when ``layout.target``
    is off, and the instrument likewise when ``layout.frame`` is off.
    """
    origin = origin or Frames()
    if layout.frame:
        instrument = chart(origin.instrument_R_base, origin.instrument_t_base, g[layout.frame_slice])
    else:
        instrument = (np.eye(3), np.zeros(3), None)
    if layout.target:
        target = chart(origin.ee_R_target, origin.ee_t_target, g[layout.target_slice])
    else:
        target = (origin.ee_R_target, origin.ee_t_target, None)
    return instrument, target


def frame_jacobian(layout, n_rows: int, H_instrument, C_instrument, H_target, C_target) -> np.ndarray:
    """``H_geom (n, n_rows, P)`` of a measurement in the instrument frame: only the charts' columns are non-zero.

    ``H_instrument``, ``H_target``: ``(n, n_rows, 6)`` derivatives by the frames' tangents;
    ``C_*``: the charts' Jacobians of :func:`chart` (``(6, 6)``).
    """
    H_geom = np.zeros((H_instrument.shape[0], n_rows, layout.size))
    if layout.frame:
        H_geom[:, :, layout.frame_slice] = H_instrument @ C_instrument
    if layout.target:
        H_geom[:, :, layout.target_slice] = H_target @ C_target
    return H_geom
