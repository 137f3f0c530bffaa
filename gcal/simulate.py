"""Synthetic campaigns: sampled workspace poses, perturbed robots, simulated measurements.

Spec §4 ("Simulation finds its workspace from the robot file alone"): poses
are drawn around :func:`gcal.kinematics.home_pose` and kept only when every
leg is inside ``robot.leg_length`` and the leg Jacobian is well conditioned.
Poses are batches ``world_R_ee`` ``(n, 3, 3)``, ``world_t_ee`` ``(n, 3)``;
metres and radians. Every function takes its ``np.random.Generator``.
"""
import math
from dataclasses import dataclass

import numpy as np

from gcal import kinematics
from gcal.campaign import Campaign, parse_lock_label, validate_locks
from gcal.errors import GcalInputError
from gcal.factors.encoders import predict_ujoint_angles
from gcal.factors.pose import matrix_to_quaternion
from gcal.factors.registry import with_field
from gcal.lie import Frames, base_frame, expmap, rot_x, rot_y
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.parameters import N_LEGS, Layout, is_angle
from gcal.robot import Robot

_MAX_DRAWS_PER_POSE = 200   # give up when fewer than 1 in 200 candidates is accepted
_MIN_BATCH = 256


@dataclass(frozen=True)
class Workspace:
    """Sampled workspace around the home pose (:func:`gcal.kinematics.home_pose`)."""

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
    ``R_home·Rz(yaw)·Ry(pitch)·Rx(roll)`` (GTSAM's ``Rot3.Ypr`` order).
    """
    n = _check_count(n, "n")
    R_home, t_home = kinematics.home_pose(robot)
    half = np.array(workspace.translation)

    def draw(m):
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
    i, n = _check_leg(leg) - 1, _check_count(n, "n")
    R_ref, t_ref = sample_poses(robot, 1, rng, workspace)
    a, b = robot.base[i], robot.platform[i]
    R0, _ = base_frame(robot.base)
    theta_ref = predict_ujoint_angles(R_ref, t_ref, a, b, R0)[0]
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
    i, n = _check_leg(leg) - 1, _check_count(n, "n")
    R_ref, t_ref = sample_poses(robot, 1, rng, workspace)
    a, b = robot.base[i], robot.platform[i]
    R0, _ = base_frame(robot.base)
    theta_ref = predict_ujoint_angles(R_ref, t_ref, a, b, R0)[0]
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


def _orientations(R_home, m, rng, half_angle):
    """``(m, 3, 3)``: ``R_home·Rz(yaw)·Ry(pitch)·Rx(roll)``, each angle uniform in ±``half_angle``."""
    roll, pitch, yaw = rng.uniform(-half_angle, half_angle, (3, m))
    return R_home @ expmap(yaw[:, None] * np.array([0.0, 0.0, 1.0])) @ rot_y(pitch) @ rot_x(roll)


def _accepted(robot: Robot, world_R_ee, world_t_ee, workspace: Workspace) -> np.ndarray:
    """``(n,)`` bool: every leg inside ``robot.leg_length`` and ``cond(dl/dξ) < max_condition``."""
    lengths = kinematics.leg_lengths(world_R_ee, world_t_ee, robot)
    lo, hi = robot.leg_length
    ok = np.all((lengths >= lo) & (lengths <= hi), axis=1)
    J = kinematics.leg_jacobian(world_R_ee, world_t_ee, robot)
    eig = np.linalg.eigvalsh(J.transpose(0, 2, 1) @ J)    # σ² of J, ascending: cheaper than an SVD
    with np.errstate(divide="ignore", invalid="ignore"):   # a singular pose gives inf/NaN: rejected below
        cond = np.sqrt(eig[:, -1] / eig[:, 0])
    return ok & (eig[:, 0] > 0) & (cond < workspace.max_condition)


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


# --- true robot and measurements --------------------------------------------

def perturb_robot(robot: Robot, layout: Layout, names, rng: np.random.Generator,
                  length_sigma: float = 1e-3, angle_sigma: float = 1e-3, name: str | None = None) -> Robot:
    """A "true" robot: ``robot`` plus ``N(0, σ)`` on the parameters ``names`` only.

    ``gamma`` and the encoder offsets ``t<j>off<i>`` get ``angle_sigma`` (rad),
    all other names ``length_sigma`` (m). ``name`` defaults to
    ``"<robot.name>-truth"``.
    """
    names = tuple(names)
    if len(set(names)) != len(names):
        raise GcalInputError("perturb_robot: a parameter name is listed twice")
    for label, sigma in (("length_sigma", length_sigma), ("angle_sigma", angle_sigma)):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise GcalInputError(f"perturb_robot: {label!r} must be a non-negative number, got {sigma!r}")
    idx = layout.indices(names)   # unknown names raise here
    angle = np.array([is_angle(p) for p in names], dtype=bool)
    g = robot.vector(layout)
    g[idx] += rng.normal(0.0, 1.0, len(idx)) * np.where(angle, angle_sigma, length_sigma)
    return robot.with_vector(layout, g, name=f"{robot.name}-truth" if name is None else name)


def measure(robot: Robot, spec: MethodSpec, world_R_ee, world_t_ee, rng: np.random.Generator | None = None,
            noise: Noise | None = None, lock=None, lock_set=None, frames: Frames | None = None) -> Campaign:
    """The campaign that method ``spec`` measures at the given poses of ``robot`` (the truth).

    Leg readings ``q`` always; then ``pose``: position and orientation;
    ``position``: position; ``inclinometers``: ``α`` with ``robot.gamma``;
    ``encoders``: the angles ``spec.encoders`` plus ``robot.encoder_offsets``;
    ``locked``: only the ``lock`` labels ``(n,)`` (e.g. ``"U3"``) and ``lock_set``
    ids ``(n,)``, which may also be given for the other methods. With ``noise``
    (needs ``rng``): ``N(0, noise.q)`` on ``q``, ``N(0, noise.position)`` on
    positions, ``R·Exp(ν)`` with ``ν ~ N(0, noise.orientation²·I)`` on
    orientations, ``N(0, noise.angle)`` on inclinometer and encoder angles.
    Quaternions are ``(w, x, y, z)`` with ``w ≥ 0``.
    ``frames``: positions and poses as an instrument in its own frame measures
    them (:class:`gcal.frame.Frames`): the pose ``instrument_T_base·T_k·ee_T_target``
    of the target, and its origin as the position; the noise is added in the
    instrument frame. Default: in ``F_-1``, of ``F_E``.
    """
    R, t = _check_poses(world_R_ee, world_t_ee)
    n = R.shape[0]
    if noise is not None and rng is None:
        raise GcalInputError("measure: noise needs a random generator 'rng'")
    q = kinematics.readings(R, t, robot)
    q = q if noise is None else q + rng.normal(0.0, noise.q, q.shape)
    fields = {}
    for m in with_field():     # in column order: the noise is drawn in the same order every time
        if m.fills(spec):
            which = m.spec_mask(spec, n, q.shape[1])
            fields[m.field] = m.simulate(robot, R, t, which, rng, noise, frames, spec)
    if spec.method == "locked" and lock is None:
        raise GcalInputError("measure: method 'locked' needs the 'lock' labels and 'lock_set' ids of the rows")
    locks = _check_locks(lock, lock_set, n) if lock is not None or lock_set is not None else (None, None)
    campaign = Campaign(q=q, measurements=fields, lock=locks[0], lock_set=locks[1])
    validate_locks(campaign, "measure")
    return campaign


def simulate_campaign(robot: Robot, spec: MethodSpec, n_configs: int, rng: np.random.Generator,
                      noise: Noise | None = None, workspace: Workspace = Workspace(), frames: Frames | None = None):
    """Sample ``n_configs`` configurations of ``robot`` (the truth) and measure them (see :func:`measure`).

    ``locked``: the configurations are split as evenly as possible over one
    lock set per label of ``spec.locked`` (set ids 0, 1, …), each sampled with
    :func:`sample_locked_ujoint` or :func:`sample_locked_sjoint`, with the
    play ``noise.lock`` when there is noise (none without). Other
    methods: :func:`sample_poses`. Returns ``(campaign, world_R_ee (n, 3, 3),
    world_t_ee (n, 3))``, the true poses.
    """
    n_configs = _check_count(n_configs, "n_configs")
    if spec.method != "locked":
        R, t = sample_poses(robot, n_configs, rng, workspace)
        return measure(robot, spec, R, t, rng, noise, frames=frames), R, t
    n_sets = len(spec.locked)
    if n_configs < 2 * n_sets:
        raise GcalInputError(f"n_configs must be at least {2 * n_sets} for {n_sets} lock set(s) "
                             f"(two configurations each), got {n_configs}")
    sizes = [n_configs // n_sets + (s < n_configs % n_sets) for s in range(n_sets)]
    R_parts, t_parts, lock, lock_set = [], [], [], []
    for s, (label, size) in enumerate(zip(spec.locked, sizes)):
        kind, leg = parse_lock_label(label)
        sampler = sample_locked_ujoint if kind == "U" else sample_locked_sjoint
        R, t = sampler(robot, leg, size, rng, workspace, play=0.0 if noise is None else noise.lock)
        R_parts.append(R)
        t_parts.append(t)
        lock += [f"{kind}{leg}"] * size
        lock_set += [s] * size
    R, t = np.concatenate(R_parts), np.concatenate(t_parts)
    return measure(robot, spec, R, t, rng, noise, lock=lock, lock_set=lock_set), R, t


_quaternions = matrix_to_quaternion   # the name plan and the tests use


# --- argument checks ----------------------------------------------------------

def _check_count(n, what):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise GcalInputError(f"{what!r} must be an integer >= 1, got {n!r}")
    return int(n)


def _check_leg(leg):
    if isinstance(leg, bool) or not isinstance(leg, (int, np.integer)) or not 1 <= leg <= N_LEGS:
        raise GcalInputError(f"'leg' must be an integer in 1…{N_LEGS}, got {leg!r}")
    return int(leg)


def _check_poses(world_R_ee, world_t_ee):
    R = np.asarray(world_R_ee, dtype=float)
    t = np.asarray(world_t_ee, dtype=float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or R.shape[0] < 1 or t.shape != (R.shape[0], 3):
        raise GcalInputError(f"poses must be world_R_ee (n, 3, 3) and world_t_ee (n, 3) with n >= 1, "
                             f"got {R.shape} and {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise GcalInputError("poses contain a non-finite value")
    return R, t


def _check_locks(lock, lock_set, n):
    """Lock labels and set ids of ``n`` rows, broadcast from one label or id; labels normalised."""
    if lock is None or lock_set is None:
        raise GcalInputError("measure: 'lock' and 'lock_set' must be given together")
    labels = [lock] * n if isinstance(lock, str) else list(lock)
    ids = np.broadcast_to(np.asarray(lock_set), (n,)) if np.ndim(lock_set) == 0 else np.asarray(lock_set)
    if len(labels) != n or ids.shape != (n,):
        raise GcalInputError(f"measure: 'lock' and 'lock_set' must have {n} entries, got {len(labels)} and {ids.shape}")
    if not np.issubdtype(ids.dtype, np.integer) or np.any(ids < 0):
        raise GcalInputError("measure: 'lock_set' must be non-negative integers")
    labels = ["{}{}".format(*parse_lock_label(label)) for label in labels]
    return tuple(labels), ids.astype(int)


def simulate_design(robot: Robot, template: Campaign, rng: np.random.Generator, repeat: int = 1,
                    workspace: Workspace = Workspace()):
    """A noise-free campaign on ``robot`` that measures what ``template`` measures.

    Returns ``(campaign, world_R_ee, world_t_ee)``, the true poses with it.

    Each row of ``template`` outside a lock set becomes ``repeat`` random
    poses with the same measured columns; each lock set becomes a set of the
    same joint with ``repeat`` times its rows. This is the paper's way to find
    what a measurement design can identify: random configurations of the
    nominal robot that satisfy the design's constraints.
    """
    repeat = _check_count(repeat, "repeat")
    free = np.flatnonzero(template.lock_set < 0)
    source = list(np.repeat(free, repeat))
    R_parts, t_parts, lock, lock_set = [], [], [""] * len(source), [-1] * len(source)
    if free.size:
        R, t = sample_poses(robot, len(source), rng, workspace)
        R_parts.append(R)
        t_parts.append(t)
    for s, (kind, leg, rows) in template.lock_sets().items():
        sampler = sample_locked_ujoint if kind == "U" else sample_locked_sjoint
        R, t = sampler(robot, leg, repeat * len(rows), rng, workspace)
        R_parts.append(R)
        t_parts.append(t)
        source += list(np.repeat(rows, repeat))
        lock += [f"{kind}{leg}"] * (repeat * len(rows))
        lock_set += [s] * (repeat * len(rows))
    R, t = np.concatenate(R_parts), np.concatenate(t_parts)
    source = np.array(source, dtype=int)
    # Only what the template measures is computed: no quaternion, inclination or angle for rows without one.
    fields = {m.field: m.simulate(robot, R, t, np.isfinite(template.measurements[m.field])[source])
              for m in with_field()}
    design = Campaign(q=kinematics.readings(R, t, robot), measurements=fields, lock=tuple(lock),
                      lock_set=np.array(lock_set, dtype=int))
    validate_locks(design, "simulate_design")
    return design, R, t
