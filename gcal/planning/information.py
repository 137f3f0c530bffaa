"""The information a candidate configuration gives on the geometry, and the criteria of a design.

Information (scaled, whitened): every candidate ``k`` gives a square-root
information ``F_k`` ``(r, b + L)`` on the ``b`` identifiable parameters and the
``L`` lock variables, with its pose eliminated (the Schur complement of the
pose block: ``F_kᵀF_k = A_gᵀ(I − P_pose)A_g`` of its whitened rows, leg
readings included as noisy measurements, exactly the graph calibrate solves).
The geometry columns are divided by a prior scale (1 mm for lengths, 1 mrad
for angles), so every parameter is counted in units of the error it is
expected to have. The information of a design is ``M = Σ F_kᵀF_k``; lock
variables are shared by the configurations of their lock set, so they are
kept in ``M`` and marginalised when a criterion is evaluated:
the covariance of the geometry is the top-left ``b × b`` block of ``M⁻¹``.
docs/planning.md defines the criteria and gives their references.
"""
import math
from dataclasses import dataclass, replace

import numpy as np

from gcal.factors.locked_joint import lock_dimension
from gcal.factors.registry import geometry_vector
from gcal.analysis.design import frame_layout
from gcal.errors import GcalInputError
from gcal.factors import registry
from gcal.estimation.graph import Problem, initial_state, residual_blocks, row_sigmas
from gcal.model.kinematics import readings, solve_legs
from gcal.model.lie import Frames
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.planning.parallel import parallel_map
from gcal.model.parameters import is_angle
from gcal.planning.candidates import Candidates
from gcal.model.robot import Robot
from gcal.simulation.simulator import Workspace, measure, sample_poses

CRITERIA = {
    "d": "D-optimal (O1, Borm & Menq 1991): det(M)^(1/b), larger is better",
    "a": "A-optimal: mean predicted variance of the identifiable parameters, smaller is better",
    "e": "E-optimal (O3, Nahvi, Hollerbach & Hayward 1994): smallest singular value, larger is better",
    "o2": "inverse condition number (O2, Driels & Pathre 1990): smallest / largest singular value, larger is better",
    "o4": ("noise amplification index (O4, Nahvi & Hollerbach 1996): smallest² / largest singular value, "
           "larger is better"),
    "o5": "O5 (Sun & Hollerbach 2008): 1 / Σ 1/singular value, larger is better",
    "max-std": "largest predicted σ of the identifiable parameters (in prior units), smaller is better",
    "i": "I-optimal: mean predicted variance of the platform position over the workspace, smaller is better",
}
LENGTH_SCALE = 1e-3     # m: a length parameter counts in units of 1 mm (the error simulate gives a robot)
ANGLE_SCALE = 1e-3      # rad: an angle parameter counts in units of 1 mrad
CHUNK = 1000            # candidates per parallel task (fixed: the numbers do not depend on the workers)


@dataclass(frozen=True)
class Information:
    """Square-root information of every candidate, its pose eliminated."""

    F: np.ndarray                 # (K, r, b + L): whitened rows; geometry columns times `scale`
    names: tuple[str, ...]        # (b,) identifiable parameters, storage order
    scale: np.ndarray             # (b,) m or rad per unit of a geometry column
    lock_of: np.ndarray           # (K,) lock set id of each candidate, -1 outside lock sets
    lock_columns: dict            # {set id: slice of its lock variables in the columns of F}
    position_weight: np.ndarray   # (b, b) mean of J_xᵀJ_x over workspace poses x, J_x = dp_x/d(scaled geometry)

    @property
    def b(self) -> int:
        return len(self.names)


def parameter_scale(names, architecture: str) -> np.ndarray:
    """``(b,)`` prior scale of each parameter: LENGTH_SCALE (m) or ANGLE_SCALE (rad)."""
    return np.array([ANGLE_SCALE if is_angle(n, architecture) else LENGTH_SCALE for n in names])


