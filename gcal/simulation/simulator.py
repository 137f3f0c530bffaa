"""Synthetic campaigns: perturbed robots and the measurements a method takes on them.

The poses come from :mod:`gcal.simulation.sampling` (the workspace around the home
pose; its names are importable from here too). Poses are batches
``world_R_ee`` ``(n, 3, 3)``, ``world_t_ee`` ``(n, 3)``; metres and radians.
Every function takes its ``np.random.Generator``.
"""
import math

import numpy as np

from gcal.model import kinematics
from gcal.io.campaign import Campaign, parse_lock_label, validate_locks
from gcal.errors import GcalInputError
from gcal.factors.registry import geometry_vector, with_field
from gcal.model.lie import Frames
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import Layout
from gcal.model.robot import Robot
from gcal.simulation.sampling import Workspace, check_count, sample_locked_sjoint, sample_locked_ujoint, sample_poses

__all__ = ["Workspace", "measure", "perturb_robot", "sample_locked_sjoint", "sample_locked_ujoint", "sample_poses",
           "simulate_campaign", "simulate_design"]

# --- true robot and measurements --------------------------------------------

def perturb_robot(robot: Robot, layout: Layout, names, rng: np.random.Generator,
                  length_sigma: float = 1e-3, angle_sigma: float = 1e-3, name: str | None = None) -> Robot:
    """A "true" robot: ``robot`` plus ``N(0, σ)`` on the parameters ``names`` only.

    The angles (``gamma``, the encoder offsets ``t<j>off<i>``, the leg type's angles:
    :meth:`Layout.angle_names`) get ``angle_sigma`` (rad), all other names ``length_sigma`` (m). ``name`` defaults to
    ``"<robot.name>-truth"``.
    """
    names = tuple(names)
    if len(set(names)) != len(names):
        raise GcalInputError("perturb_robot: a parameter name is listed twice")
    for label, sigma in (("length_sigma", length_sigma), ("angle_sigma", angle_sigma)):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise GcalInputError(f"perturb_robot: {label!r} must be a non-negative number, got {sigma!r}")
    idx = layout.indices(names)   # unknown names raise here
    angles = layout.angle_names()
    angle = np.array([p in angles for p in names], dtype=bool)
    g = geometry_vector(robot, layout)
    g[idx] += rng.normal(0.0, 1.0, len(idx)) * np.where(angle, angle_sigma, length_sigma)
    return robot.with_vector(layout, g, name=f"{robot.name}-truth" if name is None else name)


def measure(robot: Robot, spec: MethodSpec, world_R_ee, world_t_ee, rng: np.random.Generator | None = None,
            noise: Noise | None = None, lock=None, lock_set=None, frames: Frames | None = None) -> Campaign:
    """The campaign that method ``spec`` measures at the given poses of ``robot`` (the truth).

    Leg readings ``q`` always; then ``pose``: position and orientation;
    ``position``: position; ``inclinometers``: ``α`` with the robot's ``gamma``;
    ``encoders``: the angles ``spec.encoders`` plus the robot's zero offsets ``t<j>off<i>``;
    ``locked``: only the ``lock`` labels ``(n,)`` (e.g. ``"U3"``) and ``lock_set``
    ids ``(n,)``, which may also be given for the other methods. With ``noise``
    (needs ``rng``): ``N(0, noise.q)`` on ``q``, ``N(0, noise.position)`` on
    positions, ``R·Exp(ν)`` with ``ν ~ N(0, noise.orientation²·I)`` on
    orientations, ``N(0, noise.angle)`` on inclinometer and encoder angles.
    Quaternions are ``(w, x, y, z)`` with ``w ≥ 0``.
    ``frames``: positions and poses as an instrument in its own frame measures
    them (:class:`gcal.estimation.frame.Frames`): the pose ``instrument_T_base·T_k·ee_T_target``
    of the target, and its origin as the position; the noise is added in the
    instrument frame. Default: in ``F_-1``, of ``F_E``.
    """
    spec.check_robot(robot)
    R, t = _check_poses(world_R_ee, world_t_ee)
    n = R.shape[0]
    if noise is not None and rng is None:
        raise GcalInputError("measure: noise needs a random generator 'rng'")
    q = kinematics.readings(R, t, robot)
    k = robot.leg_type.rods_per_actuator
    if k > 1:                 # one reading per actuator (its first rod's), in every rod's column
        q = np.repeat(q[:, 0::k], k, axis=1)
    if noise is not None:     # one noise per actuator, on every rod it drives
        q = q + np.repeat(rng.normal(0.0, noise.q, (q.shape[0], q.shape[1] // k)), k, axis=1)
    fields = {}
    for m in with_field():     # in column order: the noise is drawn in the same order every time
        if m.fills(spec):
            which = m.spec_mask(spec, n, q.shape[1])
            fields[m.field] = m.simulate(robot, R, t, which, rng, noise, frames, spec)
    if spec.method == "locked" and lock is None:
        raise GcalInputError("measure: method 'locked' needs the 'lock' labels and 'lock_set' ids of the rows")
    locks = _check_locks(lock, lock_set, n, robot.n_legs) if lock is not None or lock_set is not None else (None, None)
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
    n_configs = check_count(n_configs, "n_configs")
    spec.check_robot(robot)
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
        kind, leg = parse_lock_label(label, robot.n_legs)
        sampler = sample_locked_ujoint if kind == "U" else sample_locked_sjoint
        R, t = sampler(robot, leg, size, rng, workspace, play=0.0 if noise is None else noise.lock)
        R_parts.append(R)
        t_parts.append(t)
        lock += [f"{kind}{leg}"] * size
        lock_set += [s] * size
    R, t = np.concatenate(R_parts), np.concatenate(t_parts)
    return measure(robot, spec, R, t, rng, noise, lock=lock, lock_set=lock_set), R, t


# --- argument checks ----------------------------------------------------------

def _check_poses(world_R_ee, world_t_ee):
    R = np.asarray(world_R_ee, dtype=float)
    t = np.asarray(world_t_ee, dtype=float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or R.shape[0] < 1 or t.shape != (R.shape[0], 3):
        raise GcalInputError(f"poses must be world_R_ee (n, 3, 3) and world_t_ee (n, 3) with n >= 1, "
                             f"got {R.shape} and {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise GcalInputError("poses contain a non-finite value")
    return R, t


def _check_locks(lock, lock_set, n, n_legs):
    """Lock labels and set ids of ``n`` rows, broadcast from one label or id; labels normalised."""
    if lock is None or lock_set is None:
        raise GcalInputError("measure: 'lock' and 'lock_set' must be given together")
    labels = [lock] * n if isinstance(lock, str) else list(lock)
    ids = np.broadcast_to(np.asarray(lock_set), (n,)) if np.ndim(lock_set) == 0 else np.asarray(lock_set)
    if len(labels) != n or ids.shape != (n,):
        raise GcalInputError(f"measure: 'lock' and 'lock_set' must have {n} entries, got {len(labels)} and {ids.shape}")
    if not np.issubdtype(ids.dtype, np.integer) or np.any(ids < 0):
        raise GcalInputError("measure: 'lock_set' must be non-negative integers")
    labels = ["{}{}".format(*parse_lock_label(label, n_legs)) for label in labels]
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
    repeat = check_count(repeat, "repeat")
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
