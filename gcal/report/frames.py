"""Frames in a calibration report: the instrument's pose, and the estimate shown in a frame the user names.

The estimate's base coordinates are relative to the base frame the robot file
defines (A1 at the origin, A2 on the x axis, An in the xy plane; the gauge).
An error of the frame-defining joints tilts that frame, and every other base
joint then shows a correction that is mostly the tilt: with a short A1–A2
baseline, millimetres on joints far from it. Shown in the best-fit frame of
several base joints (the rigid motion that best carries the calibrated joints
onto the nominal ones), the corrections are what the joints moved relative to
each other. The robot file is always written in the robot's own frame; only
the display changes.

σ of a displayed quantity is propagated from the calibration's covariance
through a central-difference Jacobian of the display map (a Kabsch fit, or
the frame's chart), linear to the same order as the covariance itself.
"""
from dataclasses import dataclass, replace

import numpy as np

from gcal.errors import GcalInputError
from gcal.io.controllers import abc_from_rotation
from gcal.estimation.frame import register_points
from gcal.model.lie import chart
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES

ROBOT_FRAME = "robot"
BEST_FIT_BASE = "best-fit-base"
_STEP = 1e-7          # m or rad: central differences, error ~ step² × curvature (1/m) ≪ any σ shown
# A σ below this (m or rad) is zero: the rounding of a central difference of metre-sized values,
# eps · 1 m / _STEP ≈ 2e-9 of each input's σ, leaves about 1e-12 where the true σ is 0.
_ZERO = 1e-9


def parse_report_frame(text: str | None, n_legs: int, flag: str = "--report-frame"):
    """The base joints (0-based) whose best-fit frame to show, or None for the robot's own frame.

    ``robot`` (or None): the robot file's frame; ``best-fit-base``: all base
    joints; ``best-fit:A1,A3,A5``: those joints (at least three).
    """
    if text is None or text == ROBOT_FRAME:
        return None
    if text == BEST_FIT_BASE:
        return tuple(range(n_legs))
    names = text.removeprefix("best-fit:").split(",") if text.startswith("best-fit:") else None
    if names is None:
        raise GcalInputError(f"{flag} must be {ROBOT_FRAME}, {BEST_FIT_BASE} or best-fit:A1,A3,A5 (base joints), "
                             f"got {text[:40]!r}")
    joints = []
    for name in (n.strip() for n in names):
        if not (name[:1] == "A" and name[1:].isdigit() and 1 <= int(name[1:]) <= n_legs):
            raise GcalInputError(f"{flag}: {name[:20]!r} is not a base joint A1…A{n_legs}")
        if int(name[1:]) - 1 in joints:
            raise GcalInputError(f"{flag}: {name} named twice")
        joints.append(int(name[1:]) - 1)
    if len(joints) < 3:
        raise GcalInputError(f"{flag}: a best-fit frame needs at least three base joints, got {len(joints)}")
    return tuple(joints)


def frame_name(joints, n_legs: int) -> str:
    """Words for the frame of ``joints`` (:func:`parse_report_frame`)."""
    if joints is None:
        return "the robot file's base frame"
    if len(joints) == n_legs:
        return "the best-fit frame of all base joints"
    return "the best-fit frame of base joints " + ", ".join(f"A{j + 1}" for j in joints)


# --- the estimate in another frame ------------------------------------------------------------------

def _base_columns(names, n_legs):
    """Storage indices ``(n_legs, 3)`` of the base coordinates ``xA1 … zAn``."""
    return np.array([[names.index(f"{a}A{i + 1}") for a in "xyz"] for i in range(n_legs)])


def _moved_to_fit(base, nominal_base, joints):
    """``base`` carried by the rigid motion that best maps its ``joints`` onto the nominal ones, ``(n, 3)``."""
    R, t = register_points(base[list(joints)], nominal_base[list(joints)], what="report frame")
    return base @ R.T + t


