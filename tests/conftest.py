"""Shared fixtures and helpers of the test suite.

Layout: ``tests/test_<module>.py`` tests ``gcal/<module>.py`` and
``tests/factors/test_<module>.py`` tests ``factors/<module>.py`` (installed as
``gcal.factors.<module>``; ``tests/factors/test_custom.py`` is ``_custom``). ``gcal/__main__.py`` has no suite
of its own: the subprocess runs of ``test_bad_input.py`` and ``test_faults.py`` go through it.
These suites are kept on their own because they test a property of the whole
tool, not of one module:

- ``test_bad_input.py``: every command refuses bad files and options with one line and exit 2, writing nothing.
- ``test_cli_help.py``: every ``--help`` as docs/cli.md documents it (wrapping, examples, exit codes).
- ``test_docs.py``, ``test_readme.py``: the documentation's commands and numbers are the ones gcal gives.
- ``test_faults.py``: a kill at every step of a commit, and concurrent runs, leave old or new outputs, never a mix.
- ``test_fuzz.py``: random files and options never give a traceback.
- ``test_mixed_campaigns.py``: campaigns that combine measurement types, across graph, calibrate and identify.
- ``test_packaging.py``: the installed package, its import layers and the absence of cycles.
- ``test_scenarios.py``: the runnable scripts of scenarios/.

Expensive set-ups are computed once per test run here (session scope) and
shared: the paper table's analysis, a small robust calibration, consistent
calibrations of simulated campaigns. Tests that take a minute or more on
their own, and the scenario runs of the whole paper table, are marked ``slow``
(``-m "not slow"`` deselects them).
"""
from dataclasses import replace
from functools import lru_cache
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from gcal.io.methods import MethodSpec
from gcal.model.robot import TABLE_1

ROOT = Path(__file__).resolve().parent.parent       # the repository: robots/, docs/, scenarios/
# One specification per method, with the options the planner tests use.
PLAN_SPECS = {"position": MethodSpec("position"), "encoders": MethodSpec("encoders", encoders=((1, 1),)),
              "locked": MethodSpec("locked", locked=("U1", "S4")), "pose": MethodSpec("pose"),
              "inclinometers": MethodSpec("inclinometers")}


# --- the Table 1 robot and small seeded campaigns ----------------------------------------------------

@pytest.fixture(scope="session")
def table_1():
    """The paper's Table 1 robot (nominal)."""
    return TABLE_1


@lru_cache(maxsize=None)
def _identifiable_on_table_1(spec) -> tuple[str, ...]:
    from gcal.analysis.design import identify_method
    return tuple(identify_method(TABLE_1, spec).identifiable)


def identifiable(spec, robot=TABLE_1) -> tuple[str, ...]:
    """The identifiable parameters of ``spec`` on ``robot`` (default campaign size, seed 0); once per method
    on Table 1."""
    from gcal.analysis.design import identify_method
    if robot is TABLE_1:
        return _identifiable_on_table_1(spec)
    return tuple(identify_method(robot, spec).identifiable)


def simulated_campaign(spec, n: int, seed: int, robot=TABLE_1, noise=None, workspace=None):
    """``(truth, campaign)``: ``robot`` perturbed on the identifiable parameters and ``n`` configurations of
    ``spec`` measured on it with ``noise`` (default :class:`gcal.io.noise.Noise`), all from ``seed``."""
    from gcal.io.noise import Noise
    from gcal.simulation.simulator import Workspace, perturb_robot, simulate_campaign
    rng = np.random.default_rng(seed)
    truth = perturb_robot(robot, spec.layout(), identifiable(spec, robot), rng)
    campaign, _, _ = simulate_campaign(truth, spec, n, rng, noise=noise or Noise(), workspace=workspace or Workspace())
    return truth, campaign


@lru_cache(maxsize=None)
def consistent_fit(method="position", locked=(), n=150, seed=5, stated=1.0):
    """A calibration of a simulated campaign with the noise it was simulated with × ``stated``: ``(result, problem)``."""
    from gcal.estimation.calibration import calibrate
    from gcal.analysis.design import identify_method
    from gcal.estimation.graph import Problem
    from gcal.io.noise import Noise
    from gcal.simulation.simulator import perturb_robot, simulate_campaign
    spec = MethodSpec(method, locked=locked) if locked else MethodSpec(method)
    rng = np.random.default_rng(seed)
    ident = identify_method(TABLE_1, spec)
    truth = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec, n, rng, noise=Noise())
    problem = Problem(TABLE_1, campaign, spec.layout(), Noise().scaled(stated))
    return calibrate(problem, method=spec.describe()), problem


