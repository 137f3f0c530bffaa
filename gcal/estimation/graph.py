"""The calibration factor graph of a campaign, and its fast batched linearization.

:func:`build_graph` makes the reference ``gtsam.NonlinearFactorGraph``: per
configuration ``k`` one leg-length factor on ``(X(k), G)`` and one factor per
measured quantity; per lock set a shared variable ``L(s)``. Both it and
:func:`residual_blocks` loop over the measurement registry
(:mod:`gcal.factors.registry`): each type makes its own factors and blocks::

      L(s) ──locked──┐
                     X(k) ──legs── G(0)        (one X(k) per configuration)
      position/pose/inclinometers/encoders/ball bar ──┘
      X(k) ──distance── X(j)                   (and G: a distance ties two poses)

:func:`residual_blocks` evaluates the same residual functions for all
configurations at once (numpy, no Python callback per factor) and returns
one whitened Jacobian block per configuration. :func:`gaussian_graph` turns
those blocks into a ``gtsam.GaussianFactorGraph``: the linearization of
:func:`build_graph` (the tests check they are equal), at a fraction of the cost.
"""
import functools
from dataclasses import dataclass, field

import gtsam
import numpy as np

from gcal.factors import keys, reflectors
from gcal.io.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.factors.locked_joint import MEASUREMENT as LOCKED, lock_dimension
from gcal.factors.measurement import CHUNK, Block, in_chunks
from gcal.factors.registry import BY_NAME, REGISTRY, check_layout, geometry_vector
from gcal.estimation.drift import drift_clock
from gcal.estimation.frame import world_pose_of_measured
from gcal.model.kinematics import closure_miss, direct_kinematics, readings, retract
from gcal.model.lie import Frames, expmap, quaternion_to_matrix
from gcal.io.noise import Noise
from gcal.io.reach import REACH_MARGIN, check_reach
from gcal.model.parameters import Layout
from gcal.model.robot import Robot

MEASUREMENT_TYPES = tuple(m.name for m in REGISTRY)   # the kinds of Block, in the order of a configuration's rows
# A robot other than the measured one may close no pose for readings taken near a singularity: for leg
# types other than ups, such a configuration starts at the DKM's least-squares pose when it misses no
# closure by more than this (m), and the calibration moves the geometry until it closes.
CLOSURE_SLACK = 0.01


@dataclass(frozen=True)
class Problem:
    """A campaign ready to be estimated: nominal robot, parameter layout and noise."""

    robot: Robot            # nominal geometry: the start, and the value of held parameters
    campaign: Campaign
    layout: Layout
    noise: Noise = field(default_factory=Noise)
    # Chart origins of the instrument and target frames (layout.frame); None: the identity
    # (gcal.estimation.calibration.calibrate replaces it by a registration of the nominal robot).
    frame_origin: Frames | None = None
    reach_margin: float = REACH_MARGIN   # m allowed beyond the nominal stroke (see check_reach)
    drift: str | None = None             # "time", "temperature": what the drift of layout.drift is linear in

    @functools.cached_property
    def drift_clock(self) -> np.ndarray:
        """``(n,)`` hours or kelvin since the first row (:mod:`gcal.estimation.drift`); zeros without a drift."""
        return drift_clock(self.campaign, self.drift)

    def __post_init__(self):
        if not (isinstance(self.reach_margin, (int, float)) and 0 <= self.reach_margin <= 1.0):
            raise GcalInputError(f"reach margin must be between 0 and 1 m, got {self.reach_margin!r}")
        legs = {self.robot.n_legs, self.campaign.n_legs, self.layout.n_legs}
        if len(legs) > 1:
            raise GcalInputError(f"robot {self.robot.name!r} has {self.robot.n_legs} legs, the campaign "
                                 f"{self.campaign.n_legs} leg readings per row, the layout {self.layout.n_legs} legs")
        # The layout must fit the campaign (gcal.api.calibration_layout chooses one that does).
        if self.layout.frame and not (self.campaign.has_position.any()
                                      or reflectors.MEASUREMENT.present(self.campaign)):
            raise GcalInputError("a layout with an instrument frame needs measured positions or poses (px, py, pz)")
        check_layout(self.layout)
        needed = tuple(n for m in REGISTRY if m.parameters and m.present(self.campaign)
                       for n in m.campaign_names(self.campaign))
        missing = tuple(n for n in needed if n not in self.layout.measured)
        if missing:   # a measurement type's own unknowns (a ball bar's pivots) are always estimated with it
            raise GcalInputError(f"the campaign's measurements need the unknowns {', '.join(missing)} in the layout "
                                 f"(Layout(measured=...), as gcal.api.calibration_layout makes it)")
        reflectors.check_robot_and_campaign(self.robot, self.campaign)

    @property
    def lock_sets(self):
        return self.campaign.lock_sets()


