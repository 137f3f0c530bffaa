"""``pss``: a carriage on a near-vertical rail, a rod of fixed length between two ball joints (a delta's rod).

``A_i(s) = A0_i + s·u_i`` with ``s = q_i + qoff_i`` the carriage's travel down the rail, and
``u_i = (tx_i, ty_i, −1)/√(1 + tx_i² + ty_i²)``: the rail's tilts ``tx<i>``, ``ty<i>`` (metres across per
metre down) are a chart of the direction about the downward vertical. It is regular at a vertical rail
(``tx = ty = 0``), where the azimuth-elevation chart of ``pus`` is singular, and it describes every rail
whose reading grows downwards (a delta printer's carriages travel down from their endstops); the robot
file refuses a rail more than :data:`MAX_TILT` from the vertical. ``ℓ_i = rod<i>``.

The closure, its Jacobians and the inverse kinematics are ``pus``'s with this chart; the branch: the
carriage is on the ``−u_i`` side (above) of the foot of the perpendicular from ``T·B_i`` to the rail,
``s = u_i·(p − A0_i) − √(ℓ_i² − d_i²)``.

A delta's carriage carries two such rods: legs ``2c`` and ``2c + 1`` ride on one carriage and take its one
reading (:attr:`Pss.rods_per_actuator`; :mod:`gcal.model.delta`). A campaign gives that reading in both
legs' columns; the leg factor counts its noise once and holds the two rods' closures at the same carriage
position (:func:`gcal.factors.leg_length.paired_rows`).
"""
import math

import numpy as np

from gcal.errors import GcalInputError
from gcal.model.legs.leg_type import ROD, Joint, LegParam
from gcal.model.legs.pus import Pus

MAX_TILT = math.radians(60)    # the chart's scale grows as 1/cos² of the tilt; no delta rail leans this far
BALLS = (Joint("S", "A", True), Joint("S", "B", False))   # a ball joint on the carriage, one on the effector


def down_direction(tx, ty, H=None):
    """``u = (tx, ty, −1)/√(1 + tx² + ty²)`` ``(…, 3)``; ``H`` receives ``du/d[tx, ty]`` ``(…, 3, 2)``."""
    tx, ty = np.asarray(tx, dtype=float), np.asarray(ty, dtype=float)
    w = np.stack([tx, ty, -np.ones_like(tx)], axis=-1)
    norm = np.sqrt(1.0 + tx ** 2 + ty ** 2)[..., None]
    u = w / norm
    if H is not None:
        eye = np.zeros(u.shape + (2,))
        eye[..., 0, 0] = eye[..., 1, 1] = 1.0
        H[:] = [(eye - u[..., :, None] * u[..., None, :2]) / norm[..., None]]   # (I − u·uᵀ)·dw/norm
    return u


def tilts_from_file(v, key):
    """``(tx, ty)`` ``(L, 2)`` of the robot file's rail directions ``(L, 3)`` (any length but zero)."""
    v = np.asarray(v, dtype=float)
    norm = np.linalg.norm(v, axis=1)
    if np.any(norm < 1e-9):
        raise GcalInputError(f"{key!r} row {int(np.argmin(norm)) + 1} is a zero vector; it must give a direction")
    down = -v[:, 2] / norm
    steep = np.flatnonzero(down < math.cos(MAX_TILT))
    if steep.size:
        raise GcalInputError(f"{key!r} row {steep[0] + 1} is more than {math.degrees(MAX_TILT):g}° from the downward "
                             "vertical; a delta's rail points down, the way its reading grows")
    return np.column_stack([v[:, 0], v[:, 1]]) / (-v[:, 2:3])


class Pss(Pus):
    """A ``pus`` leg with ball joints and the rail's chart about the downward vertical (module docstring)."""

    name = "pss"
    title = "carriage on a near-vertical rail, ball joints at both ends of a rod of fixed length (a delta's rod)"
    extra = (LegParam("tx", "m/m", "rail tilt along x: metres across per metre down the rail"),
             LegParam("ty", "m/m", "rail tilt along y: metres across per metre down the rail"), ROD)
    joints = BALLS
    coordinate = "carriage travel"
    rods_per_actuator = 2      # a delta's carriage carries a parallelogram of two rods
    per_actuator = ("tx", "ty")   # one rail per carriage

    def from_file(self, values):
        return np.column_stack([tilts_from_file(values["rail"], "rail"), values["rod"][:, 0]])

    def to_file(self, x):
        return {"rail": down_direction(x[:, 0], x[:, 1]), "rod": x[:, 2:3]}

    def rail_direction(self, x, H=None):
        return down_direction(x[:, 0], x[:, 1], H)


PSS = Pss()