@lru_cache(maxsize=1)
def small_calibration():
    """A position campaign of 75 configurations with three gross position errors, calibrated robustly.

    Returns ``(result, problem, before, after, held_out, truth)``.
    """
    from gcal.analysis.accuracy import accuracy, holdout_split
    from gcal.estimation.calibration import Robust, calibrate
    from gcal.analysis.design import identify_method
    from gcal.estimation.graph import Problem
    from gcal.io.noise import Noise
    from gcal.simulation.simulator import perturb_robot, simulate_campaign
    spec = MethodSpec("position")
    rng = np.random.default_rng(0)
    ident = identify_method(TABLE_1, spec)
    truth = perturb_robot(TABLE_1, spec.layout(), ident.identifiable, rng)
    campaign, _, _ = simulate_campaign(truth, spec, 75, rng, noise=Noise())
    train, test = holdout_split(campaign.n, 0.2, rng)
    position = campaign.position.copy()
    position[train[[2, 20, 40]]] += [[2e-4, 0, 0], [0, -3e-4, 0], [0, 0, 2.5e-4]]   # outliers, 20-30 σ
    campaign = replace(campaign, position=position)
    held_out = campaign.subset(test)
    problem = Problem(TABLE_1, campaign.subset(train), spec.layout(), Noise())
    result = calibrate(problem, method=spec.describe(), robust=Robust())
    return result, problem, accuracy(TABLE_1, held_out), accuracy(result.robot, held_out), held_out, truth


def plan_information(robot, spec, size, seed=0, noise=None):
    """``(candidates, information)``: ``size`` candidates sampled with ``seed`` and their
    :class:`gcal.planning.information.Information` on the parameters ``spec`` identifies."""
    from gcal.analysis.design import identify_method
    from gcal.io.noise import Noise
    from gcal.planning.candidates import sample_candidates
    from gcal.planning.information import candidate_information
    candidates = sample_candidates(robot, spec, size, np.random.default_rng(seed))
    ident = identify_method(robot, spec, seed=seed)
    return candidates, candidate_information(robot, spec, candidates, ident.identifiable, noise or Noise())


# --- the paper's table, once per run -----------------------------------------------------------------


@pytest.fixture(scope="session")
def small_paper_analysis():
    """:func:`gcal.analysis.paper.paper_analysis` of Table 1 with short condition curves (3 sizes up to 2× the default),
    and the progress steps it reported: ``(data, steps)``."""
    from gcal.analysis.paper import paper_analysis
    steps = []
    data = paper_analysis(TABLE_1, seed=0, progress=steps.append, n_points=3, max_multiple=2.0)
    return data, steps


# --- the command line, in-process -------------------------------------------------------------------------

def run_cli(capsys, *argv):
    """Run ``gcal`` in-process: ``(exit status, stdout, stderr)``."""
    from gcal.cli import main
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def cli(capsys):
    """``cli(*argv) -> (exit status, stdout, stderr)`` of ``gcal`` run in-process."""
    return lambda *argv: run_cli(capsys, *argv)


def assert_one_line_error(code, err, *words):
    """Bad input as the CLI must report it: exit 2, one line ``gcal: error: …`` naming ``words``, no traceback."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gcal: error: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]


# --- figures and pages ----------------------------------------------------------------------------------

def axes(projection=None, size=(8, 4)):
    """One Axes on a new headless Figure (2-D, or ``projection="3d"``)."""
    fig = Figure(figsize=size, layout="constrained")
    return fig.add_subplot(projection=projection)


def check_labelled(ax, *, must_name=()):
    """The Axes has a title naming ``must_name``, both axis labels, and draws something."""
    assert ax.get_title(), "title missing"
    assert ax.get_xlabel() and ax.get_ylabel(), "axis label missing"
    for word in must_name:
        assert word in ax.get_title(), f"title {ax.get_title()!r} does not name {word!r}"
    assert ax.lines or ax.patches or ax.collections or ax.images, "nothing drawn"


def labels_overlap(fig, labels) -> bool:
    """Whether two consecutive text labels of the drawn ``fig`` overlap."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in labels if t.get_text()]
    return any(a.overlaps(b) for a, b in zip(boxes, boxes[1:]))


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _Refs(HTMLParser):
    """Every src/href value, every id and every <img> of a page."""

    def __init__(self):
        super().__init__()
        self.refs, self.ids, self.images = [], set(), 0

    def handle_starttag(self, tag, attrs):
        for key, value in attrs:
            if key in ("src", "href"):
                self.refs.append(value or "")
            if key == "id":
                self.ids.add(value)
        self.images += tag == "img"


def check_self_contained(path) -> _Refs:
    """The page at ``path`` links only to its own anchors and embeds its images as ``data:`` URIs."""
    text = path.read_text(encoding="utf-8")
    page = _Refs()
    page.feed(text)
    for ref in page.refs:
        if ref.startswith("#"):
            assert ref[1:] in page.ids, f"in-page link {ref} has no target"
        else:
            assert ref.startswith("data:image/png;base64,"), f"external reference {ref[:60]!r}"
    assert "url(" not in text and "@import" not in text
    return page
