"""GTSAM keys of the calibration graph; each letter's meaning is written once here.

- ``X(k)``: ``Pose3`` ``^-1T_E`` of configuration ``k`` (tangent ``[ω, v]``).
- ``G(0)``: the geometry ``Vector`` in :class:`gcal.model.parameters.Layout` order.
- ``L(s)``: shared orientation of lock set ``s``: ``Vector2`` ``[θ1, θ2]`` for a
  locked U-joint, ``Rot3`` for a locked S-joint.
"""
from gtsam.symbol_shorthand import G, L, X

GEOMETRY = G(0)


def pose(k: int) -> int:
    return X(k)


def lock_set(s: int) -> int:
    return L(s)
