"""The gauge of a calibration: what the campaign's own information determines, or the user's admissible choice.

The parameters the campaign cannot determine are held at their nominal
values (the paper's convention). They come from the campaign's marginal
information at the nominal robot (:func:`gcal.identify.campaign_identifiability`),
never from a simulated design; a design of the campaign's rows
(:mod:`gcal.design`) is only the reference that says whether the campaign
identifies as much as its method can, and if not what to add.
"""
from dataclasses import replace

from gcal.design import check_enough_data, reference_identifiability, saturating_rows
from gcal.graph import Problem, State, initial_state
from gcal.identify import Identifiability, campaign_identifiability, equations, hold


def campaign_gauge(problem: Problem, state: State, *, method: str, order, gauge) -> Identifiability:
    """The campaign's identifiability at the nominal ``state`` (``method``: a label), with ``gauge`` held if given.

    ``state``: :func:`gcal.graph.initial_state` of ``problem`` (its poses are reused, not found again).

    ``gauge``: parameter names to hold, checked admissible (:func:`gcal.identify.hold`);
    no check of the method's rank then: the user chose.

    Without a gauge the campaign's saturating rows (:func:`gcal.design.saturating_rows`,
    about eight equations per parameter) are analysed first: more rows add
    information, so when those reach the rank of the method's reference
    (:func:`gcal.design.reference_identifiability`) the whole campaign has
    that rank and the same null space, hence the same sets. Otherwise the
    whole campaign is analysed, and checked (:func:`gcal.design.check_enough_data`).
    """
    if gauge is not None:
        return hold(campaign_identifiability(problem, state, method=method, order=order), gauge)
    reference = reference_identifiability(problem, method=method, order=order)
    rows = saturating_rows(problem.campaign, problem.layout.size)
    if rows.size < problem.campaign.n:
        sub = replace(problem, campaign=problem.campaign.subset(rows))
        poses = (state.world_R_ee[rows], state.world_t_ee[rows])
        part = campaign_identifiability(sub, initial_state(sub, poses=poses), method=method, order=order)
        if part.rank >= reference.rank:
            return replace(part, n_configurations=problem.campaign.n, n_equations=equations(problem.campaign))
    ident = campaign_identifiability(problem, state, method=method, order=order)
    check_enough_data(problem, ident, reference, method=method, order=order)
    return ident
