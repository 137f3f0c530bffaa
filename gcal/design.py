"""What a method identifies on a robot, and how well: analyses of simulated noise-free campaigns.

:func:`identify_method` simulates a campaign of random configurations and
analyses it (QR in the priority order, §3); :func:`condition_curve` follows
its condition number over the campaign size, :func:`predicted_std` the σ
each identifiable parameter would have. The paper's table
(:mod:`gcal.paper`), the planner and the reports build on these.
"""
import math
from dataclasses import replace

import numpy as np

from gcal.errors import GcalInputError
from gcal.graph import Problem, initial_state
from gcal.identify import Identifiability, geometry_jacobian, identify_problem
from gcal.methods import MethodSpec
from gcal.noise import Noise
from gcal.robot import Robot
from gcal.simulate import Workspace, simulate_campaign


def identify_method(robot: Robot, spec: MethodSpec, n_configs: int | None = None, seed: int = 0,
                    workspace: Workspace = Workspace(), order=None, frame: bool = False) -> Identifiability:
    """Identifiability of ``spec`` on ``robot`` from a noise-free simulated campaign.

    ``n_configs`` defaults to about four equations per parameter (the paper's choice).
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
    return identify_problem(problem, initial_state(problem), method=spec.describe(), order=order)


def frame_layout(spec: MethodSpec):
    """``spec``'s layout with the instrument frame, and for the pose method the target frame."""
    if spec.method not in ("pose", "position"):
        raise GcalInputError(f"an instrument frame is estimated for methods that measure positions or poses "
                             f"(position, pose), not {spec.method!r}; use --frame base")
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
    ``full_rank`` to ``max_multiple`` × the default (four equations per
    parameter). Returns ``{"n": [...], "condition_number": [...], "rank": [...]}``.
    """
    n_lo = _minimum_configurations(spec, full_rank)
    n_hi = max(int(round(max_multiple * spec.default_configurations())), n_lo + 1)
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
    (:func:`gcal.identify.geometry_jacobian`) and ``σ = sqrt(diag((W₁ᵀW₁)⁻¹))``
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
