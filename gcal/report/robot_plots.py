"""The 3-D drawing of a robot and the corrections a calibration makes to it (magnified)."""
import numpy as np

from gcal.errors import GcalInputError
from gcal.model.kinematics import closure_ends, direct_kinematics, platform_points
from gcal.report.style import plain


def _magnification(displacement: float, size: float) -> float:
    """A round factor (1, 2 or 5 × 10^k) that makes ``displacement`` at most 20 % of ``size``."""
    if displacement <= 0:
        return 1.0
    raw = 0.2 * size / displacement
    k = np.floor(np.log10(raw))
    for m in (5, 2, 1):
        if m * 10**k <= raw:
            return float(m * 10**k)
    return float(10**k)


def robot_drawing(nominal, calibrated, q, magnify: float | None = None) -> dict:
    """The points of :func:`plot_robot_3d`: both robots at leg readings ``q`` (L,), displacements magnified.

    Returns ``{"nominal": (A (L, 3), P (L, 3)), "calibrated": (A, P), "magnify": factor}``
    with ``A`` the base-side joint centres ``A_i(s_i)`` at those readings (on the carriage or the crank for
    leg types other than ``ups``) and ``P`` the world S-joint centres from each robot's direct kinematics.
    """
    q = np.asarray(q, dtype=float).reshape(1, -1)
    points = {}
    for label, robot in (("nominal", nominal), ("calibrated", calibrated)):
        R, t, ok = direct_kinematics(q, robot)
        if not ok.all():
            raise GcalInputError(f"the direct kinematic model of {robot.name!r} found no pose for the drawn readings")
        A, _ = closure_ends(q, robot)                  # the base-side joints at these readings (fixed for ups)
        points[label] = (np.array(A).reshape(-1, 3), platform_points(R, t, robot.platform)[0])
    (A0, P0), (A1, P1) = points["nominal"], points["calibrated"]
    if magnify is None:
        size = float(np.ptp(np.vstack([A0, P0]), axis=0).max())
        magnify = _magnification(float(max(np.abs(A1 - A0).max(), np.abs(P1 - P0).max())), size)
    points["calibrated"] = (A0 + magnify * (A1 - A0), P0 + magnify * (P1 - P0))
    points["magnify"] = float(magnify)
    return points


def plot_robot_3d(ax, nominal, calibrated, q, method: str, magnify: float | None = None):
    """3-D drawing of the nominal robot at leg readings ``q`` and the calibration's corrections (a 3-D Axes).

    The nominal robot is drawn in grey; a red arrow from each joint centre
    shows where the calibrated robot puts it (``A_i``, and the S-joint centre
    reached by the direct kinematics at the same readings), magnified by the
    factor in the title and the legend; the calibrated platform and base are
    the dashed red outlines through the arrow tips. Joint numbers are set
    outside the outlines so that they do not cover each other or the legs.
    """
    d = robot_drawing(nominal, calibrated, q, magnify)
    (A0, P0), (A1, P1), m = d["nominal"], d["calibrated"], d["magnify"]
    grey, red = "0.45", "tab:red"
    for i in range(len(A0)):
        ax.plot(*np.c_[A0[i], P0[i]], color=grey, linewidth=1.2, label="nominal robot" if i == 0 else None)
    for ring, style in ((A0, dict(color=grey, linewidth=1.0)), (P0, dict(color=grey, linewidth=1.6)),
                        (A1, dict(color=red, linewidth=0.9, linestyle="--")),
                        (P1, dict(color=red, linewidth=0.9, linestyle="--"))):
        ax.plot(*np.r_[ring, ring[:1]].T, **style)
    ax.scatter(*np.r_[A0, P0].T, color=grey, s=14, depthshade=False)
    tails, arrows = np.r_[A0, P0], np.r_[A1 - A0, P1 - P0]
    ax.quiver(*tails.T, *arrows.T, color=red, linewidth=1.8, arrow_length_ratio=0.3,
              label=f"calibrated − nominal joint centre, ×{m:g} (1 mm is drawn {m:g} mm long)")
    ax.plot([], [], color=red, linestyle="--", linewidth=0.9, label=f"calibrated base and platform, ×{m:g}")
    size = float(np.ptp(np.r_[A0, P0], axis=0).max())
    for points, prefix, dz in ((A0, "A", -0.04), (P0, "B", 0.04)):
        centre = points.mean(axis=0)
        for i, p in enumerate(points):
            out = p - centre
            out[2] = 0.0
            out = out / max(np.linalg.norm(out), 1e-12)
            ax.text(*(p + 0.09 * size * out + [0, 0, dz * size]), f"{prefix}{i + 1}", fontsize=7, color="0.25",
                    ha="center", va="center")
    pts = np.r_[A0, P0, A1, P1]
    centre, half = pts.mean(axis=0), 0.6 * np.ptp(pts, axis=0).max()
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"Nominal robot and the calibration's corrections, drawn ×{m:g}\n{method}, {plain(nominal.name)}",
                 fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    return ax