@dataclass
class State:
    """Values of all variables: poses, geometry vector, lock set orientations."""

    world_R_ee: np.ndarray      # (n, 3, 3)
    world_t_ee: np.ndarray      # (n, 3)
    g: np.ndarray               # (P,) in layout order
    lock_theta: dict            # set id -> (2,) U-joint angles of a locked U-joint
    lock_R: dict                # set id -> (3, 3) relative rotation of a locked S-joint

    def copy(self) -> "State":
        return State(self.world_R_ee.copy(), self.world_t_ee.copy(), self.g.copy(),
                     {s: v.copy() for s, v in self.lock_theta.items()},
                     {s: v.copy() for s, v in self.lock_R.items()})

    def values(self) -> gtsam.Values:
        """The state as ``gtsam.Values`` for :func:`build_graph`."""
        v = gtsam.Values()
        for k in range(len(self.world_t_ee)):
            v.insert(keys.pose(k), gtsam.Pose3(gtsam.Rot3(self.world_R_ee[k]), self.world_t_ee[k]))
        v.insert(keys.GEOMETRY, self.g)
        for s, theta in self.lock_theta.items():
            v.insert(keys.lock_set(s), theta)
        for s, R in self.lock_R.items():
            v.insert(keys.lock_set(s), gtsam.Rot3(R))
        return v


def _direct_kinematics(q, robot: Robot, guess=None):
    """:func:`gcal.model.kinematics.direct_kinematics` of :data:`CHUNK` configurations at a time.

    Each configuration's Newton iteration is its own, so the result is the
    same; at 100000 configurations the whole-campaign arrays leave the cache
    and each iteration cost five times as much per configuration.
    """
    n = len(q)
    R, t, ok = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty(n, dtype=bool)
    for k0 in range(0, n, CHUNK):
        k = slice(k0, min(n, k0 + CHUNK))
        start = (None, None) if guess is None else (guess[0][k], guess[1][k])
        R[k], t[k], ok[k] = direct_kinematics(q[k], robot, *start)
    return R, t, ok


def initial_state(problem: Problem, robot: Robot | None = None, guess=None, poses=None) -> State:
    """Poses from the measured pose where there is one, else the DKM of ``robot`` (default nominal).

    ``guess``: optional ``(world_R_ee, world_t_ee)`` to start the DKM from
    (a simulation's true poses), instead of the home pose. ``poses``: the
    ``(world_R_ee, world_t_ee)`` this function already found for these rows
    (rows of a larger campaign's state): used as they are, no DKM.
    Raises :class:`GcalInputError` naming the rows whose readings the robot cannot reach.
    """
    robot = robot or problem.robot
    c = problem.campaign
    check_reach(robot, c, problem.reach_margin)
    if poses is not None:
        R, t, ok = np.array(poses[0], dtype=float), np.array(poses[1], dtype=float), np.ones(c.n, dtype=bool)
    else:
        R, t, ok = _direct_kinematics(c.q, robot, guess)
    if not ok.all() and robot.architecture != "ups":   # near a singularity: start at the least-squares pose
        ok |= closure_miss(c.q, robot, R, t) < CLOSURE_SLACK
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise GcalInputError(f"configuration {int(bad[0]) + 1}: the direct kinematic model found no pose for these "
                             f"leg readings ({bad.size} such rows)")
    pose = c.has_pose
    if pose.any():
        closed = (R.copy(), t.copy()) if robot.architecture != "ups" else None   # the DKM's poses
        R[pose] = quaternion_to_matrix(c.orientation[pose])
        t[pose] = c.position[pose]
        if problem.layout.frame:   # the measured target pose in the instrument frame, back to world_T_ee
            R[pose], t[pose] = world_pose_of_measured(problem.frame_origin, R[pose], t[pose])
        if closed is not None:   # a leg the robot cannot close at the measured pose: start at the DKM's pose
            far = pose & ~np.isfinite(readings(R, t, robot)).all(axis=1)
            R[far], t[far] = closed[0][far], closed[1][far]
    return State(R, t, geometry_vector(robot, problem.layout), *LOCKED.initial_values(problem.lock_sets, R, t, robot))


