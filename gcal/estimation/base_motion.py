"""How far a calibration moved the robot's base as a whole: the check that the measurements are in its frame.

With ``--frame base`` the measured positions define the base frame, so every
base joint coordinate is free. Measurements taken in another frame (a laser
tracker metres away) are then absorbed by the base joints: the calibration
converges, the residuals agree with the noise, and the calibrated base sits
where the instrument's frame is. Genuine joint errors are millimetres; they
do not carry the base as a rigid body by a sizeable fraction of its span.

:func:`base_motion` finds the rigid motion (Kabsch) that best carries the
nominal base joints onto the calibrated ones; :func:`frame_advice` turns a
motion that moves some base joint by more than :data:`MAX_BASE_MOTION` of the
base's span into the reason the result is not to be trusted.
"""
import math
from dataclasses import dataclass

import numpy as np

from gcal.estimation.frame import register_points
from gcal.model.lie import logmap
from gcal.model.robot import Robot

# Fraction of the base's span (largest distance between two base joints) a base joint may move
# under the best-fit rigid motion. Joint errors of millimetres move it by millimetres; 10 % of a
# metre-sized base is far beyond any plausible nominal error and well inside any instrument placement
# that keeps the robot in view (docs/laser-tracker.md).
MAX_BASE_MOTION = 0.1


@dataclass(frozen=True)
class BaseMotion:
    """The rigid motion ``nominal → calibrated`` of the base joints: ``R·A_nominal + t ≈ A_calibrated``."""

    rotation: np.ndarray      # (3, 3)
    translation: np.ndarray   # (3,) m: where the base frame's origin goes
    largest: float            # m: the largest displacement of a base joint under the motion
    span: float               # m: the largest distance between two nominal base joints

    @property
    def angle(self) -> float:
        """Rotation angle of the motion, rad."""
        return float(np.linalg.norm(logmap(self.rotation)))


def base_motion(nominal: Robot, calibrated: Robot) -> BaseMotion:
    """The best-fit rigid motion carrying ``nominal.base`` onto ``calibrated.base`` (see :class:`BaseMotion`)."""
    A, B = np.asarray(nominal.base, dtype=float), np.asarray(calibrated.base, dtype=float)
    R, t = register_points(A, B, what="base motion")
    largest = float(np.max(np.linalg.norm(A @ R.T + t - A, axis=1)))
    span = float(np.max(np.linalg.norm(A[:, None] - A[None], axis=-1)))
    return BaseMotion(R, t, largest, span)


def frame_advice(result) -> str | None:
    """Why a calibration with ``--frame base`` is not to be trusted because of its base's motion, or None.

    ``result``: :class:`gcal.estimation.calibration.CalibrationResult`. Only a calibration
    without an estimated instrument frame is checked (with one, the frame
    takes up the motion).
    """
    if result.measurement_frame is not None or not np.all(np.isfinite(result.robot.base)):
        return None         # a frame takes up the motion; a non-finite estimate is judged by its status
    motion = base_motion(result.nominal, result.robot)
    if motion.largest <= MAX_BASE_MOTION * motion.span:
        return None
    return (f"the measurements look like they are in another frame (the base would move "
            f"{np.linalg.norm(motion.translation):.3g} m and turn {math.degrees(motion.angle):.3g}°): "
            "use --frame estimate")
