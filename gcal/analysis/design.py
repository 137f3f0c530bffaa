"""Simulated designs: what a method identifies on a robot, and what a campaign's rows could identify.

A design is a noise-free campaign of random configurations of the nominal
robot. :func:`identify_method` analyses one of a method (QR in the priority
order, §3); :func:`condition_curve` follows its condition number over the
campaign size, :func:`predicted_std` the σ each identifiable parameter would
have. The paper's table (:mod:`gcal.analysis.paper`), the planner and the reports
build on these.

:func:`design_identifiability` analyses a design that measures what a given
campaign measures (:func:`gcal.simulation.simulator.simulate_design`). Calibration uses
it only as the reference of :func:`check_enough_data` (does the campaign
identify as much as its method can?), never for its gauge, which comes from
the campaign's own information (:func:`gcal.estimation.identifiability.campaign_identifiability`).
"""
import math
import pickle
from dataclasses import replace

import numpy as np

from gcal.analysis.directions import name_directions
from gcal.factors.locked_joint import lock_dimension
from gcal.io.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.gauge import SATURATION, saturating_rows
from gcal.estimation.identifiability import Identifiability, equations, geometry_jacobian, identify_problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import Robot
from gcal.simulation.simulator import Workspace, simulate_campaign, simulate_design


def identify_method(robot: Robot, spec: MethodSpec, n_configs: int | None = None, seed: int = 0,
                    workspace: Workspace = Workspace(), order=None, frame: bool = False) -> Identifiability:
    """Identifiability of ``spec`` on ``robot`` from a noise-free simulated campaign.

    ``n_configs`` defaults to :meth:`MethodSpec.default_configurations` (about four
    equations per parameter, the paper's choice; twice that for a single encoder angle).
    ``frame``: the positions (poses) are measured in an instrument's frame
    (and of a target frame on the platform), six (twelve) more unknowns
    (:func:`frame_layout`); by default in ``F_-1``, the paper's convention.
    """
    layout = frame_layout(spec) if frame else spec.layout()
    if n_configs is not None:
        n = n_configs
    elif frame:   # four equations per parameter, the frames' included
        n = math.ceil(4 * layout.size / spec.equations_per_configuration)
    else:
        n = spec.default_configurations()
    campaign, _, _ = simulate_campaign(robot, spec, n, np.random.default_rng(seed), workspace=workspace)
    problem = Problem(robot, campaign, layout)
    ident = identify_problem(problem, initial_state(problem), method=spec.describe(), order=order)
    return replace(ident, directions=name_directions(ident, robot))


def frame_layout(spec: MethodSpec):
    """``spec``'s layout with the instrument frame, and for the pose method the target frame."""
    if spec.method not in ("pose", "position", "reflectors"):
        raise GcalInputError(f"an instrument frame is estimated for methods that measure positions or poses "
                             f"(position, pose, reflectors), not {spec.method!r}; use --frame base")
    return replace(spec.layout(), frame=True, target=spec.method == "pose")


def _minimum_configurations(spec: MethodSpec, rank: int) -> int:
    """Fewest configurations with as many equations as identifiable parameters (legs exact)."""
    n = math.ceil(rank / spec.equations_per_configuration)
    if spec.method == "locked":
        n += len(spec.locked)           # each lock set spends one configuration on its shared unknown
        n = max(n, 2 * len(spec.locked))
    return n


def condition_curve(robot: Robot, spec: MethodSpec, full_rank: int, *, seed: int = 0,
                    workspace: Workspace = Workspace(), n_points: int = 6, max_multiple: float = 8.0,
                    progress=None) -> dict:
    """Condition number of the identifiable columns of W against the number of configurations.

    The sizes run geometrically from the smallest campaign that reaches
    ``full_rank`` to ``max_multiple`` × the paper's size (four equations per
    parameter). Returns ``{"n": [...], "condition_number": [...], "rank": [...]}``.
    """
    n_lo = _minimum_configurations(spec, full_rank)
    n_hi = max(int(round(max_multiple * spec.paper_configurations())), n_lo + 1)
    first = None
    for n in range(n_lo, n_lo + 10):    # a random minimal campaign may miss the rank by chance
        ident = identify_method(robot, spec, n, seed, workspace)
        if ident.rank >= full_rank:
            n_lo, first = n, ident
            break
    sizes = sorted(set(int(round(x)) for x in np.geomspace(n_lo, n_hi, max(n_points, 2))))
    out = {"n": [], "condition_number": [], "rank": []}
    for n in sizes:
        if progress:
            progress(f"condition number: {spec.describe()}, {n} configurations")
        ident = first if (first is not None and n == n_lo) else identify_method(robot, spec, n, seed, workspace)
        out["n"].append(n)
        out["condition_number"].append(ident.condition_number)
        out["rank"].append(ident.rank)
    return out


