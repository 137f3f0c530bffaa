"""The frame of a measuring instrument and of the target it measures: chart, registration, result.

A laser tracker measures in its own frame ``F_I``, metres and degrees away
from the robot's base frame ``F_-1`` (the frame of the ``A_i``). Its pose is
written here as ``instrument_T_base = (R, t)``: a point ``p`` of ``F_-1`` is
measured as ``R·p + t`` (the inverse of the instrument's pose in the base
frame). A measured full pose is that of a target frame ``F_T`` fixed on the
platform, ``ee_T_target``; the measured pose is
``instrument_T_base · world_T_ee · ee_T_target``, and a measured position in
the same campaign is that target's origin. Without full poses no target frame
is estimated: the measured point is the origin of ``F_E``, which it defines.

Each of the two is six parameters of the geometry vector (names in
:mod:`gcal.model.parameters`): chart coordinates ``δ = [ω, v]`` (rad, m) around an
origin ``T0 = (R0, t0)`` found by rigid registration,
``T(δ) = (R0·Exp(ω), t0 + R0·v)``, equal to ``T0·Exp(δ)`` to first order
(GTSAM's ``Pose3`` retraction with the translation uncoupled, as
:func:`gcal.model.kinematics.retract`). The chart is an ordinary vector, so the
solver treats it as any other parameter; it is good for rotations of the
chart below π, and the registration puts ``T0`` within millimetres and
milliradians of the answer.
"""
import math
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import reflectors
from gcal.model.lie import Frames, chart, expmap, inverse, logmap, quaternion_to_matrix, rot_x, rot_y

# Points closer than this (m) count as one. A point cloud is collinear when its second
# principal extent (RMS, m) is below this or below _COLLINEAR times the first: a line
# measured with a tracker's noise is still a line.
_DISTINCT = 1e-6
_COLLINEAR = 1e-3


def world_pose_of_measured(origin: Frames | None, instrument_R_measured, instrument_t_measured):
    """``world_T_ee = instrument_T_base⁻¹ · M · ee_T_target⁻¹`` at the chart origins, for measured ``M`` (batched)."""
    origin = origin or Frames()
    R_Ii, t_Ii = inverse(origin.instrument_R_base, origin.instrument_t_base)
    R_Ti, t_Ti = inverse(origin.ee_R_target, origin.ee_t_target)
    R = R_Ii @ instrument_R_measured @ R_Ti
    t = (instrument_R_measured @ t_Ti + instrument_t_measured) @ R_Ii.T + t_Ii
    return R, t


# --- registration ---------------------------------------------------------------------------------

def _check_spread(points, what):
    """Raise unless ``points`` ``(n, 3)`` has three distinct, non-collinear points."""
    distinct = np.unique(np.round(points / _DISTINCT), axis=0)
    if len(distinct) < 3:
        raise GcalInputError(f"{what}: {len(distinct)} distinct measured positions; registering the instrument "
                             "frame needs at least 3 that are not on one line")
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if s[1] < max(_DISTINCT * math.sqrt(len(points)), _COLLINEAR * s[0]):
        raise GcalInputError(f"{what}: the measured positions lie on one line, which leaves the instrument "
                             "frame's rotation about it unknown; measure configurations off that line")


