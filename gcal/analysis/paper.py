"""The paper's identifiability table (§4), row by row, with the sets expected in docs/model.md.

Each :class:`PaperRow` names a method with its options and what the paper
reports for it; :func:`paper_analysis` analyses every row on a robot with
:mod:`gcal.analysis.design` (rank, non-identifiable set, condition number against
the campaign size, predicted σ) and says whether it agrees with the paper.
"""
from dataclasses import dataclass, replace

from gcal.analysis.design import condition_curve, frame_layout, identify_method, predicted_std  # noqa: F401 (re-exported)
from gcal.errors import GcalInputError
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import frame_names
from gcal.model.robot import Robot
from gcal.simulation.simulator import Workspace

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


def _set_check(row: PaperRow, ident, expected) -> tuple[bool, str]:
    """Whether our non-identifiable set is the one docs/model.md states, and what was checked."""
    non = set(ident.non_identifiable)
    if expected is not None:
        return non == expected, "the set stated in docs/model.md" if expected else "none, as docs/model.md states"
    if row.spec.method == "inclinometers":
        return ident.admissible_gauge(INCLINOMETER_GAUGE), "the paper's gauge (eqs. 16-17) is admissible"
    # A single locked joint: eqs. 23-24 and one more parameter, of the base (U) or the platform (S).
    point_set, where = ("A", "base") if row.spec.locked[0].startswith("U") else ("B", "platform")
    frame = set(frame_names(row.spec.n_legs))
    extra = non - frame
    ok = frame <= non and len(extra) == 1 and next(iter(extra))[1] == point_set
    return ok, f"eqs. 23-24 and one more {where} parameter"


def paper_analysis(robot: Robot, seed: int = 0, workspace: Workspace = Workspace(), progress=None, *,
                   n_points: int = 6, max_multiple: float = 8.0, rows=None) -> dict:
    """The numbers of :func:`paper_report`, without drawing. JSON-friendly except for ``"ident"``.

    Returns ``{"robot", "workspace", "seed", "noise", "rows": [...], "condition_vs_configurations":
    {method: {"n", "condition_number", "rank"}}, "predicted_std": {method: {name: σ}}}``; each row holds
    the paper's numbers, ours (``Identifiability.to_json()``), and whether they agree.
    ``rows``: default :func:`paper_rows` for the robot's legs.
    """
    if robot.architecture != "ups":
        raise GcalInputError(f"the paper's table is for Stewart-Gough legs (ups), with locked and encoded U-joints; "
                             f"robot {robot.name!r} has {robot.architecture!r} legs: use gcal identify --method M")
    rows = paper_rows(robot.n_legs) if rows is None else rows
    noise = Noise()
    result = {"robot": robot.name, "n_legs": robot.n_legs, "workspace": workspace.describe(), "seed": seed,
              "noise": {"q": noise.q, "position": noise.position, "orientation": noise.orientation,
                        "angle": noise.angle, "lock": noise.lock},
              "rows": [], "condition_vs_configurations": {}, "predicted_std": {}, "ident": {}}
    for row in rows:
        method = row.spec.describe()
        if progress:
            progress(f"identifiability: {method}")
        ident = identify_method(robot, row.spec, row.spec.paper_configurations(), seed, workspace)
        expected = expected_non_identifiable(row)
        agrees_set, set_check = _set_check(row, ident, expected)
        result["rows"].append({
            "section": row.section, "title": row.title, "slug": row.slug, "method": method,
            "paper_rank": row.rank, "paper_condition": row.paper_condition,
            "paper_non_identifiable": row.non_identifiable,
            "expected_non_identifiable": None if expected is None else sorted(expected),
            "rank_agrees": ident.rank == row.rank, "set_agrees": agrees_set, "set_check": set_check,
            **ident.to_json(),
        })
        result["ident"][method] = ident
        result["condition_vs_configurations"][method] = condition_curve(
            robot, row.spec, ident.rank, seed=seed, workspace=workspace, n_points=n_points,
            max_multiple=max_multiple, progress=progress)
        if progress:
            progress(f"predicted σ: {method}")
        result["predicted_std"][method] = predicted_std(robot, row.spec, ident, seed=seed, workspace=workspace,
                                                        noise=noise)
    return result