def predicted_std(robot: Robot, spec: MethodSpec, ident, *, seed: int = 0, workspace: Workspace = Workspace(),
                  noise: Noise = Noise()) -> dict:
    """Predicted 1-σ of each identifiable parameter, ``{name: σ}`` (m, rad for angles).

    The campaign of :func:`identify_method` (same size and seed) is
    linearized at the nominal robot with every measurement weighted by
    ``noise``; the poses and lock set variables are eliminated
    (:func:`gcal.estimation.identifiability.geometry_jacobian`) and ``σ = sqrt(diag((W₁ᵀW₁)⁻¹))``
    over the identifiable columns ``W₁`` (the others held at nominal).
    """
    campaign, _, _ = simulate_campaign(robot, spec, ident.n_configurations, np.random.default_rng(seed),
                                       workspace=workspace)
    problem = Problem(robot, campaign, spec.layout(), noise)
    W = geometry_jacobian(problem, initial_state(problem))
    free = problem.layout.indices(ident.identifiable)
    R = np.linalg.qr(W[:, free], mode="r")
    Rinv = np.linalg.solve(R, np.eye(len(free)))
    std = np.sqrt(np.sum(Rinv**2, axis=1))       # diag(R⁻¹R⁻ᵀ)
    return {name: float(s) for name, s in zip(ident.identifiable, std)}


# A design gets this many equations per parameter from each kind of row (its rank has saturated
# long before: the position method gains two ranks per configuration after the seventh).


def design_identifiability(problem: Problem, *, method: str, order=None, seed: int = 0,
                           repeat: int = 1) -> Identifiability:
    """Identifiability of the campaign's design at the nominal robot.

    A noise-free campaign of random configurations that measures what the
    campaign measures (:func:`gcal.simulation.simulator.simulate_design`) is analysed, as
    the paper does (legs exact, :func:`gcal.estimation.identifiability.identify_problem`), on
    the rows :func:`saturating_rows` keeps: what the campaign's method
    identifies, whatever the campaign's own configurations are.

    The analysis depends only on the robot, the layout, the noise, which
    columns each row measures and the lock sets (never on the readings), and
    its random configurations on ``seed``: it is made once for each of these
    and kept (:data:`_DESIGNS`), so a Monte Carlo run or a repeated
    calibration of one robot and method does not simulate it again.
    """
    template = problem.campaign
    rows = saturating_rows(template, problem.layout.size)
    if rows.size < template.n:
        template = template.subset(rows)
    key = _design_key(problem, template, method, order, seed, repeat)
    if key not in _DESIGNS:
        if len(_DESIGNS) >= 64:
            _DESIGNS.clear()
        design, R, t = simulate_design(problem.robot, template, np.random.default_rng(seed), repeat=repeat)
        dp = Problem(problem.robot, design, problem.layout, problem.noise)
        _DESIGNS[key] = identify_problem(dp, initial_state(dp, guess=(R, t)), method=method, order=order)
    return _DESIGNS[key]


_DESIGNS = {}   # design analyses already made, by _design_key


def _design_key(problem: Problem, c: Campaign, method: str, order, seed: int, repeat: int) -> bytes:
    """Everything a design of template ``c`` depends on, as bytes: which rows measure what, not the values."""
    masks = [(f, v.shape, np.packbits(np.isfinite(v)).tobytes()) for f, v in sorted(c.measurements.items())]
    return pickle.dumps((problem.robot, problem.layout, problem.noise, c.q.shape, c.lock, c.lock_set.tobytes(), masks,
                         method, None if order is None else tuple(order), seed, repeat))


def _design_of(problem: Problem, n: int, seed: int, *, method: str, order=None) -> Identifiability:
    """A design of ``n`` configurations of the campaign's rows, taken in turn (:func:`design_identifiability`)."""
    if n != problem.campaign.n:                         # else the campaign's own rows, in order
        problem = replace(problem, campaign=problem.campaign.subset(np.arange(n) % problem.campaign.n))
    return design_identifiability(problem, method=method, order=order, seed=seed)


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
    (:func:`gcal.estimation.identifiability.campaign_identifiability`); ``reference``:
    :func:`reference_identifiability`. When a design of the campaign's size
    reaches the reference rank, the campaign's configurations are too close
    together (or too special) and the error names what they cannot
    estimate. Otherwise there are too few: the number needed is found by
    growing such a design until it reaches the reference rank (counting
    equations is not enough: the position method gains only two ranks per
    configuration after the seventh).
    """
    template = problem.campaign
    per_row = _equations_per_row(template)
    # The χ² test needs more equations than unknowns: with the poses eliminated, ``per_row`` equations a row
    # against the identifiable parameters and the lock sets' shared angles.
    unknowns = reference.rank + sum(lock_dimension(kind) for kind, _, _ in problem.lock_sets.values())
    n_test = math.floor(unknowns / per_row + 1e-9) + 1
    if ident.rank >= reference.rank:
        if template.n >= n_test:
            return
        raise GcalInputError(f"too few configurations for method {method}: {template.n} configurations give "
                             f"{round(template.n * per_row)} equations for {unknowns} unknowns (with the poses "
                             f"eliminated), which leaves nothing to test the fit against the noise; it needs at least "
                             f"{n_test} configurations (about {math.ceil(4 * problem.layout.size / per_row)} for four "
                             "equations per parameter)")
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
                         f"it needs at least {max(hi, n_test)} configurations (about "
                         f"{math.ceil(4 * problem.layout.size / per_row)} for four equations per parameter)")


class SimulatedReference:
    """The gauge's reference (:class:`gcal.estimation.gauge.Reference`), from simulated designs of the campaign's rows.

    The estimation layer does not simulate: the API hands this to
    :func:`gcal.estimation.calibration.calibrate` so that a campaign that
    identifies less than its method can is refused with what to add.
    """

    identifiability = staticmethod(reference_identifiability)
    check = staticmethod(check_enough_data)


SIMULATED_REFERENCE = SimulatedReference()
