"""Probe points on a delta printer: candidates in the printable disc, and Klipper's default points beside a plan.

A delta's probe configuration is the tool over a point ``(x, y)`` of the bed with the probe's trigger point
on the bed plane: the tool point is ``bed_point + (x, y, 0) − probe_offset`` on the nominal delta (its
effector level), and the rotation and carriage readings are those its paired rods give
(:func:`gcal.model.delta.paired_pose`). The pool is drawn uniformly in the disc of ``print_radius`` about
the bed point. Its information is the full model's, the probe's factor through the seam, as identify and
calibrate use it (:func:`gcal.planning.information.candidate_information`).

Klipper's ``DELTA_CALIBRATE`` probes 7 default points. One probe height is one equation, so those 7 points
alone identify at most 7 parameters of the full model; a plan of ``N`` points is compared with Klipper's 7
points completed by ``N − 7`` points drawn in the disc (as a user would add points to Klipper's), and with
``N`` random points of the disc, each the median largest σ over :data:`RANDOM_DRAWS` draws.
"""
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.identifiability import Identifiability, identify_problem
from gcal.model.delta import LinearDelta, paired_pose
from gcal.model.kinematics import in_reach, strokes
from gcal.model.robot import Robot
from gcal.planning.candidates import Candidates
from gcal.planning.information import Information, geometry_covariance
from gcal.planning.klipper_monte_carlo import disc_points, klipper_points
from gcal.planning.random_campaigns import RANDOM_DRAWS
from gcal.simulation.simulator import measure

KLIPPER_POINTS = 7
IDENTIFY_POINTS = 300   # points of the pool the identifiable parameters are found on (4 equations per parameter
                        # of the delta's 66, and more: a generic set of points of the disc)


def tool_points(delta: LinearDelta, xy: np.ndarray) -> np.ndarray:
    """``(n, 3)`` tool points (m, base frame) that put the probe's trigger point on the bed over ``xy`` (n, 2),
    offsets from the bed point in the bed's x and y (a level effector)."""
    xy = np.asarray(xy, dtype=float)
    return delta.bed_point + np.column_stack([xy, np.zeros(len(xy))]) - delta.probe_offset


def disc_candidates(robot: Robot, delta: LinearDelta, size: int, rng: np.random.Generator,
                    where: str = "the delta") -> Candidates:
    """Klipper's 7 default points (rows 0…6) and ``size`` points drawn uniformly in the printable disc.

    A point whose closure fails or whose carriages leave their strokes is refused: the disc must be reachable.
    """
    radius = delta.print_radius
    xy = np.vstack([klipper_points(radius), disc_points(radius, size, rng)])
    t = tool_points(delta, xy)
    R, _, ok = paired_pose(robot, t)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        reach = in_reach(strokes(R, t, robot), robot)
        bad = np.flatnonzero(~np.all(reach <= 0, axis=1))
    if bad.size:
        x, y = 1e3 * xy[bad[0]]
        raise GcalInputError(f"{where}: print_radius: the delta cannot put its probe on the bed at x {x:.1f} mm, "
                             f"y {y:.1f} mm of the printable disc of {1e3 * radius:g} mm")
    n = len(t)
    return Candidates(R, t, ("",) * n, np.full(n, -1),
                      f"Klipper's {KLIPPER_POINTS} default points and {size} drawn in the printable disc "
                      f"(print_radius {1e3 * radius:g} mm)")


def pool_identifiability(robot: Robot, spec, candidates: Candidates) -> Identifiability:
    """What probe heights on the bed identify: identify's QR (its practical threshold on a delta) on a noise-free
    campaign at the first :data:`IDENTIFY_POINTS` points of the pool.

    Not identify's random configurations in a box: the probe touches the bed, every point at the bed's height,
    and heights in one plane identify fewer parameters than heights anywhere.
    """
    rows = np.arange(min(IDENTIFY_POINTS, candidates.n))
    campaign = measure(robot, spec, candidates.world_R_ee[rows], candidates.world_t_ee[rows])
    problem = Problem(robot, campaign, spec.layout())
    return identify_problem(problem, initial_state(problem), method=spec.describe())


@dataclass(frozen=True)
class KlipperComparison:
    """The largest σ (in prior units) of Klipper's points beside a plan of ``n`` points of the same pool."""

    n: int
    klipper_rank: int                 # parameters Klipper's 7 points alone can identify (≤ 7)
    b: int                            # identifiable parameters of the full model
    klipper_alone: float | None       # largest σ from Klipper's 7 points alone; None where they identify too little
    klipper_completed: float | None   # median over the draws, Klipper's 7 and n − 7 random points; None if n < 7
    random: float                     # median over the draws, n random points of the disc

    def in_units_of(self, k: float) -> dict:
        """The three σ times ``k``, the unit of the plan's largest parameter, as the plan's random σ."""
        return {key: (None if v is None or not np.isfinite(v) else v * k) for key, v in
                (("klipper_alone", self.klipper_alone), ("klipper_completed", self.klipper_completed),
                 ("random", self.random))}

    def to_json(self, k: float) -> dict:
        return {"points": KLIPPER_POINTS, "rank_of_klipper_points": self.klipper_rank, "identifiable": self.b,
                "draws": RANDOM_DRAWS, "statistic": "median over the draws of the largest predicted σ",
                "largest_std": self.in_units_of(k)}


def _largest(info: Information, rows) -> float:
    cov = geometry_covariance(info, rows)
    return np.inf if cov is None else float(np.sqrt(np.max(np.diag(cov))))


def klipper_comparison(info: Information, n: int, rng: np.random.Generator,
                       draws: int = RANDOM_DRAWS) -> KlipperComparison:
    """Compare ``n`` points with Klipper's on the pool of :func:`disc_candidates` (``info`` of that pool)."""
    klipper = np.arange(KLIPPER_POINTS)
    rest = np.arange(KLIPPER_POINTS, info.F.shape[0])
    F7 = info.F[klipper].reshape(-1, info.F.shape[2])[:, :info.b]
    rank = int(np.linalg.matrix_rank(F7))
    alone = _largest(info, klipper)
    completed, random = [], []
    for _ in range(draws):
        if n >= KLIPPER_POINTS:
            completed.append(_largest(info, np.r_[klipper, rng.choice(rest, n - KLIPPER_POINTS, replace=False)]))
        random.append(_largest(info, rng.choice(rest, n, replace=False)))
    return KlipperComparison(n=n, klipper_rank=rank, b=info.b,
                             klipper_alone=None if not np.isfinite(alone) else alone,
                             klipper_completed=float(np.median(completed)) if completed else None,
                             random=float(np.median(random)))
