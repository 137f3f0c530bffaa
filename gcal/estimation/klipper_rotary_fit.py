"""Klipper's rotary delta model nearest to a gcal rotary delta over its printable disc (``gcal export --format
klipper`` of a rotary delta robot file; docs/klipper.md, "4. Export to Klipper").

Klipper's model (:mod:`gcal.model.klipper_rotary`) has 14 numbers: the shoulders' radius and height, and per arm
its angle, upper and lower arm lengths and endstop. The tool is put on the bed at the points of
:func:`gcal.estimation.klipper_fit.disc_grid`; the full model gives the crank readings there (with the
effector's tilt, if its parallelograms are not exact); Klipper's model is fitted to the tool's bed-frame
position at those readings, all three coordinates, by Levenberg-Marquardt on a central-difference Jacobian
(14 columns; the model is a few closed forms). What it leaves in height is what a bed mesh must absorb.
"""
from dataclasses import dataclass

import numpy as np

from gcal.estimation.klipper_fit import disc_grid
from gcal.model.klipper_delta import Unreachable
from gcal.model.klipper_rotary import KlipperRotaryDelta

NAMES = ("shoulder_radius", "shoulder_height", "angle_a", "angle_b", "angle_c", "upper_arm_a", "upper_arm_b",
         "upper_arm_c", "lower_arm_a", "lower_arm_b", "lower_arm_c", "endstop_a", "endstop_b", "endstop_c")
STEP = 1e-6            # mm or degrees: central differences, truncation ~1e-12 and rounding ~1e-10 of a 400 mm model
MAX_ITERATIONS = 100
STOP = 1e-12           # mm: the fit stops when a step moves no number by more than this


@dataclass(frozen=True)
class RotaryProjection:
    """Klipper's rotary model nearest to a rotary delta over its printable disc, and what it leaves."""

    model: KlipperRotaryDelta
    converged: bool
    n_points: int                 # tool points on the bed the projection used
    height_error_max: float       # mm: the largest |height error| on the bed within print_radius
    height_error_rms: float       # mm
    xy_error_max: float           # mm: the largest horizontal position error


def model_of(p, step_angles) -> KlipperRotaryDelta:
    """Klipper's rotary model of the 14 numbers ``p`` in the order of :data:`NAMES`."""
    return KlipperRotaryDelta(float(p[0]), float(p[1]), tuple(p[2:5]), tuple(p[5:8]), tuple(p[8:11]),
                              tuple(p[11:14]), tuple(step_angles))


def rotary_start(robot) -> np.ndarray:
    """Klipper's numbers read off ``robot`` (a :class:`~gcal.model.rotary_delta.RotaryDelta`) as if every
    parallelogram were exact: each arm one virtual rod from its shoulder moved in by the effector joints, mm."""
    axes, origin = robot.bed_frame()
    shoulder = (robot.shoulder_points + robot.crank_joints.mean(axis=1) - robot.effector_joints.mean(axis=1)
                - origin) @ axes * 1e3
    angles = np.degrees(np.arctan2(shoulder[:, 1], shoulder[:, 0])) % 360.0
    radius, height = np.mean(np.linalg.norm(shoulder[:, :2], axis=1)), np.mean(shoulder[:, 2])
    upper, lower = robot.crank_radii * 1e3, robot.rod_lengths.mean(axis=1) * 1e3
    out = radius + upper * np.cos(robot.offsets)              # the elbow at the endstop angle, in its arm's plane
    if np.any(lower <= out):
        raise Unreachable(f"robot {robot.name!r}: its lower arms cannot reach the z axis from the endstops")
    endstops = height + upper * np.sin(robot.offsets) - np.sqrt(lower ** 2 - out ** 2)
    return np.concatenate([[radius, height], angles, upper, lower, endstops])


def project_rotary_to_klipper(robot, rings: int = 8) -> RotaryProjection:
    """Fit Klipper's rotary model to ``robot``'s tool positions on its bed over ``print_radius`` (module docstring)."""
    axes, origin = robot.bed_frame()
    xy = disc_grid(robot.print_radius, rings)
    bed = np.column_stack([xy, np.zeros(len(xy))])
    q, _ = robot.readings_at(origin + bed @ axes.T)
    steps = np.ones(3) if robot.step_angles is None else np.asarray(robot.step_angles, dtype=float)
    stable, target = -q / steps, (bed * 1e3).ravel()          # the reading is the turn up from the endstop

    def residual(p):
        return model_of(p, steps).position(stable).ravel() - target

    p, converged = _levenberg_marquardt(residual, rotary_start(robot))
    err = (residual(p)).reshape(-1, 3)
    return RotaryProjection(model=model_of(p, steps), converged=converged, n_points=len(xy),
                            height_error_max=float(np.max(np.abs(err[:, 2]))),
                            height_error_rms=float(np.sqrt(np.mean(err[:, 2] ** 2))),
                            xy_error_max=float(np.max(np.linalg.norm(err[:, :2], axis=1))))


def _levenberg_marquardt(residual, p):
    """``(p, converged)``: least squares of ``residual`` from ``p``; a step that leaves the model's reach is
    refused like one that raises the cost."""
    r, damping = residual(p), 1e-3
    for _ in range(MAX_ITERATIONS):
        J = np.column_stack([(residual(p + STEP * e) - residual(p - STEP * e)) / (2 * STEP) for e in np.eye(len(p))])
        normal, grad = J.T @ J, J.T @ r
        while damping < 1e12:
            step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -grad)
            try:
                r_new = residual(p + step)
            except Unreachable:
                damping *= 10.0
                continue
            if r_new @ r_new <= r @ r:
                break
            damping *= 10.0
        else:
            return p, False
        p, r, damping = p + step, r_new, max(damping / 10.0, 1e-12)
        if np.max(np.abs(step)) < STOP:
            return p, True
    return p, False
