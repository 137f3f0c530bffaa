"""Candidate configurations of a plan: sampled in the workspace or read from a file, where the true robot
goes when they are carried out, and the order to visit them in.

The poses are platform poses ``^-1T_E`` of the nominal robot. Lock methods
group the candidates into lock sets, as a campaign does
(:meth:`gcal.io.campaign.Campaign.lock_sets`).
"""
from dataclasses import dataclass, field

import numpy as np

from gcal.io.campaign import lock_sets_of
from gcal.errors import GcalInputError
from gcal.factors.encoders import predict_ujoint_angles
from gcal.factors.rod_frame import lay_rod, robot_rod_frame
from gcal.model.kinematics import home_pose, in_reach, readings, strokes
from gcal.model.lie import base_frame, normalize, rot_x, rot_y
from gcal.io.methods import MethodSpec
from gcal.model.parameters import MAX_LEGS
from gcal.model.robot import Robot
from gcal.simulation.simulator import Workspace, simulate_campaign


@dataclass(frozen=True)
class Candidates:
    """Candidate configurations: platform poses ``^-1T_E`` on the nominal robot."""

    world_R_ee: np.ndarray      # (K, 3, 3)
    world_t_ee: np.ndarray      # (K, 3) m, in F_-1
    lock: tuple[str, ...]       # (K,) locked joint of the row's lock set ("U1", "S4"), "" outside lock sets
    lock_set: np.ndarray        # (K,) lock set id, -1 outside lock sets
    source: str                 # what they are, for reports: "5000 sampled in the workspace (…)" or the file
    sigmas: dict = field(default_factory=dict)   # σ column -> (K,) expected σ of that reading there; NaN: --noise

    @property
    def n(self) -> int:
        return self.world_t_ee.shape[0]

    def lock_sets(self) -> dict[int, tuple[str, int, np.ndarray]]:
        """``{set id: (kind "U"/"S", leg 1-based, rows)}``, as :meth:`gcal.io.campaign.Campaign.lock_sets`."""
        return lock_sets_of(self.lock, self.lock_set, MAX_LEGS)   # labels checked against the robot when made


def sample_candidates(robot: Robot, spec: MethodSpec, size: int, rng: np.random.Generator,
                      workspace: Workspace = Workspace()) -> Candidates:
    """``size`` configurations sampled in the workspace with :mod:`gcal.simulation.simulator`'s samplers.

    Lock methods: one lock set per locked joint of ``spec`` (ids 0, 1, …), the
    candidates split as evenly as possible between them; each set's locked
    direction (U-joint) or relative orientation (S-joint) is drawn once.
    """
    what = f"{size} sampled in the workspace ({workspace.describe()})"
    if spec.method == "locked" and size < 2 * len(spec.locked):
        raise GcalInputError(f"--pool must be at least {2 * len(spec.locked)} for {len(spec.locked)} lock set(s), "
                             f"got {size}")
    campaign, R, t = simulate_campaign(robot, spec, size, rng, workspace=workspace)   # noise-free: rng for poses only
    return Candidates(R, t, campaign.lock, campaign.lock_set, what)


def commanded_poses(true_robot: Robot, nominal: Robot, candidates: Candidates, q: np.ndarray):
    """Poses the true robot reaches when the plan's rows are carried out. Returns ``(R (N, 3, 3), t (N, 3))``.

    Outside lock sets the user commands the planned leg readings ``q``: the
    true robot's direct kinematics, started from the target. In a lock set the
    joint is locked, so the legs cannot be commanded freely; the robot goes
    to the target as the lock lets it: a locked U-joint keeps the direction
    its leg has at the set's first row (same platform orientation and leg
    length as the target), a locked S-joint the leg-to-platform rotation of
    the set's first row (the leg's angles and length move as the targets'
    do). Raises :class:`GcalInputError` naming a row the true robot cannot reach.
    """
    from gcal.model.kinematics import direct_kinematics
    R, t = candidates.world_R_ee.copy(), candidates.world_t_ee.copy()
    free = np.flatnonzero(candidates.lock_set < 0)
    if free.size:
        R[free], t[free], ok = direct_kinematics(q[free], true_robot, R[free], t[free])
        if not ok.all():
            raise GcalInputError(f"plan row {free[np.flatnonzero(~ok)[0]] + 1}: the true robot's direct kinematics "
                                 "found no pose for these leg readings")
    R0n, _ = base_frame(nominal.base)
    R0t, _ = base_frame(true_robot.base)
    for _, (kind, leg, rows) in candidates.lock_sets().items():
        i = leg - 1
        if not nominal.leg_type.fixed_base_joint:
            R[rows], t[rows] = _moving_lock_poses(true_robot, nominal, kind, i, candidates.world_R_ee[rows],
                                                  candidates.world_t_ee[rows])
            continue
        an, bn, at, bt = nominal.base[i], nominal.platform[i], true_robot.base[i], true_robot.platform[i]
        Rk, tk = candidates.world_R_ee[rows], candidates.world_t_ee[rows]
        length = np.linalg.norm(Rk @ bn + tk - an, axis=1)
        if kind == "U":
            d, _ = normalize(Rk[0] @ bt + tk[0] - at)
            R[rows], t[rows] = Rk, at + length[:, None] * d - Rk @ bt
        else:
            theta_n = predict_ujoint_angles(Rk, tk, an, bn, R0n)
            theta_0 = predict_ujoint_angles(Rk[:1], tk[:1], at, bt, R0t)[0]
            leg_R_ee = (R0t @ rot_x(theta_0[0]) @ rot_y(theta_0[1])).T @ Rk[0]
            theta = theta_0 + (theta_n - theta_n[0])
            R_leg = R0t @ rot_x(theta[:, 0]) @ rot_y(theta[:, 1])
            R[rows] = R_leg @ leg_R_ee
            t[rows] = at + length[:, None] * R_leg[:, :, 2] - R[rows] @ bt
    out = np.argwhere(~(in_reach(strokes(R, t, true_robot), true_robot) <= 0.01))   # NaN: a leg cannot close
    if out.size:
        raise GcalInputError(f"plan row {out[0][0] + 1}: the true robot cannot reach it (leg {out[0][1] + 1})")
    return R, t