def _chunk_information(item, *, robot, spec, layout, free, scale, noise, frame_origin):
    """``F`` ``(n, m − 6, b + d)`` of one chunk of candidates (all in one lock set, or none): a parallel task."""
    R, t, lock, lock_set, sigmas = item
    locks = {} if not lock[0] else {"lock": lock, "lock_set": lock_set}
    frames = {"frames": frame_origin} if layout.frame else {}
    campaign = replace(measure(robot, spec, R, t, **locks, **frames), sigmas=sigmas)   # the candidates' σ, if any
    problem = Problem(robot, campaign, layout, noise, frame_origin=frame_origin if layout.frame else None)
    state = initial_state(problem, guess=(R, t))
    blocks = residual_blocks(problem, state)
    n = len(t)
    pose, geom, lock_rows = [], [], []
    d = 0 if not lock[0] else (2 if lock[0][0] == "U" else 3)
    for b in blocks:
        if not np.array_equal(b.rows, np.arange(n)):
            raise ValueError("_chunk_information: every measurement must be taken at every configuration of a chunk")
        w = (1.0 / row_sigmas(b, noise))[..., None]
        pose.append(b.H_pose * w)
        geom.append(b.geom_free(free) * w * scale)
        lock_rows.append(b.H_lock * w if b.kind == "lock" else np.zeros(b.error.shape + (d,)))
    A_pose = np.concatenate(pose, axis=1)
    A_rest = np.concatenate([np.concatenate(geom, axis=1), np.concatenate(lock_rows, axis=1)], axis=2)
    Q, _ = np.linalg.qr(A_pose, mode="complete")
    return np.swapaxes(Q[:, :, 6:], -1, -2) @ A_rest          # Schur complement of the pose block, square root


def position_weight(robot: Robot, layout, free, scale, workspace: Workspace = Workspace(),
                    size: int = 2000, seed: int = 0) -> np.ndarray:
    """``(b, b)`` mean of ``J_xᵀJ_x`` over ``size`` workspace poses, ``J_x`` ``(3, b)`` the change of the
    platform position the robot reaches for fixed leg readings per unit of the scaled geometry.

    With it, ``tr(W·Σ)`` is the mean predicted variance (m²) of the positioning error over the
    workspace after calibration: the I-optimal criterion. ``layout``: the
    :class:`gcal.model.parameters.Layout` whose columns ``free`` are; the frame
    coordinates, if any, do not move the platform (their columns are zero).
    """
    from gcal.factors.leg_length import residual_leg_readings
    R, t = sample_poses(robot, size, np.random.default_rng([seed, 2]), workspace)
    g = geometry_vector(robot, layout)
    _, H_pose, H_geom = residual_leg_readings(R, t, g, layout, readings(R, t, robot))
    d_xi = -solve_legs(H_pose, H_geom[..., free] * scale)          # (size, 6, b): legs held, geometry moved
    J = R @ d_xi[:, 3:]                                             # t + R·v
    return np.einsum("kab,kac->bc", J, J) / size