def _full_covariance(result) -> np.ndarray:
    """``(P, P)``: the covariance of every parameter, zero rows and columns for the held ones."""
    free = np.flatnonzero(result.identifiable)
    C = np.zeros((len(result.names), len(result.names)))
    C[np.ix_(free, free)] = result.covariance
    return C


def _propagate(f, x, C):
    """σ of ``f(x)`` for ``x ~ N(x̂, C)`` to first order: central differences of ``f``."""
    J = np.column_stack([(f(x + _STEP * e) - f(x - _STEP * e)) / (2 * _STEP) for e in np.eye(len(x))])
    std = np.sqrt(np.maximum(np.diag(J @ C @ J.T), 0.0))
    return np.where(std < _ZERO, 0.0, std)


def displayed(result, joints):
    """``result`` with its base coordinates shown in the best-fit frame of ``joints``: a copy for the report.

    ``estimate`` and ``std`` of the base coordinates are replaced by their
    values and σ in that frame, and ``identifiable`` marks every coordinate
    with a σ; ``robot`` is the calibrated robot moved into the frame. The
    covariance is left as it was (the correlation figure stays in the robot's
    frame). ``joints`` None: ``result`` itself.
    """
    if joints is None:
        return result
    n = result.nominal.n_legs
    cols = _base_columns(result.names, n)
    nominal_base = result.nominal_vector[cols]
    C = _full_covariance(result)[np.ix_(cols.ravel(), cols.ravel())]

    def shown(flat):
        return _moved_to_fit(flat.reshape(n, 3), nominal_base, joints).ravel()

    flat = result.estimate[cols].ravel()
    estimate, std = result.estimate.copy(), result.std.copy()
    estimate[cols.ravel()] = shown(flat)
    std[cols.ravel()] = _propagate(shown, flat, C)
    identifiable = np.asarray(result.identifiable, dtype=bool) | (std > 0)
    robot = replace(result.robot, base=estimate[cols])
    return replace(result, estimate=estimate, std=std, identifiable=identifiable, robot=robot)


def largest_base_change(result) -> tuple[str, float]:
    """The base coordinate with the largest |estimate − nominal| (name, m)."""
    cols = _base_columns(result.names, result.nominal.n_legs).ravel()
    change = np.abs(result.estimate[cols] - result.nominal_vector[cols])
    j = int(np.argmax(change))
    return result.names[cols[j]], float(change[j])


# --- the instrument's pose --------------------------------------------------------------------------

@dataclass(frozen=True)
class ShownPose:
    """A rigid transform ``a_T_b`` as the user writes it, with σ: ``t`` (m) and ``R = Rz(rz)·Ry(ry)·Rx(rx)``."""

    what: str                   # e.g. "instrument_T_base"
    values: np.ndarray          # (9,) x, y, z (m), rx, ry, rz (degrees), and the origin of F_b's partner in F_a
    std: np.ndarray             # (9,) likewise


def _pose_values(R0, t0):
    def f(delta):
        R, t, _ = chart(R0, t0, delta)
        where = -R.T @ t                       # the origin of the other frame, e.g. the instrument in F_-1
        return np.array([*t, *abc_from_rotation(R), *where])
    return f


def shown_poses(result) -> list[ShownPose]:
    """The estimated instrument frame (and target frame) as translation, angles and the other origin, with σ."""
    out = []
    C = _full_covariance(result)
    for what, names, R0, t0 in (("instrument_T_base", INSTRUMENT_FRAME_NAMES, "instrument_R_base", "instrument_t_base"),
                                ("ee_T_target", TARGET_FRAME_NAMES, "ee_R_target", "ee_t_target")):
        if names[0] not in result.names or result.frame_origin is None:
            continue
        idx = [result.names.index(n) for n in names]
        f = _pose_values(getattr(result.frame_origin, R0), getattr(result.frame_origin, t0))
        delta = result.estimate[idx]
        std = _propagate(f, delta, C[np.ix_(idx, idx)])
        out.append(ShownPose(what, f(delta), std))
    return out