# --- visiting order -----------------------------------------------------------------------------------

def _moving_lock_poses(true_robot: Robot, nominal: Robot, kind: str, i: int, Rk, tk):
    """:func:`commanded_poses` of one lock set on legs whose U-joint the actuator moves (leg ``i`` 0-based).

    The locked leg keeps the target's reading ``q`` (its actuated coordinate on the true robot is
    ``q + qoff``), and its U-joint the angles of the set's first row on the true robot (a locked U-joint,
    with the target's orientation), or those angles moved as the targets' (a locked S-joint, with the first
    row's leg-to-platform rotation).
    """
    q = strokes(Rk, tk, nominal)[:, i] - nominal.offsets[i]
    theta_0, R_leg_0 = robot_rod_frame(true_robot, Rk[:1], tk[:1], i)
    bt = true_robot.platform[i]
    if kind == "U":
        p, _ = lay_rod(true_robot, i, q + true_robot.offsets[i], np.repeat(theta_0, len(Rk), axis=0))
        return Rk, p - Rk @ bt
    theta_n, _ = robot_rod_frame(nominal, Rk, tk, i)
    p, R_leg = lay_rod(true_robot, i, q + true_robot.offsets[i], theta_0 + (theta_n - theta_n[0]))
    R = R_leg @ (R_leg_0[0].T @ Rk[0])
    return R, p - R @ bt


def visiting_order(robot: Robot, candidates: Candidates, rows) -> np.ndarray:
    """``rows`` reordered into a short path in joint space: nearest neighbour from home, then 2-opt.

    Lock sets are visited one after the other (in set id order), each as its own path.
    """
    rows = np.asarray(rows)
    q = readings(candidates.world_R_ee[rows], candidates.world_t_ee[rows], robot)
    R_home, t_home = home_pose(robot)
    q_home = readings(R_home[None], t_home[None], robot)[0]
    out = []
    for s in np.unique(candidates.lock_set[rows]):
        part = np.flatnonzero(candidates.lock_set[rows] == s)
        out.append(rows[part[short_path(q[part], q_home)]])
    return np.concatenate(out)


def short_path(q: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Open path through the rows of ``q`` ``(n, d)`` from the row nearest ``start``: nearest neighbour + 2-opt."""
    n = len(q)
    D = np.linalg.norm(q[:, None] - q[None], axis=-1)
    path = [int(np.argmin(np.linalg.norm(q - start, axis=1)))]
    left = np.ones(n, dtype=bool)
    left[path[0]] = False
    while left.any():
        cand = np.flatnonzero(left)
        nxt = int(cand[np.argmin(D[path[-1], cand])])
        path.append(nxt)
        left[nxt] = False
    path = np.array(path)
    improved = True
    while improved:
        improved = False
        for i in range(n - 2):
            a, b = path[i], path[i + 1]
            j = np.arange(i + 2, n)
            c = path[j]
            d_next = np.where(j + 1 < n, D[c, path[np.minimum(j + 1, n - 1)]], 0.0)
            new = D[a, c] + np.where(j + 1 < n, D[b, path[np.minimum(j + 1, n - 1)]], 0.0)
            gain = D[a, b] + d_next - new
            best = int(np.argmax(gain))
            if gain[best] > 1e-12:
                path[i + 1:j[best] + 1] = path[i + 1:j[best] + 1][::-1].copy()
                improved = True
    return path