# --- the reference graph -----------------------------------------------------------------------

def build_graph(problem: Problem) -> gtsam.NonlinearFactorGraph:
    """The calibration graph of CustomFactors, one per configuration and measured quantity (registry order)."""
    graph = gtsam.NonlinearFactorGraph()
    for m in REGISTRY:
        for factor in m.factors(problem):
            graph.add(factor)
    return graph


# --- batched linearization ---------------------------------------------------------------------

_in_chunks = in_chunks   # the name graph's callers used


def residual_blocks(problem: Problem, state: State) -> list[Block]:
    """All residuals and Jacobians at ``state``: the blocks of each registered type, in registry order."""
    return [b for m in REGISTRY for b in m.blocks(problem, state)]


def residual_errors(problem: Problem, state: State) -> list[np.ndarray]:
    """The ``error`` of each of :func:`residual_blocks`, in its order, without the Jacobians."""
    return [e for m in REGISTRY for e in m.errors(problem, state)]


def block_key(block: Block) -> tuple:
    """Identifies a block across evaluations: its kind, lock set and first configuration."""
    return block.kind, block.lock, int(block.rows[0])


def row_sigmas(block: Block, noise: Noise) -> np.ndarray:
    """``(n_b, m)`` standard deviation of each residual of a block: the campaign's σ columns, else ``noise``."""
    if block.sigmas is not None:
        return block.sigmas
    return np.broadcast_to(BY_NAME[block.kind].row_sigmas(noise, block.error.shape[1]), block.error.shape[:2])


def gaussian_graph(problem: Problem, blocks: list[Block], free: np.ndarray, weights=None,
                   damping: float = 0.0) -> gtsam.GaussianFactorGraph:
    """One whitened ``JacobianFactor`` per configuration on ``(X(k), G[, L(s)])``.

    ``free``: indices of the geometry parameters that are variables (the
    others are held); the geometry key has ``len(free)`` columns.
    ``weights``: optional ``{block_key(b): (n_b,) factor}`` robust weights per
    measurement (IRLS), applied to whitened rows as ``√w``.
    ``damping``: Levenberg-Marquardt ``λ``; adds rows ``√λ·I`` on every
    variable, as GTSAM's optimizer does by default. (Marquardt's scaling by
    ``diag(AᵀA)`` stalled on a locked S-joint: the raw diagonal of the
    geometry is mostly information that the poses absorb.)
    """
    n = problem.campaign.n
    lock_dims = {s: lock_dimension(kind) for s, (kind, _, _) in problem.lock_sets.items()}
    pairs = [b for b in blocks if b.partner is not None]      # a distance: one factor on its two poses
    blocks = [b for b in blocks if b.partner is None]
    scales = _row_scales(problem, blocks, weights)
    # A configuration's factor stacks the rows of its blocks in block order. Configurations
    # that are in the same blocks are whitened and stacked together in numpy (a group);
    # only the factors are made one by one.
    where, members, group = _configuration_groups(blocks, n)
    slot = np.empty(n, dtype=int)                  # index of configuration k in its group
    stacks = []
    for g, member in enumerate(members):
        ks = np.flatnonzero(group == g)
        slot[ks] = np.arange(len(ks))
        stacks.append(_stack_group(blocks, scales, where[:, ks], np.flatnonzero(member), free, lock_dims, damping))
    gfg = gtsam.GaussianFactorGraph()
    G = keys.GEOMETRY
    for k, (g, j) in enumerate(zip(group.tolist(), slot.tolist())):
        A_pose, A_geom, rhs, lock_key, A_lock, model = stacks[g]
        if lock_key is None:
            gfg.add(gtsam.JacobianFactor(keys.pose(k), A_pose[j], G, A_geom[j], rhs[j], model))
        else:
            gfg.add(gtsam.JacobianFactor(keys.pose(k), A_pose[j], G, A_geom[j], lock_key, A_lock[j], rhs[j], model))
    for b, scale in zip(pairs, _row_scales(problem, pairs, weights)):
        _add_pair_factors(gfg, b, scale, free)
    if damping > 0:
        _add_damping(gfg, keys.GEOMETRY, len(free), damping)
        for s, dim in lock_dims.items():
            _add_damping(gfg, keys.lock_set(s), dim, damping)
    return gfg


