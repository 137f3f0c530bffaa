"""Workspace poses of a robot: sampled around its home pose, kept when reachable and well conditioned.

The workspace comes from the robot file alone: poses are drawn around
:func:`gcal.model.kinematics.home_pose` (the platform centroid above the base
centroid, level, the mean leg mid-range) and kept only when every leg is
inside ``robot.leg_length`` and the leg Jacobian ``dl/dξ`` ``(L, 6)`` is well
conditioned. Poses are batches ``world_R_ee``
``(n, 3, 3)``, ``world_t_ee`` ``(n, 3)``; metres and radians. Every function
takes its ``np.random.Generator``.
"""
import math
from dataclasses import dataclass

import numpy as np

from gcal.model import kinematics
from gcal.errors import GcalInputError
from gcal.factors.encoders import predict_ujoint_angles
from gcal.factors.rod_frame import lay_rod, robot_rod_frame
from gcal.model.lie import base_frame, expmap, rot_x, rot_y, wrap_angle
from gcal.model.delta import paired_pose
from gcal.model.robot import Robot

_MAX_DRAWS_PER_POSE = 200   # give up when fewer than 1 in 200 candidates is accepted
_MIN_BATCH = 256
MIN_TRANSMISSION = 0.2   # |∂closure/∂s| (per metre of crank travel for a crank): below it the leg is near-serial-singular


@dataclass(frozen=True)
class Workspace:
    """Sampled workspace around the home pose (:func:`gcal.model.kinematics.home_pose`)."""

    translation: tuple[float, float, float] = (0.15, 0.15, 0.12)  # half-ranges of x, y, z about home, m
    rotation: float = math.radians(20)   # half-range of each of roll, pitch, yaw about home, rad
    max_condition: float = 60.0          # reject poses whose dl/dξ has a larger 2-norm condition number

    def __post_init__(self):
        half = tuple(float(x) for x in np.ravel(self.translation))
        if len(half) != 3 or not all(math.isfinite(x) and x >= 0 for x in half):
            raise GcalInputError(f"workspace 'translation' must be 3 non-negative half-ranges in metres, "
                                 f"got {self.translation!r}")
        object.__setattr__(self, "translation", half)
        if not (math.isfinite(self.rotation) and 0 <= self.rotation < math.pi / 2):
            raise GcalInputError(f"workspace 'rotation' must be a half-range in [0, π/2) rad, got {self.rotation!r}")
        if not (self.max_condition > 1):   # also rejects NaN
            raise GcalInputError(f"workspace 'max_condition' must be a number > 1, got {self.max_condition!r}")

    def describe(self) -> str:
        """One line for reports."""
        x, y, z = (f"±{1e3 * h:g} mm" for h in self.translation)
        return (f"{x} x, {y} y, {z} z, ±{math.degrees(self.rotation):g}° roll/pitch/yaw about home, "
                f"leg Jacobian condition < {self.max_condition:g}")


# --- sampling ---------------------------------------------------------------

def sample_poses(robot: Robot, n: int, rng: np.random.Generator, workspace: Workspace = Workspace()):
    """``n`` accepted poses drawn uniformly in the workspace box and angle ranges.

    Returns ``(world_R_ee (n, 3, 3), world_t_ee (n, 3))``. Orientations are
    ``R_home·Rz(yaw)·Ry(pitch)·Rx(roll)`` (GTSAM's ``Rot3.Ypr`` order). A robot whose actuators drive two
    rods each (a delta) has three degrees of freedom: the position is drawn in the box, and the orientation
    is the one its paired rods give (:func:`gcal.model.delta.paired_pose`).
    """
    n = check_count(n, "n")
    R_home, t_home = kinematics.home_pose(robot)
    half = np.array(workspace.translation)

    def draw(m):
        if robot.leg_type.rods_per_actuator == 2:   # a delta: the tool point is free, the rods set the rotation
            t = t_home + rng.uniform(-half, half, (m, 3))
            return paired_pose(robot, t)[0], t
        return _orientations(R_home, m, rng, workspace.rotation), t_home + rng.uniform(-half, half, (m, 3))

    return _rejection_sample(robot, n, draw, workspace, "sample_poses")


