"""Distance between two configurations' tool points, ``‖T_k·o − T_j·o‖ = d_k`` (m): a measurement over two poses.

As a caliper measures it on a printed object (Klipper's ``DELTA_ANALYZE``), or
a length standard between two stops of the platform. ``o`` is the measured
point in ``F_E``: the tool point (``o = 0``) for this type. Row ``k`` of the
campaign carries the distance ``d_k`` (column ``distance``) and the partner
configuration ``j = k + distance_to`` (column ``distance_to``: a non-zero
whole number of rows, +1 for the next row). Each configuration takes part in
at most one distance, so the poses of a distance are eliminated as one pair
(:mod:`gcal.estimation.schur`). One equation per distance; no unknown of the
geometry: the readings tie both poses to the geometry.
"""
import numpy as np

from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors._custom import custom_factor, no_geometry, pose_arrays
from gcal.factors.measurement import Block, Measurement, NoiseKey, add_noise, diagonal
from gcal.model.lie import skew

MAX_PARTNER = 1e7     # rows between a distance's two configurations


def predict_distance(R1, t1, R2, t2, ee_p_point, H=None):
    """``(n,)`` distances ``‖R1·o + t1 − (R2·o + t2)‖`` between the point ``o`` (3,) of two poses, m.

    ``H`` receives ``[dd/dξ1 (n, 6), dd/dξ2 (n, 6)]`` with ``ξ = [ω, v]`` each pose's right perturbation:
    ``dp/dξ = [−R[o]×, R]`` and ``dd/dp1 = −dd/dp2 = uᵀ``, ``u`` the unit vector from the second point to the first.
    """
    w = (R1 @ ee_p_point + t1) - (R2 @ ee_p_point + t2)
    d = np.linalg.norm(w, axis=-1)
    if H is not None:
        u = w / d[:, None]
        o_hat = skew(ee_p_point)
        uR1, uR2 = np.einsum("ni,nij->nj", u, R1), np.einsum("ni,nij->nj", u, R2)
        H[:] = [np.concatenate([-uR1 @ o_hat, uR1], axis=-1), np.concatenate([uR2 @ o_hat, -uR2], axis=-1)]
    return d


def residual_distance(R1, t1, R2, t2, measured):
    """Error ``(n, 1)`` = predicted − measured distance of the tool points, ``H_1 (n, 1, 6)``, ``H_2 (n, 1, 6)``."""
    H = []
    e = predict_distance(R1, t1, R2, t2, np.zeros(3), H) - measured
    return e[:, None], H[0][:, None, :], H[1][:, None, :]


def make_distance_factor(pose_key, partner_key, geometry_key, measured, n_geometry, noise_model):
    """Factor on (``Pose3``, ``Pose3``, geometry) for one measured distance ``measured`` (m).

    The geometry key is an argument (its Jacobian is zero) so that the factor has the same keys
    as the batched block; ``n_geometry`` its dimension.
    """
    d = np.array([float(measured)])

    def evaluate(values):
        e, H1, H2 = residual_distance(*pose_arrays(values, pose_key), *pose_arrays(values, partner_key), d)
        return e, (H1, H2, np.zeros((1, 1, n_geometry)))

    return custom_factor(noise_model, (pose_key, partner_key, geometry_key), evaluate)


def partners(campaign) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, partner rows)`` ``(m,)`` of the campaign's distances (0-based configuration indices)."""
    values = campaign.measurements["distance"]
    rows = np.flatnonzero(np.all(np.isfinite(values), axis=1))
    step = values[rows, 1]
    other = rows + np.where(step == np.round(step), step, 0).astype(int)
    bad = (step != np.round(step)) | (step == 0) | (other < 0) | (other >= campaign.n)
    if bad.any() or np.unique(np.r_[rows, other]).size != 2 * rows.size:   # as read_campaign checks a file
        MEASUREMENT.check_values(values, "campaign")
    return rows, other


def paired_rows(q, distance, partner_q):
    """Rows that give a distance with both configurations' readings (the delta campaign's ``distance`` and
    ``distance_q1 …``) as gcal's campaign keeps them: each such row, then its partner on a row of its own.

    ``q`` ``(n, k)``, ``distance`` ``(n,)`` (NaN: none), ``partner_q`` ``(n, k)``. Returns
    ``(q (n + m, k), values (n + m, 2), source (n + m,))``: the readings, the ``distance, distance_to`` columns
    (``distance_to = 1`` on a distance's row, NaN elsewhere) and the input row each output row comes from.
    """
    q, d, q2 = np.atleast_2d(q), np.asarray(distance, dtype=float), np.atleast_2d(partner_q)
    has = np.isfinite(d)
    source = np.repeat(np.arange(len(d)), np.where(has, 2, 1))
    second = np.r_[False, source[1:] == source[:-1]]          # the partner row after its distance's row
    values = np.full((len(source), 2), np.nan)
    first = has[source] & ~second
    values[first] = np.column_stack([d[source[first]], np.ones(int(first.sum()))])
    return np.where(second[:, None], q2[source], q[source]), values, source


