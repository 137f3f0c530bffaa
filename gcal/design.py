"""Simulated designs of a campaign's rows: what its method identifies with enough well-spread configurations.

A design is a noise-free campaign of random configurations of the nominal
robot that measures what a campaign measures (:func:`gcal.simulate.simulate_design`).
Planning uses it; calibration uses it only as the reference of
:func:`check_enough_data` (does the campaign identify as much as its method
can?), never for its gauge, which comes from the campaign's own information
(:func:`gcal.identify.campaign_identifiability`).
"""
import math
from dataclasses import replace

import numpy as np

from gcal.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.graph import Problem, initial_state
from gcal.identify import Identifiability, equations, identify_problem
from gcal.simulate import simulate_design


# A design gets this many equations per parameter from each kind of row (its rank has saturated
# long before: the position method gains two ranks per configuration after the seventh).
SATURATION = 8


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
        lock_dims[rows] = 2 if kind == "U" else 3
    bits = np.column_stack([campaign.has_pose, campaign.has_position, campaign.has_alpha,
                            campaign.encoder_mask.reshape(n, -1)]).astype(np.int64)
    key = bits @ (1 << np.arange(bits.shape[1], dtype=np.int64)) + (campaign.lock_set.astype(np.int64) + 1 << 15)
    _, group = np.unique(key, return_inverse=True)
    order = np.argsort(group, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(group[order]) > 0])
    rank_in_group = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    cap = np.ceil(SATURATION * n_params / np.maximum(eq + lock_dims, 1)[order]).astype(int)
    return np.sort(order[rank_in_group < cap])


def design_identifiability(problem: Problem, *, method: str, order=None, seed: int = 0,
                           repeat: int = 1) -> Identifiability:
    """Identifiability of the campaign's design at the nominal robot.

    A noise-free campaign of random configurations that measures what the
    campaign measures (:func:`gcal.simulate.simulate_design`) is analysed, as
    the paper does (legs exact, :func:`gcal.identify.identify_problem`), on
    the rows :func:`saturating_rows` keeps: what the campaign's method
    identifies, whatever the campaign's own configurations are.
    """
    template = problem.campaign
    rows = saturating_rows(template, problem.layout.size)
    if rows.size < template.n:
        template = template.subset(rows)
    design, R, t = simulate_design(problem.robot, template, np.random.default_rng(seed), repeat=repeat)
    dp = Problem(problem.robot, design, problem.layout, problem.noise)
    return identify_problem(dp, initial_state(dp, guess=(R, t)), method=method, order=order)


def _design_of(problem: Problem, n: int, seed: int, *, method: str, order=None) -> Identifiability:
    """A design of ``n`` configurations of the campaign's rows, taken in turn (:func:`design_identifiability`)."""
    sub = replace(problem, campaign=problem.campaign.subset(np.arange(n) % problem.campaign.n))
    return design_identifiability(sub, method=method, order=order, seed=seed)


def _equations_per_row(campaign: Campaign) -> float:
    return max(equations(campaign) / campaign.n, 1e-9)


def reference_identifiability(problem: Problem, *, method: str, order=None) -> Identifiability:
    """What the campaign's method identifies with enough data: the reference of :func:`check_enough_data`.

    A design of the campaign's rows, taken in turn, with at least as many
    configurations as the campaign and about eight equations per parameter.
    """
    n_full = max(problem.campaign.n,
                 math.ceil(SATURATION * problem.layout.size / _equations_per_row(problem.campaign)))
    return _design_of(problem, n_full, seed=1, method=method, order=order)


def check_enough_data(problem: Problem, ident: Identifiability, reference: Identifiability, *, method: str,
                      order=None) -> None:
    """One clear error when the campaign identifies fewer parameters than its method can.

    ``ident``: the campaign's own identifiability
    (:func:`gcal.identify.campaign_identifiability`); ``reference``:
    :func:`reference_identifiability`. When a design of the campaign's size
    reaches the reference rank, the campaign's configurations are too close
    together (or too special) and the error names what they cannot
    estimate. Otherwise there are too few: the number needed is found by
    growing such a design until it reaches the reference rank (counting
    equations is not enough: the position method gains only two ranks per
    configuration after the seventh).
    """
    if ident.rank >= reference.rank:
        return
    template = problem.campaign
    per_row = _equations_per_row(template)
    n_full = max(template.n, math.ceil(SATURATION * problem.layout.size / per_row))
    head = f"{template.n} configurations identify {ident.rank} parameters, the method identifies {reference.rank}"
    if n_full == template.n or _design_of(problem, template.n, 2, method=method, order=order).rank >= reference.rank:
        missing = [n for n in reference.identifiable if n in set(ident.non_identifiable)]
        raise GcalInputError(f"the campaign's configurations are too close together for method {method}: {head}; "
                             f"they cannot estimate {', '.join(missing)}. Add configurations that move the robot "
                             "more (in position and orientation), or hold more parameters (gauge)")
    lo, hi = template.n, n_full                         # rank at lo < reference.rank <= rank at hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        enough = _design_of(problem, mid, 2, method=method, order=order).rank >= reference.rank
        lo, hi = (lo, mid) if enough else (mid, hi)
    raise GcalInputError(f"too few configurations for method {method}: {head}; "
                         f"it needs at least {hi} configurations (about "
                         f"{math.ceil(4 * problem.layout.size / per_row)} for four equations per parameter)")