def _nearest_rotation(M):
    """The rotation nearest to ``M`` (3, 3) in the Frobenius norm, with the reflection check."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])   # det −1 would be a reflection
    return U @ D @ Vt


def register_points(source, target, what="registration"):
    """The rigid ``(R, t)`` minimising ``Σ‖R·source_k + t − target_k‖²`` (Kabsch/Horn), ``(n, 3)`` each.

    Raises :class:`GcalInputError` when either cloud has fewer than three
    distinct points or is collinear.
    """
    source, target = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    _check_spread(source, what)
    _check_spread(target, what)
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    R = _nearest_rotation((target - ct).T @ (source - cs))
    return R, ct - R @ cs


def register_poses(world_R_ee, world_t_ee, measured_R, measured_t, what="registration"):
    """``instrument_T_base`` and ``ee_T_target`` from poses: ``measured_k = X·world_T_ee_k·Y``.

    ``(n, 3, 3)`` and ``(n, 3)`` each. The rotation of ``X`` comes from the
    relative rotations (``Log(M_k M_0ᵀ) = R_X·Log(P_k P_0ᵀ)``, a hand-eye
    problem), that of ``Y`` as the mean of ``(R_X P_k)ᵀ M_k``, and both
    translations by linear least squares. Returns
    ``((R_X, t_X), (R_Y, t_Y))``.
    """
    a = logmap(world_R_ee[1:] @ world_R_ee[0].T)          # (n-1, 3) rotation vectors of P_k P_0ᵀ
    b = logmap(measured_R[1:] @ measured_R[0].T)
    s = np.linalg.svd(a, compute_uv=False) if len(a) >= 2 else np.zeros(2)
    if len(s) < 2 or s[1] < 1e-3 * math.sqrt(len(a)):
        raise GcalInputError(f"{what}: the measured orientations turn about one axis only (or not at all); "
                             "registering the instrument and target frames needs rotations about two axes")
    R_X = _nearest_rotation(b.T @ a)
    R_Y = _nearest_rotation(np.einsum("nji,njk->ik", R_X @ world_R_ee, measured_R))
    n = len(world_t_ee)
    A = np.zeros((n, 3, 6))
    A[:, :, :3] = np.eye(3)
    A[:, :, 3:] = R_X @ world_R_ee
    rhs = measured_t - world_t_ee @ R_X.T
    solution = np.linalg.lstsq(A.reshape(3 * n, 6), rhs.reshape(3 * n), rcond=None)[0]
    return (R_X, solution[:3]), (R_Y, solution[3:])


def registration(robot, campaign, target: bool = False, what="registration") -> Frames:
    """Best rigid registration of ``robot`` (usually the nominal) to a campaign's measurements.

    The robot's poses come from its direct kinematic model at the leg
    readings. Without ``target``, the positions of every row with one are
    registered (Kabsch); with ``target``, the full-pose rows give both the
    instrument and the target frame (:func:`register_poses`).
    """
    from gcal.io.reach import check_reach
    from gcal.model.kinematics import direct_kinematics
    points = not target and not campaign.has_position.any()    # reflectors alone: register their points
    rows = np.flatnonzero(campaign.has_pose if target else
                          reflectors.MEASUREMENT.row_mask(campaign) if points else campaign.has_position)
    if rows.size == 0:
        raise GcalInputError(f"{what}: the campaign has no measured " + ("poses" if target else "positions"))
    check_reach(robot, campaign)
    R, t, ok = direct_kinematics(campaign.q[rows], robot)
    if not ok.all():
        raise GcalInputError(f"{what}: the direct kinematic model of {robot.name!r} found no pose for configuration "
                             f"{int(rows[np.flatnonzero(~ok)[0]]) + 1}")
    if points:
        R_I, t_I = register_points(*reflectors.registration_points(robot, campaign, R, t, rows), what)
        return Frames(R_I, t_I)
    if not target:
        R_I, t_I = register_points(t, campaign.position[rows], what)
        return Frames(R_I, t_I)
    (R_I, t_I), (R_T, t_T) = register_poses(R, t, quaternion_to_matrix(campaign.orientation[rows]),
                                            campaign.position[rows], what)
    return Frames(R_I, t_I, R_T, t_T)


# --- results ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EstimatedFrame:
    """An estimated rigid transform ``a_T_b`` with its uncertainty.

    ``std``: 1-σ of ``ε`` in ``a_T_b·Exp(ε)``, tangent order ``[ω, v]``
    (rad, then m), i.e. a rotation about and a shift along the axes of ``b``.
    """

    rotation: np.ndarray      # (3, 3)
    translation: np.ndarray   # (3,) m
    std: np.ndarray           # (6,) rad, rad, rad, m, m, m

    @classmethod
    def from_chart(cls, R0, t0, delta, cov_delta):
        """The transform at chart coordinates ``delta`` with ``cov_delta`` (6, 6) mapped to the body tangent."""
        R, t, C = chart(R0, t0, delta)
        return cls(R, t, np.sqrt(np.maximum(np.diag(C @ cov_delta @ C.T), 0.0)))

    def to_json(self) -> dict:
        """``std`` entries are null where the covariance could not be computed (an untrusted fit)."""
        return {"rotation": self.rotation.tolist(), "translation": self.translation.tolist(),
                "std": [float(s) if np.isfinite(s) else None for s in self.std]}


def pose_from_spec(text: str, flag: str = "--instrument-frame"):
    """``"x,y,z,rx,ry,rz"`` (metres, degrees) to ``(R, t)`` with ``R = Rz(rz)·Ry(ry)·Rx(rx)``."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise GcalInputError(f"{flag} must be six numbers x,y,z,rx,ry,rz (metres, then degrees), got {text!r}")
    x, y, z, rx, ry, rz = values
    R = expmap(np.array([0.0, 0.0, math.radians(rz)])) @ rot_y(math.radians(ry)) @ rot_x(math.radians(rx))
    return R, np.array([x, y, z])


def transform_toml(table: str, R, t, comment: str) -> str:
    """A TOML table ``[table]`` with ``rotation`` (3×3) and ``translation`` (m), after a comment line."""
    rows = ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in R)
    return (f"\n# {comment}\n[{table}]\nrotation = [{rows}]\n"
            f"translation = [{', '.join(repr(float(x)) for x in t)}]\n")