class Distance(Measurement):
    """The distance between the tool points of two configurations."""

    def check_values(self, values, where):
        rows = np.flatnonzero(np.isfinite(values[:, 0]) | np.isfinite(values[:, 1]))
        n = len(values)
        taken = np.full(n, -1)
        for k in rows:
            d, step = values[k]
            if not (np.isfinite(d) and np.isfinite(step)):
                raise GcalInputError(f"{where}: row {k + 1}: 'distance' and 'distance_to' go together")
            if not d > 0:
                raise GcalInputError(f"{where}: row {k + 1}, column 'distance': must be positive, got {d!r}")
            j = k + int(step)
            if step != int(step) or step == 0 or not 0 <= j < n:
                raise GcalInputError(f"{where}: row {k + 1}, column 'distance_to': must be a non-zero whole number "
                                     f"of rows to another row of the campaign (1…{n}), got {step!r}")
            for row in (k, j):
                if taken[row] >= 0:
                    raise GcalInputError(f"{where}: row {k + 1}, column 'distance_to': row {row + 1} is already in "
                                         f"the distance of row {taken[row] + 1}; a configuration may take part in "
                                         "one distance")
                taken[row] = k

    def row_mask(self, campaign):
        return np.all(np.isfinite(campaign.measurements[self.field]), axis=1)

    def equations(self, campaign):
        return self.row_mask(campaign).astype(int)

    def equations_per_configuration(self, spec):
        return 0.5                                  # one distance per two configurations

    def column_bound(self, column):
        return MAX_PARTNER if column == "distance_to" else self.bound

    def sigma_columns(self, n_legs):
        return ("sigma_distance",)

    def subset(self, values, rows):
        """The rows ``rows`` of ``values``, each partner counted anew; a distance whose partner is left out drops."""
        rows = np.asarray(rows)
        at = np.full(len(values), -1)
        at[rows] = np.arange(len(rows))
        out = values[rows].copy()
        given = np.all(np.isfinite(out), axis=1)
        partner = np.where(given, rows + np.where(given, out[:, 1], 0).astype(int), 0)
        kept = given & (at[partner] >= 0)
        out[~kept] = np.nan
        out[kept, 1] = at[partner[kept]] - np.flatnonzero(kept)
        return out

    def blocks(self, problem, state):
        rows, other = partners(problem.campaign)
        if not rows.size:
            return []
        e, H1, H2 = residual_distance(state.world_R_ee[rows], state.world_t_ee[rows], state.world_R_ee[other],
                                      state.world_t_ee[other], problem.campaign.measurements["distance"][rows, 0])
        return [Block(self.name, rows, e, H1, no_geometry((len(rows), 1, problem.layout.size)),
                      problem.noise.distance, geometry=False, sigmas=self.block_sigmas(problem, rows),
                      partner=other, H_partner=H2)]

    def touches_geometry(self, layout):
        return False

    def factors(self, problem):
        c, P = problem.campaign, problem.layout.size
        sigmas = self.factor_sigmas(problem, partners(c)[0])
        return [make_distance_factor(keys.pose(k), keys.pose(j), keys.GEOMETRY, c.measurements["distance"][k, 0], P,
                                     diagonal(s))
                for (k, j), s in zip(zip(*partners(c)), sigmas)]

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None, spec=None):
        """Configuration ``2i`` measures its distance to ``2i + 1`` (an odd last one measures none)."""
        n = len(world_t_ee)
        first = np.arange(0, n - 1, 2)
        first = first[which[first, 0] & which[first + 1, 0]]
        out = np.full((n, 2), np.nan)
        d = predict_distance(world_R_ee[first], world_t_ee[first], world_R_ee[first + 1], world_t_ee[first + 1],
                             np.zeros(3))
        out[first, 0] = add_noise(d, rng, noise, "distance")
        out[first, 1] = 1.0
        return out


MEASUREMENT = Distance(
    name="distance", field="distance", columns=("distance", "distance_to"), units="m", bound=1e4,
    noise=(NoiseKey("distance", 2e-5, "m", "distance between two configurations' tool points"),),
    methods=(("distance", ""),), label="distances", display_units="µm", display_scale=1e6, column_rank=8,
    over_two_poses=True)