def sample_locked_ujoint(robot: Robot, leg: int, n: int, rng: np.random.Generator,
                         workspace: Workspace = Workspace(), play: float = 0.0):
    """``n`` poses in which U-joint ``leg`` (1-based) keeps one direction (§4.4).

    The direction ``d`` of leg ``leg`` is taken from one pose of
    :func:`sample_poses`; the platform orientation (same angle ranges about
    home) and the leg length (uniform in ``robot.leg_length``) vary, with
    ``B_world = A + l·d``. ``play`` (rad): the locked joint's play, added to
    each pose's U-joint angles ``θ1, θ2`` as ``N(0, play²)`` (what the locked
    U-joint factor's noise model assumes). Returns
    ``(world_R_ee (n, 3, 3), world_t_ee (n, 3))``.
    """
    n = check_count(n, "n")
    if not robot.leg_type.fixed_base_joint:
        return _sample_moving_lock(robot, "U", leg, n, rng, workspace, play)
    a, b, R0, _, theta_ref = _reference_leg(robot, leg, rng, workspace)
    R_home, _ = kinematics.home_pose(robot)

    def draw(m):
        R = _orientations(R_home, m, rng, workspace.rotation)
        length = rng.uniform(*robot.leg_length, m)
        theta = theta_ref + (rng.normal(0.0, play, (m, 2)) if play > 0 else np.zeros((m, 2)))
        d = (R0 @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1]))[:, :, 2]     # d0 = Rx(θ1)·Ry(θ2)·e_z
        return R, a + length[:, None] * d - R @ b

    return _rejection_sample(robot, n, draw, workspace, f"sample_locked_ujoint(leg={leg})")


def sample_locked_sjoint(robot: Robot, leg: int, n: int, rng: np.random.Generator,
                         workspace: Workspace = Workspace(), play: float = 0.0):
    """``n`` poses in which S-joint ``leg`` (1-based) is locked (§4.4).

    The platform turns rigidly with leg ``leg`` about ``A_leg``: ``R_legᵀ·R_k``
    is the same for all poses, ``R_leg = R_0·Rx(θ1)·Ry(θ2)`` (docs/model.md). The
    angles are drawn about those of one pose of :func:`sample_poses`, the leg
    length uniformly in ``robot.leg_length``. ``play`` (rad): the locked
    joint's play, ``R_legᵀ·R_k = leg_R_ee·Exp(ν)`` with ``ν ~ N(0, play²·I)``
    (what the locked S-joint factor's noise model assumes). Returns
    ``(world_R_ee (n, 3, 3), world_t_ee (n, 3))``.
    """
    n = check_count(n, "n")
    if not robot.leg_type.fixed_base_joint:
        return _sample_moving_lock(robot, "S", leg, n, rng, workspace, play)
    a, b, R0, R_ref, theta_ref = _reference_leg(robot, leg, rng, workspace)
    leg_R_ee = (R0 @ rot_x(theta_ref[0]) @ rot_y(theta_ref[1])).T @ R_ref[0]   # R_legᵀ·R_k, fixed by the lock
    # The leg's angles get the workspace's angle range. (Tied to the translation box
    # instead, ±4.8°, the S-joint set was so weakly excited that its rank gap fell below 8 decades.)
    spread = workspace.rotation

    def draw(m):
        theta = theta_ref + rng.uniform(-spread, spread, (m, 2))
        R_leg = R0 @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1])
        length = rng.uniform(*robot.leg_length, m)
        R = R_leg @ leg_R_ee
        if play > 0:
            R = R @ expmap(rng.normal(0.0, play, (m, 3)))
        return R, a + length[:, None] * R_leg[:, :, 2] - R @ b

    return _rejection_sample(robot, n, draw, workspace, f"sample_locked_sjoint(leg={leg})")