def candidate_information(robot: Robot, spec: MethodSpec, candidates: Candidates, names, noise: Noise = Noise(),
                          *, workers: int | None = 1, scheduler: str | None = None,
                          workspace: Workspace = Workspace(), frame: bool = False,
                          frame_origin: Frames | None = None) -> Information:
    """:class:`Information` of every candidate, in chunks of CHUNK through :func:`gcal.planning.parallel.parallel_map`.

    ``frame``: the positions (poses) are measured in an instrument's frame, as
    ``calibrate --frame estimate`` solves them: the instrument frame's six
    chart coordinates (and for the pose method the target frame's six) are
    parameters (:func:`gcal.analysis.design.frame_layout`), and ``names`` are the
    identifiable ones of that layout. ``frame_origin``: the chart origins and
    the frames the candidates are measured in (default: the identity). The
    predicted covariance of the geometry does not depend on where the
    instrument stands: moving it by a rigid motion ``T`` maps every measured
    pose to ``T·M``, the chart at ``T·T0`` absorbs ``T``, and the whitened
    Jacobian is only rotated, so ``JᵀJ`` is the same; the planner therefore
    puts the instrument at the identity. The target frame is taken at ``F_E``:
    where a target sits on the platform does change what is measured, and so
    the prediction.
    """
    two = [m.name for m in registry.serving(spec.method) if m.over_two_poses]
    if two:
        raise GcalInputError(f"method {spec.method!r} cannot be planned: a {two[0]} ties two configurations, and "
                             "the planner weighs each candidate configuration on its own")
    layout = frame_layout(spec) if frame else spec.layout()
    free = layout.indices(sorted(names, key=layout.names.index))
    names = tuple(layout.names[j] for j in free)
    scale = parameter_scale(names, spec.architecture)
    b = len(names)
    lock_columns, top = {}, b
    for s, (kind, _, _) in candidates.lock_sets().items():
        d = lock_dimension(kind)
        lock_columns[s] = slice(top, top + d)
        top += d
    chunks = []
    for s in np.unique(candidates.lock_set):
        rows = np.flatnonzero(candidates.lock_set == s)
        chunks += np.array_split(rows, math.ceil(rows.size / CHUNK))   # never a chunk of one row when rows ≥ 2
    items = [(candidates.world_R_ee[c], candidates.world_t_ee[c], tuple(candidates.lock[i] for i in c),
              candidates.lock_set[c], {k: v[c] for k, v in candidates.sigmas.items()}) for c in chunks]
    parts = parallel_map(_chunk_information, items, workers=workers, scheduler=scheduler,
                         robot=robot, spec=spec, layout=layout, free=free, scale=scale, noise=noise,
                         frame_origin=frame_origin)
    r = max(p.shape[1] for p in parts)
    F = np.zeros((candidates.n, r, top))
    for rows, part in zip(chunks, parts):
        s = candidates.lock_set[rows[0]]
        cols = np.r_[np.arange(b), np.arange(top)[lock_columns[s]]] if s >= 0 else np.arange(b)
        F[rows[:, None, None], np.arange(part.shape[1])[None, :, None], cols[None, None, :]] = part
    # The lock variables are whitened by the lock play (1e-6 rad): their information is some 1e6
    # times the geometry's, and M⁻¹ would lose that many digits. Their columns are rescaled to the
    # geometry's RMS; a nuisance variable's scale does not change the marginal of the geometry.
    if top > b:
        rms = np.sqrt(np.mean(F ** 2, axis=(0, 1)))
        F[:, :, b:] *= np.sqrt(np.mean(rms[:b] ** 2)) / np.where(rms[b:] > 0, rms[b:], 1.0)
    return Information(F, names, scale, candidates.lock_set.copy(), lock_columns,
                       position_weight(robot, layout, free, scale, workspace))


# --- criteria -------------------------------------------------------------------------------------

def indices_of(covariance: np.ndarray, weight: np.ndarray | None = None) -> dict:
    """Every criterion's value for a scaled geometry covariance ``Σ`` ``(b, b)`` (``Σ⁻¹ = JᵀJ``).

    ``d``: det(Σ⁻¹)^(1/b); ``a``: mean diag Σ; ``e``: σ_min; ``o2``: σ_min/σ_max;
    ``o4``: σ_min²/σ_max; ``o5``: 1/Σ(1/σ_i); ``max-std``: max √diag Σ — with
    σ_i the singular values of the scaled, whitened Jacobian ``J``.
    """
    mu = np.linalg.eigvalsh(covariance)
    if mu[0] <= 0:
        return {c: float("nan") for c in CRITERIA}
    sv = 1.0 / np.sqrt(mu[::-1])     # ascending singular values
    return {"d": float(np.exp(-np.sum(np.log(mu)) / mu.size)), "a": float(np.mean(np.diag(covariance))),
            "e": float(sv[0]), "o2": float(sv[0] / sv[-1]), "o4": float(sv[0] ** 2 / sv[-1]),
            "o5": float(1.0 / np.sum(1.0 / sv)), "max-std": float(np.sqrt(np.max(np.diag(covariance)))),
            "i": float(np.sum(weight * covariance)) if weight is not None else float("nan")}


def geometry_covariance_of(M: np.ndarray, b: int) -> np.ndarray | None:
    """Top-left ``(b, b)`` block of ``M⁻¹`` (the lock variables marginalised), or None if the geometry is not
    identified (``M`` not positive definite, or its geometry marginal's condition number above 1e12)."""
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None
    Linv = np.linalg.solve(L, np.eye(len(M)))
    cov = (Linv.T @ Linv)[:b, :b]
    mu = np.linalg.eigvalsh(cov)
    return cov if mu[0] > 1e-12 * mu[-1] else None


def geometry_covariance(info: Information, rows) -> np.ndarray | None:
    """Scaled covariance ``(b, b)`` of the geometry from candidates ``rows``, or None if not identified."""
    Fs = info.F[np.asarray(rows)].reshape(-1, info.F.shape[2])
    return geometry_covariance_of(Fs.T @ Fs, info.b)
