"""Least squares on Klipper's reduced delta model: probe heights, DELTA_ANALYZE distances and tool positions.

The residuals (docs/model.md, "Fitting the reduced model"):

- a height: the nozzle's z at the stable position minus the height it was
  measured at, ``z(s_k; θ) − h_k``;
- a distance: ``‖p(s1_k; θ) − p(s2_k; θ)‖ − d_k``;
- a position (the export's projection): ``p(s_k; θ) − x_k``, three per point.

Each is divided by its σ. Levenberg-Marquardt with the analytic Jacobians of
:meth:`gcal.model.klipper_delta.KlipperDelta.position_jacobian` runs until a
full Gauss-Newton step would lower the cost by less than :data:`CONVERGED`
of it (so the estimate is within about 1e-6 σ of the optimum along every
direction, the weak ones too: a small step alone can stop short where the
damping is large), or than rounding leaves (:data:`ROUNDING_MM` per residual,
for exact data), or when rounding makes the step change nothing while less
than :data:`STALLED` of the cost is left to gain; the covariance is the inverse of the normal
matrix, scaled by the reduced χ² when the noise is the fit's own estimate.
"""
from dataclasses import dataclass

import numpy as np

from gcal.model.klipper_delta import KlipperDelta, Unreachable

# Klipper's balance of its two kinds of data: with distances present, each squared height error counts
# (distances) / (0.5 · heights) times as much as a squared distance error (klipper_weights).
KLIPPER_MEASURE_WEIGHT = 0.5
MAX_ITERATIONS = 200
CONVERGED = 1e-12           # the cost decrease left to gain, relative to the cost, at convergence
ROUNDING_MM = 1e-10         # a nozzle position's rounding: lengths of 1e3 mm × eps × a few hundred operations
STALLED = 1e-6              # a step rounding makes ineffective ends the fit within 1e-3 σ of the optimum


@dataclass(frozen=True)
class Observations:
    """What a fit is given. Stable positions in steps since each endstop, lengths in mm."""

    heights: np.ndarray | None = None       # (n,) measured nozzle heights above the bed
    height_stable: np.ndarray | None = None  # (n, 3) their stable positions
    distances: np.ndarray | None = None     # (m,) measured distances
    distance_stable: tuple | None = None    # ((m, 3), (m, 3)) the stable positions of each distance's two ends
    points: np.ndarray | None = None        # (k, 3) known nozzle positions (the export's projection)
    point_stable: np.ndarray | None = None  # (k, 3) their stable positions
    height_sigma: float = 1.0               # σ of a height, mm
    distance_sigma: float = 1.0             # σ of a distance, mm
    point_sigma: float = 1.0                # σ of a position coordinate, mm

    @property
    def n_equations(self) -> int:
        return (0 if self.heights is None else len(self.heights)) + \
            (0 if self.distances is None else len(self.distances)) + \
            (0 if self.points is None else 3 * len(self.points))


@dataclass(frozen=True)
class KlipperFit:
    """The outcome of :func:`fit_reduced`."""

    model: KlipperDelta          # the estimate
    names: tuple                 # the parameters fitted, in order
    std: np.ndarray              # (k,) their σ (mm, degrees)
    covariance: np.ndarray       # (k, k)
    cost: float                  # Σ (residual/σ)² at the estimate
    height_sse: float            # Σ of squared height errors, mm²
    dof: int                     # equations − parameters
    noise_scale: float           # √(cost/dof): 1 when the stated σ are right (nan without dof)
    iterations: int
    status: str                  # "converged" or "max-iterations"
    message: str

    @property
    def converged(self) -> bool:
        return self.status == "converged"


def klipper_weights(n_heights: int, n_distances: int) -> tuple[float, float]:
    """The (height σ, distance σ) that give Klipper's own weighting of the two kinds of error."""
    if n_distances == 0 or n_heights == 0:
        return 1.0, 1.0
    return float(np.sqrt(KLIPPER_MEASURE_WEIGHT * n_heights / n_distances)), 1.0