def _sample_moving_lock(robot: Robot, kind: str, leg: int, n: int, rng, workspace: Workspace, play: float):
    """:func:`sample_locked_ujoint` (``kind`` "U") or :func:`sample_locked_sjoint` ("S") for legs whose
    U-joint the actuator moves: the actuated coordinate ``s`` is drawn in ``robot.leg_length`` and the rod
    laid from the joint's centre ``A(s)`` in the joint's frame ``M(q)·R_0`` (:mod:`gcal.factors.rod_frame`),
    ``T·B = A(s) + ℓ·M·R_0·Rx(θ1)·Ry(θ2)·e_z``. A pose whose closure's branch gives another ``s`` (the leg
    would be the other assembly) is dropped.
    """
    i, legs = check_leg(leg, robot) - 1, robot.leg_type
    R_ref, t_ref = sample_poses(robot, 1, rng, workspace)
    theta_ref, leg_R_ref = robot_rod_frame(robot, R_ref, t_ref, i)
    leg_R_ee = leg_R_ref[0].T @ R_ref[0]                # R_legᵀ·R_k, fixed by an S-joint's lock
    A0, x, b = robot.base[i:i + 1], robot.leg_parameters[i:i + 1], robot.platform[i]
    R_home, _ = kinematics.home_pose(robot)

    def draw(m):
        s = rng.uniform(*robot.leg_length, m)
        if kind == "U":
            R = _orientations(R_home, m, rng, workspace.rotation)
            theta = theta_ref + (rng.normal(0.0, play, (m, 2)) if play > 0 else np.zeros((m, 2)))
        else:
            theta = theta_ref + rng.uniform(-workspace.rotation, workspace.rotation, (m, 2))
        p, R_leg = lay_rod(robot, i, s, theta)
        if kind == "S":
            R = R_leg @ leg_R_ee
            if play > 0:
                R = R @ expmap(rng.normal(0.0, play, (m, 3)))
        back = legs.stroke(A0, x, p[:, None])[:, 0] - s
        t = p - R @ b
        t[~(np.abs(wrap_angle(back) if legs.angular else back) < BRANCH_TOLERANCE)] = np.nan   # other branch
        return R, t

    return _rejection_sample(robot, n, draw, workspace, f"sample_locked_{kind.lower()}joint(leg={leg})")


BRANCH_TOLERANCE = 1e-9   # m or rad: the inverse kinematics gives s back to rounding (~1e-15) on its own branch


def _reference_leg(robot: Robot, leg: int, rng: np.random.Generator, workspace: Workspace):
    """Leg ``leg`` (1-based) at one pose of :func:`sample_poses`, the reference of a lock set.

    Returns ``(A (3,), B (3,), R_0 (3, 3), world_R_ee (1, 3, 3), [θ1, θ2] (2,))``.
    """
    i = check_leg(leg, robot) - 1
    R_ref, t_ref = sample_poses(robot, 1, rng, workspace)
    a, b = robot.base[i], robot.platform[i]
    R0, _ = base_frame(robot.base)
    return a, b, R0, R_ref, predict_ujoint_angles(R_ref, t_ref, a, b, R0)[0]


def _orientations(R_home, m, rng, half_angle):
    """``(m, 3, 3)``: ``R_home·Rz(yaw)·Ry(pitch)·Rx(roll)``, each angle uniform in ±``half_angle``."""
    roll, pitch, yaw = rng.uniform(-half_angle, half_angle, (3, m))
    return R_home @ expmap(yaw[:, None] * np.array([0.0, 0.0, 1.0])) @ rot_y(pitch) @ rot_x(roll)


