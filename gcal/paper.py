"""The paper's identifiability table (§4), row by row, with the sets expected in docs/model.md.

Each :class:`PaperRow` names a method with its options and what the paper
reports for it; :func:`identify_method` simulates a noise-free campaign of
random configurations on a robot and analyses it.
"""
import math
from dataclasses import dataclass, replace

import numpy as np

from gcal.errors import GcalInputError
from gcal.graph import Problem, initial_state
from gcal.identify import Identifiability, identify_problem
from gcal.methods import MethodSpec
from gcal.parameters import frame_names
from gcal.robot import Robot
from gcal.simulate import Workspace, simulate_campaign

INCLINOMETER_GAUGE = ("xA1", "yA1", "zA1", "yA2", "xB1", "yB1", "zB1")   # eqs. 16-17


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's table (docs/model.md, Identifiability), with the paper's numbers."""

    section: str                      # paper section, e.g. "4.4.1"
    title: str
    spec: MethodSpec
    rank: int                         # paper's rank
    paper_condition: float            # paper's condition number (4 equations per parameter)
    non_identifiable: str             # the paper's answer, in words

    @property
    def slug(self) -> str:
        return self.section.replace(".", "_") + "_" + self.spec.describe().replace(" ", "_").replace(",", "_")


PAPER_ROWS = (
    PaperRow("4.1", "full pose (IKM)", MethodSpec("pose"), 42, 350, "none"),
    PaperRow("4.2", "platform position", MethodSpec("position"), 39, 2000, "yB2 zB2 zB6 (eq. 13)"),
    PaperRow("4.3", "two inclinometers", MethodSpec("inclinometers"), 36, 2000,
             "4 of the base, 3 of the platform; eqs. 16-17 an admissible gauge"),
    PaperRow("4.4.1", "one U-joint locked", MethodSpec("locked", locked=("U1",)), 29, 2500,
             "eqs. 23-24 and one more base parameter"),
    PaperRow("4.4.2", "one S-joint locked", MethodSpec("locked", locked=("S4",)), 29, 7500,
             "eqs. 23-24 and one more platform parameter"),
    PaperRow("4.4.3", "a U- and an S-joint locked", MethodSpec("locked", locked=("U1", "S4")), 30, 700,
             "exactly eqs. 23-24"),
    PaperRow("4.5", "one U-joint encoder angle", MethodSpec("encoders", encoders=((1, 1),)), 30, 1500,
             "exactly eqs. 23-24"),
    PaperRow("4.5", "both angles of 3 U-joints",
             MethodSpec("encoders", encoders=((1, 1), (1, 2), (3, 1), (3, 2), (5, 1), (5, 2))), 30, 350,
             "exactly eqs. 23-24"),
)


def paper_rows(n_legs: int = 6) -> tuple[PaperRow, ...]:
    """:data:`PAPER_ROWS` with their methods set up for a robot of ``n_legs`` legs (the same options)."""
    return tuple(replace(row, spec=replace(row.spec, n_legs=n_legs)) for row in PAPER_ROWS)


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


def expected_non_identifiable(row: PaperRow) -> set[str] | None:
    """The set docs/model.md states exactly, or None where it gives only a count (one extra parameter)."""
    if row.spec.method == "pose":
        return set()
    n = row.spec.n_legs
    if row.spec.method == "position":
        return {"yB2", "zB2", f"zB{n}"}
    if row.rank == 30:
        return set(frame_names(n))
    return None