def residuals(model: KlipperDelta, obs: Observations, names, jacobian: bool = True):
    """The whitened residuals (N,) and, with ``jacobian``, their derivatives (N, k) by ``names``."""
    parts, jac = [], []
    if obs.heights is not None and len(obs.heights):
        p, dp = model.position_jacobian(obs.height_stable, names)
        parts.append((p[:, 2] - obs.heights) / obs.height_sigma)
        jac.append(dp[:, 2] / obs.height_sigma)
    if obs.distances is not None and len(obs.distances):
        p1, d1 = model.position_jacobian(obs.distance_stable[0], names)
        p2, d2 = model.position_jacobian(obs.distance_stable[1], names)
        diff = p1 - p2
        length = np.linalg.norm(diff, axis=1)
        u = diff / length[:, None]
        parts.append((length - obs.distances) / obs.distance_sigma)
        jac.append(np.einsum("ni,nik->nk", u, d1 - d2) / obs.distance_sigma)
    if obs.points is not None and len(obs.points):
        p, dp = model.position_jacobian(obs.point_stable, names)
        parts.append(((p - obs.points) / obs.point_sigma).ravel())
        jac.append(dp.reshape(-1, len(names)) / obs.point_sigma)
    r = np.concatenate(parts)
    return (r, np.vstack(jac)) if jacobian else r


def height_sse(model: KlipperDelta, heights, stable) -> float:
    """Σ (z(s_k) − h_k)², mm²: the quantity DELTA_CALIBRATE lowers (without distances)."""
    return float(np.sum(np.square(model.position(stable)[:, 2] - np.asarray(heights))))


def fit_reduced(start: KlipperDelta, obs: Observations, names, noise_known: bool = False) -> KlipperFit:
    """Fit parameters ``names`` of ``start`` to ``obs`` by Levenberg-Marquardt.

    ``noise_known``: the σ of ``obs`` are the noise (the covariance is not
    rescaled); otherwise they are relative weights and the covariance takes
    the reduced χ² as the noise's scale.
    """
    names = tuple(names)
    if obs.n_equations < len(names):
        raise ValueError(f"fit_reduced: {obs.n_equations} equations cannot determine {len(names)} parameters")
    x = start.vector(names)
    model = start
    r, j = residuals(model, obs, names)
    cost = float(r @ r)
    damping, status, it = 1e-6, "max-iterations", 0
    # the cost rounding alone leaves: every residual computed from lengths of about a metre, in mm
    floor = obs.n_equations * (ROUNDING_MM / min(obs.height_sigma, obs.distance_sigma, obs.point_sigma)) ** 2
    for it in range(1, MAX_ITERATIONS + 1):
        normal, grad = j.T @ j, j.T @ r
        step = _damped_step(normal, grad, damping)
        trial_x = x + step
        try:
            trial = start.with_vector(names, trial_x)
            tr = residuals(trial, obs, names, jacobian=False)
            trial_cost = float(tr @ tr)
        except Unreachable:
            trial_cost = np.inf
        if trial_cost <= cost:
            stalled = trial_cost == cost           # rounding: the step changes nothing any more
            x, model, cost = trial_x, trial, trial_cost
            r, j = residuals(model, obs, names)
            damping = max(damping / 10, 1e-12)
            left = _left_to_gain(j, r)
            if left <= max(CONVERGED * cost, floor) or stalled and left <= STALLED * cost:
                status = "converged"
                break
        else:
            damping *= 10
            if damping > 1e12:
                status = "converged" if np.linalg.norm(j.T @ r) <= 1e-9 * (1 + cost) else "max-iterations"
                break
    return _result(model, obs, names, j, cost, it, status, noise_known)


def _left_to_gain(j, r) -> float:
    """The cost decrease a full Gauss-Newton step would predict from here: ``−gᵀδ`` with ``Nδ = −g``."""
    grad = j.T @ r
    return float(-grad @ _damped_step(j.T @ j, grad, 1e-12))


def _damped_step(normal, grad, damping):
    scale = np.sqrt(np.diag(normal)) + 1e-300
    scaled = normal / np.outer(scale, scale) + damping * np.eye(len(grad))
    return -np.linalg.solve(scaled, grad / scale) / scale


def _result(model, obs, names, j, cost, iterations, status, noise_known) -> KlipperFit:
    dof = obs.n_equations - len(names)
    noise_scale = float(np.sqrt(cost / dof)) if dof > 0 else float("nan")
    covariance = np.linalg.pinv(j.T @ j)
    if not noise_known and dof > 0:
        covariance = covariance * noise_scale ** 2
    sse = height_sse(model, obs.heights, obs.height_stable) if obs.heights is not None else 0.0
    message = (f"{status} after {iterations} iterations, cost {cost:.6g}, {dof} degrees of freedom"
               + (f", noise scale {noise_scale:.3g}" if dof > 0 else ""))
    return KlipperFit(model=model, names=names, std=np.sqrt(np.clip(np.diag(covariance), 0, None)),
                      covariance=covariance, cost=cost, height_sse=sse, dof=dof, noise_scale=noise_scale,
                      iterations=iterations, status=status, message=message)