def _row_scales(problem: Problem, blocks: list[Block], weights) -> list[np.ndarray]:
    """Per block, ``(n_b, m)`` whitening factors: 1/σ, times √w with robust weights."""
    scales = []
    for b in blocks:
        scale = 1.0 / row_sigmas(b, problem.noise)
        if weights is not None and block_key(b) in weights:
            scale *= np.sqrt(weights[block_key(b)])[:, None]
        scales.append(scale)
    return scales


def _configuration_groups(blocks: list[Block], n: int):
    """``(where, members, group)``: configurations grouped by the blocks they are in.

    ``where (len(blocks), n)``: row of configuration ``k`` in block ``i``, -1 if
    absent; ``members (n_groups, len(blocks))`` bool; ``group (n,)``.
    Raises :class:`GcalInputError` for a configuration in two lock sets.
    """
    where = np.full((len(blocks), n), -1)
    for i, b in enumerate(blocks):
        where[i, b.rows] = np.arange(len(b.rows))
    is_lock = np.array([b.lock >= 0 for b in blocks], dtype=bool)
    n_locks = (where[is_lock] >= 0).sum(axis=0)
    if np.any(n_locks > 1):
        k = int(np.flatnonzero(n_locks > 1)[0])
        raise GcalInputError(f"configuration {k + 1} belongs to more than one lock set")
    members, group = np.unique(where.T >= 0, axis=0, return_inverse=True)
    return where, members, group.ravel()


def _stack_group(blocks, scales, where, parts, free, lock_dims, damping):
    """The whitened rows of one group of configurations: ``(A_pose, A_geom, rhs, lock key, A_lock, model)``.

    ``where (len(blocks), n_g)``: the group's rows in each block; ``parts``: the
    blocks it is in, in order. With ``damping`` the pose gets rows ``√λ·I``.
    """
    n_g = where.shape[1]
    extra = 6 if damping > 0 else 0
    m = sum(blocks[i].error.shape[1] for i in parts) + extra
    A_pose, A_geom, rhs = np.empty((n_g, m, 6)), np.empty((n_g, m, len(free))), np.empty((n_g, m))
    lock = next((i for i in parts if blocks[i].lock >= 0), None)
    lock_key = A_lock = None
    if lock is not None:
        s = blocks[lock].lock
        lock_key, A_lock = keys.lock_set(s), np.zeros((n_g, m, lock_dims[s]))
    top = 0
    for i in parts:
        b, scale, rows = blocks[i], scales[i], where[i]
        H_pose, error, H_lock, H_geom = b.H_pose, b.error, b.H_lock, None
        if not np.array_equal(rows, np.arange(len(b.rows))):
            H_pose, error, scale = H_pose[rows], error[rows], scale[rows]
            H_lock = None if H_lock is None else H_lock[rows]
            H_geom = b.geom_free(free, rows)
        H_geom = b.geom_free(free) if H_geom is None else H_geom
        rr = slice(top, top + error.shape[1])
        np.multiply(H_pose, scale[..., None], out=A_pose[:, rr])
        np.multiply(H_geom, scale[..., None], out=A_geom[:, rr])
        np.multiply(-error, scale, out=rhs[:, rr])
        if i == lock:
            np.multiply(H_lock, scale[..., None], out=A_lock[:, rr])
        top = rr.stop
    if extra:
        A_pose[:, top:] = np.sqrt(damping) * np.eye(6)
        A_geom[:, top:] = 0.0
        rhs[:, top:] = 0.0
    return A_pose, A_geom, rhs, lock_key, A_lock, gtsam.noiseModel.Unit.Create(m)


