"""The gauge of a calibration: what the campaign's own information determines, or the user's admissible choice.

The parameters the campaign cannot determine are held at their nominal
values (the paper's convention). They come from the campaign's marginal
information at the nominal robot (:func:`gcal.estimation.identifiability.campaign_identifiability`),
never from a simulated design; a design of the campaign's rows
(:mod:`gcal.analysis.design`) is only the reference that says whether the campaign
identifies as much as its method can, and if not what to add.
"""
from dataclasses import replace
from typing import Protocol

import numpy as np

from gcal.factors.locked_joint import lock_dimension
from gcal.estimation.graph import Problem, State, initial_state
from gcal.estimation.identifiability import Identifiability, campaign_identifiability, equations, hold
from gcal.io.campaign import Campaign

# Equations per parameter beyond which more rows of the same kinds add no rank (:func:`saturating_rows`).
SATURATION = 8


class Reference(Protocol):
    """What a method identifies with enough data, and the check that a campaign reaches it.

    :data:`gcal.analysis.design.SIMULATED_REFERENCE` gives both from
    simulated designs; the estimation layer only calls them.
    """

    def identifiability(self, problem: Problem, *, method: str, order) -> Identifiability: ...

    def check(self, problem: Problem, ident: Identifiability, reference: Identifiability, *, method: str,
              order) -> None: ...


def saturating_rows(campaign: Campaign, n_params: int) -> np.ndarray:
    """Rows of ``campaign`` that give a design the rank of the whole campaign's design.

    Rows are grouped by what they measure (pose, position, inclinometers,
    which encoder angles, which lock set); of each group the first rows are
    kept, up to :data:`SATURATION` equations per parameter. A larger design
    of the same kinds of rows has the same rank; it only costs more.
    """
    n = campaign.n
    eq = (6 * campaign.has_pose + 3 * (campaign.has_position & ~campaign.has_pose) + 2 * campaign.has_alpha
          + campaign.encoder_mask.reshape(n, -1).sum(axis=1))
    lock_dims = np.zeros(n, dtype=int)
    for kind, _, rows in campaign.lock_sets().values():
        lock_dims[rows] = lock_dimension(kind)
    bits = np.column_stack([campaign.has_pose, campaign.has_position, campaign.has_alpha,
                            campaign.encoder_mask.reshape(n, -1)]).astype(np.int64)
    key = bits @ (1 << np.arange(bits.shape[1], dtype=np.int64)) + (campaign.lock_set.astype(np.int64) + 1 << 15)
    _, group = np.unique(key, return_inverse=True)
    order = np.argsort(group, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(group[order]) > 0])
    rank_in_group = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    cap = np.ceil(SATURATION * n_params / np.maximum(eq + lock_dims, 1)[order]).astype(int)
    return np.sort(order[rank_in_group < cap])



def campaign_gauge(problem: Problem, state: State, *, method: str, order, gauge,
                   reference: Reference | None = None) -> Identifiability:
    """The campaign's identifiability at the nominal ``state`` (``method``: a label), with ``gauge`` held if given.

    ``state``: :func:`gcal.estimation.graph.initial_state` of ``problem`` (its poses are reused, not found again).

    ``gauge``: parameter names to hold, checked admissible (:func:`gcal.estimation.identifiability.hold`);
    no check of the method's rank then: the user chose.

    Without a gauge and without a ``reference`` the whole campaign is analysed.
    With a ``reference`` the campaign's saturating rows (:func:`saturating_rows`,
    about eight equations per parameter) are analysed first: more rows add
    information, so when those reach the rank of the method's reference
    the whole campaign has that rank and the same null space, hence the same
    sets. Otherwise the whole campaign is analysed, and checked by the reference.
    """
    if gauge is not None:
        return hold(campaign_identifiability(problem, state, method=method, order=order), gauge)
    if reference is None:
        return campaign_identifiability(problem, state, method=method, order=order)
    expected = reference.identifiability(problem, method=method, order=order)
    rows = saturating_rows(problem.campaign, problem.layout.size)
    if rows.size < problem.campaign.n:
        sub = replace(problem, campaign=problem.campaign.subset(rows))
        poses = (state.world_R_ee[rows], state.world_t_ee[rows])
        part = campaign_identifiability(sub, initial_state(sub, poses=poses), method=method, order=order)
        if part.rank >= expected.rank:
            return replace(part, n_configurations=problem.campaign.n, n_equations=equations(problem.campaign))
    ident = campaign_identifiability(problem, state, method=method, order=order)
    reference.check(problem, ident, expected, method=method, order=order)
    return ident
