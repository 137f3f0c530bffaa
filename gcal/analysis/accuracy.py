"""Positioning accuracy of a robot model on held-out configurations (what calibration is for).

For each held-out configuration the model predicts the pose from the leg
readings (direct kinematic model) and is compared with the measured position
and, where measured, orientation.

Measured by an instrument in its own frame, the prediction is carried into
that frame first: for the calibrated model with the estimated frames, for
the nominal model with its best rigid registration to the training rows
(what a user does first with a tracker), so that "before" is the error of
the geometry and not of where the tracker stands.
"""
from dataclasses import dataclass

import numpy as np

from gcal.io.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.estimation.frame import registration
from gcal.model.kinematics import direct_kinematics
from gcal.model.lie import Frames, logmap, quaternion_to_matrix
from gcal.model.robot import Robot


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of an error norm over configurations (m or rad)."""

    mean: float
    rms: float
    max: float

    @classmethod
    def of(cls, e: np.ndarray) -> "ErrorStats":
        return cls(float(np.mean(e)), float(np.sqrt(np.mean(e**2))), float(np.max(e)))


@dataclass(frozen=True)
class Accuracy:
    """Errors of one model on the held-out configurations."""

    robot: str
    n: int                                  # held-out configurations with a measured position
    position: ErrorStats                    # ‖p_predicted − p_measured‖, m
    orientation: ErrorStats | None          # ‖Log(R_measuredᵀ R_predicted)‖, rad (full-pose rows only)
    position_errors: np.ndarray             # (n,) per configuration, m
    predicted_positions: np.ndarray         # (n, 3), in the measurement frame
    registered: bool = False                # True: the model was rigidly registered to the measurements first


def holdout_split(n: int, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random ``(train, test)`` row indices with ``round(fraction·n)`` test rows."""
    if not (0.0 <= fraction < 1.0):
        raise GcalInputError(f"--holdout must be a fraction in [0, 1), got {fraction!r}")
    n_test = int(round(fraction * n))
    perm = rng.permutation(n)
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


def accuracy(robot: Robot, campaign: Campaign, frames: Frames | None = None, registered: bool = False) -> Accuracy:
    """Pose errors of ``robot`` on the rows of ``campaign`` that have a measured position.

    ``frames``: the measurements are in an instrument frame, of a target:
    they are compared with ``instrument_T_base·T_k·ee_T_target`` (position:
    its origin). ``registered`` only labels the result (the frames are a
    registration of ``robot``).
    """
    rows = np.flatnonzero(campaign.has_position & (campaign.lock_set < 0))
    if rows.size == 0:
        raise GcalInputError("accuracy needs held-out configurations with a measured position (px, py, pz)")
    R, t, ok = direct_kinematics(campaign.q[rows], robot)
    if not ok.all():
        raise GcalInputError(f"the direct kinematic model of {robot.name!r} found no pose for "
                             f"{int((~ok).sum())} held-out configurations")
    pose = campaign.has_pose[rows]
    if frames is not None:
        R_I, t_I = frames.instrument_R_base, frames.instrument_t_base
        R, t = R_I @ R @ frames.ee_R_target, (R @ frames.ee_t_target + t) @ R_I.T + t_I
    e_pos = np.linalg.norm(t - campaign.position[rows], axis=1)
    e_rot = None
    if pose.any():
        Rm = quaternion_to_matrix(campaign.orientation[rows][pose])
        e_rot = ErrorStats.of(np.linalg.norm(logmap(np.swapaxes(Rm, -1, -2) @ R[pose]), axis=1))
    return Accuracy(robot.name, int(rows.size), ErrorStats.of(e_pos), e_rot, e_pos, t, registered)


def registered_accuracy(robot: Robot, train: Campaign, held_out: Campaign, target: bool = False) -> Accuracy:
    """Errors of ``robot`` on ``held_out`` after its best rigid registration to the ``train`` rows.

    The registration (:func:`gcal.estimation.frame.registration`) is of the positions,
    or with ``target`` of the full poses, giving the target frame too.
    """
    frames = registration(robot, train, target=target, what="registration of the nominal robot")
    return accuracy(robot, held_out, frames, registered=True)