def _accepted(robot: Robot, world_R_ee, world_t_ee, workspace: Workspace) -> np.ndarray:
    """``(n,)`` bool: every leg inside ``robot.leg_length`` and ``cond(dl/dξ) < max_condition``.

    Leg types other than ``ups`` also need every leg closed and its transmission (:meth:`LegType.transmission`)
    at least :data:`MIN_TRANSMISSION`: away from the serial singularity, where the reading stops moving.
    """
    if robot.architecture != "ups":
        return _closures_accepted(robot, world_R_ee, world_t_ee, workspace)
    lengths = kinematics.leg_lengths(world_R_ee, world_t_ee, robot)
    lo, hi = robot.leg_length
    ok = np.all((lengths >= lo) & (lengths <= hi), axis=1)
    return ok & _well_conditioned(kinematics.leg_jacobian(world_R_ee, world_t_ee, robot), workspace)


def _well_conditioned(J, workspace: Workspace) -> np.ndarray:
    eig = np.linalg.eigvalsh(J.transpose(0, 2, 1) @ J)    # σ² of J, ascending: cheaper than an SVD
    with np.errstate(divide="ignore", invalid="ignore"):   # a singular pose gives inf/NaN: rejected below
        cond = np.sqrt(eig[:, -1] / eig[:, 0])
    return (eig[:, 0] > 0) & (cond < workspace.max_condition)


def _closures_accepted(robot: Robot, world_R_ee, world_t_ee, workspace: Workspace) -> np.ndarray:
    s = kinematics.strokes(world_R_ee, world_t_ee, robot)
    ok = np.all(kinematics.in_reach(s, robot) <= 0, axis=1)           # NaN (a leg that cannot close): False
    rows = np.flatnonzero(ok)
    R, t = world_R_ee[rows], world_t_ee[rows]
    p = kinematics.platform_points(R, t, robot.platform)
    moving = robot.leg_type.transmission(robot.base, robot.leg_parameters, s[rows], p)
    J = kinematics.leg_jacobian(R, t, robot)
    if robot.leg_type.rods_per_actuator == 2:   # a delta: its three readings against the tool's translation
        J = J[:, 0::2, 3:]
    ok[rows] = np.all(moving >= MIN_TRANSMISSION, axis=1) & _well_conditioned(J, workspace)
    return ok


def _rejection_sample(robot, n, draw, workspace, what):
    """Call ``draw(m) -> (R, t)`` in batches until ``n`` candidates pass :func:`_accepted`."""
    max_draws = _MAX_DRAWS_PER_POSE * n
    R_parts, t_parts, kept, drawn = [], [], 0, 0
    while kept < n:
        if drawn >= max_draws:
            raise GcalInputError(
                f"{what}: only {kept} of {n} configurations of robot {robot.name!r} accepted in {drawn} draws; "
                f"the workspace ({workspace.describe()}) barely fits leg lengths "
                f"[{robot.leg_length[0]:g}, {robot.leg_length[1]:g}] m; narrow the workspace or raise max_condition")
        rate = (kept + 1) / (drawn + 2)   # Laplace estimate: sizes the next batch, never zero
        m = min(max_draws - drawn, max(_MIN_BATCH, math.ceil(1.2 * (n - kept) / rate)))
        R, t = draw(m)
        ok = _accepted(robot, R, t, workspace)
        R_parts.append(R[ok])
        t_parts.append(t[ok])
        kept += int(ok.sum())
        drawn += m
    return np.concatenate(R_parts)[:n], np.concatenate(t_parts)[:n]


# --- argument checks ----------------------------------------------------------

def check_count(n, what: str) -> int:
    """``n`` as an int ``>= 1`` (a count of configurations); :class:`GcalInputError` naming ``what`` otherwise."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise GcalInputError(f"{what!r} must be an integer >= 1, got {n!r}")
    return int(n)


def check_leg(leg, robot: Robot) -> int:
    """``leg`` as an int in ``1…robot.n_legs``; :class:`GcalInputError` otherwise."""
    if isinstance(leg, bool) or not isinstance(leg, (int, np.integer)) or not 1 <= leg <= robot.n_legs:
        raise GcalInputError(f"'leg' must be an integer in 1…{robot.n_legs}, got {leg!r}")
    return int(leg)