def _cell(value, std, scale, digits):
    return f"<td class='num'>{value * scale:.{digits}f}</td><td class='num'>{std * scale:.2g}</td>"


def poses_html(result) -> str:
    """The estimated frames as tables (empty when no frame was estimated)."""
    poses = shown_poses(result)
    if not poses:
        return ""
    parts = ["<h2 id='instrument'>Instrument frame</h2><p>The measuring instrument's pose, estimated with the geometry. "
             "<code>instrument_T_base</code> is written as <code>gcal simulate --instrument-frame</code> takes it: "
             "a base-frame point <i>p</i> is measured at <i>R·p + t</i>, <i>R</i> = Rz(rz)·Ry(ry)·Rx(rx). The "
             "instrument's own position in the base frame is −Rᵀt. σ are 1σ, propagated from the covariance.</p>"]
    for pose in poses:
        where = "the instrument's origin in F_-1" if pose.what == "instrument_T_base" else "F_E's origin in the target frame"
        v, s = pose.values, pose.std
        rows = "".join(f"<tr><td>{label}</td>" + "".join(_cell(v[k], s[k], scale, d) for k in ks) + "</tr>"
                       for label, ks, scale, d in (("t: x, y, z (m; σ in m)", (0, 1, 2), 1.0, 6),
                                                   ("rx, ry, rz (degrees; σ in degrees)", (3, 4, 5), 1.0, 4),
                                                   (f"{where} (m; σ in m)", (6, 7, 8), 1.0, 6)))
        parts.append(f"<h3><code>{pose.what}</code></h3><table><tr><th></th><th>x / rx</th><th>σ</th><th>y / ry</th>"
                     f"<th>σ</th><th>z / rz</th><th>σ</th></tr>{rows}</table>"
                     f"<p class='note'>Distance of {where}: {np.linalg.norm(v[6:9]):.4g} m.</p>")
    return "\n".join(parts)


# --- the gauge, in words ----------------------------------------------------------------------------

def gauge_html(result, joints) -> str:
    """A paragraph on the gauge: how the frame-defining joints colour the base corrections, with this run's numbers."""
    n = result.nominal.n_legs
    base = np.asarray(result.nominal.base)
    baseline = float(np.linalg.norm(base[1] - base[0]))
    name, change = largest_base_change(result)
    best_name, best_change = largest_base_change(displayed(result, tuple(range(n))))
    held = [nm for nm, k in zip(result.names, result.identifiable) if not k and nm[1:2] == "A"]
    if not held:
        how = ("Here the measured positions define the base frame, so every base coordinate is estimated, "
               "relative to the instrument's axes.")
    else:
        why = ("the instrument frame takes the robot's rigid motion" if result.measurement_frame is not None
               else "the measurements cannot fix the base frame")
        how = (f"Here {', '.join(held)} are held at nominal ({why}), so the base frame is the one those joints "
               f"define. A small error in the direction from A1 to A2 ({1e3 * baseline:.0f} mm apart) tilts it, "
               "and every joint far from them then shows a correction that is mostly the tilt, not an error of "
               f"the joint (B1, B2 and B{n} define the platform's frame in the same way).")
    return (f"<p><b>Frames and the gauge.</b> Base coordinates are relative to the frame the robot file "
            f"defines: A1 at the origin, A2 on the x axis, A{n} in the xy plane. {how} In the robot's frame the "
            f"largest base correction is {name} {1e3 * change:.3g} mm; in the best-fit frame of all base joints "
            f"(the rigid motion that best carries the calibrated joints onto the nominal ones) it is {best_name} "
            f"{1e3 * best_change:.3g} mm. The parameters and the figures below are shown in "
            f"{frame_name(joints, n)} (<code>--report-frame</code>); the robot file written is in the robot's own "
            "frame either way.</p>")