@dataclass(frozen=True)
class Projection:
    """Klipper's reduced model nearest to a delta over its printable disc, and what it leaves."""

    fit: KlipperFit
    n_points: int                 # tool points on the bed the projection used
    height_error_max: float       # mm: the largest |height error| on the bed within print_radius
    height_error_rms: float       # mm
    xy_error_max: float           # mm: the largest horizontal position error


def disc_grid(radius: float, rings: int = 8) -> np.ndarray:
    """(k, 2) the centre and ``rings`` rings of points (6 more on each ring) filling the disc of ``radius``."""
    pts = [np.zeros((1, 2))]
    for k in range(1, rings + 1):
        a = np.linspace(0.0, 2 * np.pi, 6 * k, endpoint=False) + (k % 2) * np.pi / (6 * k)
        pts.append(radius * k / rings * np.column_stack([np.cos(a), np.sin(a)]))
    return np.vstack(pts)


def project_to_klipper(robot, rings: int = 8) -> Projection:
    """Fit Klipper's 10 geometry numbers (radius, three angles, arms, endstops) to ``robot``'s tool positions.

    ``robot``: a :class:`gcal.model.delta.LinearDelta`. The tool is
    put on the bed at the points of :func:`disc_grid` over ``print_radius``;
    the full model gives the readings (with the effector's tilt); the reduced
    model is fitted to the tool's bed-frame position at those readings, all
    three coordinates, by least squares. Its height error on the bed is what
    a bed mesh would still have to absorb.
    """
    axes, origin = robot.bed_frame()
    xy = disc_grid(robot.print_radius, rings)
    bed_points = np.column_stack([xy, np.zeros(len(xy))])
    tool = origin + bed_points @ axes.T
    q, _ = robot.readings_at(tool)
    stable = q * 1e3                                # the reduced model's "steps" are millimetres here
    start = reduced_start(robot)
    names = ("delta_radius", "angle_a", "angle_b", "angle_c", "endstop_a", "endstop_b", "endstop_c",
             "arm_a", "arm_b", "arm_c")
    obs = Observations(points=bed_points * 1e3, point_stable=stable)
    fit = fit_reduced(start, obs, names)
    err = fit.model.position(stable) - bed_points * 1e3
    return Projection(fit=fit, n_points=len(xy), height_error_max=float(np.max(np.abs(err[:, 2]))),
                      height_error_rms=float(np.sqrt(np.mean(err[:, 2] ** 2))),
                      xy_error_max=float(np.max(np.linalg.norm(err[:, :2], axis=1))))


def reduced_start(robot) -> KlipperDelta:
    """Klipper's numbers read off the geometry as if every parallelogram were exact (the fit's start), mm."""
    axes, origin = robot.bed_frame()
    carriage = (robot.rail_points + robot.offsets[:, None] * robot.rail_directions
                + robot.carriage_joints.mean(axis=1) - robot.effector_joints.mean(axis=1) - origin) @ axes
    angles = np.degrees(np.arctan2(carriage[:, 1], carriage[:, 0])) % 360.0
    radius = float(np.mean(np.linalg.norm(carriage[:, :2], axis=1))) * 1e3
    arms = robot.rod_lengths.mean(axis=1) * 1e3
    heights = carriage[:, 2] * 1e3
    if not np.all(arms > radius):
        raise Unreachable(f"robot {robot.name!r}: its rods are shorter than its tower radius")
    endstops = heights - np.sqrt(arms ** 2 - radius ** 2)
    return KlipperDelta(radius, tuple(angles), tuple(arms), tuple(endstops), (1.0, 1.0, 1.0))


def noise_interval(dof: int, level: float = 0.95) -> tuple[float, float]:
    """How well a fit's own noise estimate knows the noise: the true σ lies in ``[a, b]·σ̂`` with probability ``level``.

    ``σ̂² = χ²/dof`` with ``χ² ~ σ²·χ²(dof)``, so ``σ/σ̂ = √(dof/χ²)``.
    """
    from gcal.estimation.chi2 import quantile
    if dof < 1:
        raise ValueError(f"noise_interval: needs at least one degree of freedom, got {dof}")
    tail = (1.0 - level) / 2.0
    return float(np.sqrt(dof / quantile(1.0 - tail, dof))), float(np.sqrt(dof / quantile(tail, dof)))


def dof_for_noise_within(fraction: float = 0.2, level: float = 0.95) -> int:
    """The fewest degrees of freedom for which :func:`noise_interval` lies within ``1 ± fraction``."""
    dof = 1
    while True:
        low, high = noise_interval(dof, level)
        if low >= 1.0 - fraction and high <= 1.0 + fraction:
            return dof
        dof += 1