def _add_pair_factors(gfg, b: Block, scale, free):
    """One whitened ``JacobianFactor`` on ``(X(k), X(j), G)`` per row of a block over two poses."""
    A1, A2 = b.H_pose * scale[..., None], b.H_partner * scale[..., None]
    A_geom, rhs = b.geom_free(free) * scale[..., None], -b.error * scale
    unit = gtsam.noiseModel.Unit.Create(b.error.shape[1])
    for i, (k, j) in enumerate(zip(b.rows.tolist(), b.partner.tolist())):
        gfg.add(gtsam.JacobianFactor(keys.pose(k), A1[i], keys.pose(j), A2[i], keys.GEOMETRY, A_geom[i], rhs[i], unit))


def _add_damping(gfg, key, dim, damping):
    gfg.add(gtsam.JacobianFactor(key, np.sqrt(damping) * np.eye(dim), np.zeros(dim), gtsam.noiseModel.Unit.Create(dim)))


def elimination_ordering(problem: Problem) -> gtsam.Ordering:
    """Poses, then lock set variables, then the geometry (eliminated last)."""
    order = gtsam.Ordering()
    for k in range(problem.campaign.n):
        order.push_back(keys.pose(k))
    for s in problem.lock_sets:
        order.push_back(keys.lock_set(s))
    order.push_back(keys.GEOMETRY)
    return order


def nuisance_ordering(problem: Problem) -> gtsam.Ordering:
    """Every key but the geometry: what is eliminated to get the geometry's information."""
    order = elimination_ordering(problem)
    keep = gtsam.Ordering()
    for i in range(order.size() - 1):
        keep.push_back(order.at(i))
    return keep


@dataclass(frozen=True)
class Step:
    """A solution of the linearized system, as arrays: one tangent vector per variable."""

    pose: np.ndarray     # (n, 6) ξ = [ω, v] per configuration
    geometry: np.ndarray # (len(free),)
    lock: dict           # set id -> (2,) or (3,)

    @classmethod
    def from_values(cls, problem: Problem, delta: gtsam.VectorValues) -> "Step":
        n = problem.campaign.n
        # One call for all poses: the tangent vectors concatenated in the order of the keys given.
        pose = np.asarray(delta.vector([keys.pose(k) for k in range(n)])).reshape(n, 6)
        return cls(pose,
                   np.asarray(delta.at(keys.GEOMETRY)),
                   {s: np.asarray(delta.at(keys.lock_set(s))) for s in problem.lock_sets})


def retract_state(state: State, step: Step, free: np.ndarray) -> State:
    """``state ⊕ step`` on every variable (poses ``T·Exp(ξ)``, the free geometry, the lock sets)."""
    R, t = retract(state.world_R_ee, state.world_t_ee, step.pose)
    g = state.g.copy()
    g[free] += step.geometry
    new = State(R, t, g, dict(state.lock_theta), dict(state.lock_R))
    for s in state.lock_theta:
        new.lock_theta[s] = state.lock_theta[s] + step.lock[s]
    for s in state.lock_R:
        new.lock_R[s] = state.lock_R[s] @ expmap(step.lock[s])
    return new
