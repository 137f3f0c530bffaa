"""identify names a delta's invisible directions, checked against an independent finite-difference Jacobian."""
import json
from pathlib import Path

import numpy as np
import pytest

import gcal
from gcal.analysis.directions import NAME_TOLERANCE, candidates, direction_matrix, nominal_by_name
from gcal.cli import main
from tests.test_delta_estimation import DELTA, numerical_jacobian

ROBOTS = Path(__file__).resolve().parent.parent / "robots"
# The differences' noise: rounding 1e-16 over h = 1e-6 and a 1e-5 column scale leaves the null directions of the
# unit-column Jacobian below 1e-9 of its largest singular value; the smallest kept one is above 1e-7 (heights).
NULL = 1e-8


def _unit_columns(J):
    """The unit-column Jacobian, and each column's scale (a rounding column keeps the largest scale)."""
    norms = np.linalg.norm(J, axis=0)
    scale = np.where(norms > 1e-10 * norms.max(), norms, norms.max())
    return J / scale, scale


def _visibility(Jn, scale, X):
    """Largest ``‖Jn·x‖ / ‖Jn‖`` over unit ``x`` in the span of ``X``'s columns (unit-column coordinates)."""
    Q = np.linalg.qr(scale[:, None] * X)[0]
    return np.linalg.norm(Jn @ Q, 2) / np.linalg.norm(Jn, 2)


@pytest.mark.parametrize("method, weak, named", [("position", 28, 27), ("probe", 37, 36), ("pose", 24, 24)])
def test_every_named_direction_is_in_the_numerical_null_space(method, weak, named):
    """Exact parallelograms: each name identify gives moves no measurement of the finite-difference Jacobian, the
    names together span all of its null space but ``unnamed_dimension`` directions, and that null space has
    the dimension identify drops."""
    robot = DELTA.robot()
    ident = gcal.identify(method, robot)
    found = ident.directions
    assert (found.weak_dimension, found.named_dimension, found.unnamed_dimension) == (weak, named, weak - named)
    J, names = numerical_jacobian(robot, method)
    Jn, scale = _unit_columns(J)
    s = np.linalg.svd(Jn, compute_uv=False) / np.linalg.norm(Jn, 2)
    rank = int(np.sum(s > NULL))                  # fewer rows than parameters (heights): count what is seen
    assert len(names) - rank == weak and s[rank - 1] > 10 * NULL
    by_name = dict(candidates(nominal_by_name(robot), robot.n_legs, ident.priority_order))
    spans = []
    for d in found.invisible:
        X = direction_matrix(by_name[d.name], names)
        assert X.shape[1] == d.dimension and d.residual <= NAME_TOLERANCE
        assert _visibility(Jn, scale, X) < NULL, d.name
        spans.append(scale[:, None] * X)
    assert np.linalg.matrix_rank(np.hstack(spans), tol=1e-6) == named


def test_a_wrong_name_is_seen():
    """The check above can fail: moving only a rod's carriage joint, or turning the effector under a measured
    pose, is seen by the numerical Jacobian, and identify does not name it."""
    robot = DELTA.robot()
    J, names = numerical_jacobian(robot, "position")
    Jn, scale = _unit_columns(J)
    wrong = direction_matrix([{"xA1": 1.0}, {"yA1": 1.0}, {"zA1": 1.0}], names)
    assert _visibility(Jn, scale, wrong) > 1e3 * NULL
    pose = gcal.identify("pose", robot).directions
    assert not any(d.name.startswith("effector turned") for d in pose.invisible)
    J, names = numerical_jacobian(robot, "pose")
    Jn, scale = _unit_columns(J)
    values = nominal_by_name(robot)
    turn = dict(candidates(values, robot.n_legs, names))
    name = next(n for n in turn if n.startswith("effector turned"))
    assert _visibility(Jn, scale, direction_matrix(turn[name], names)) > 1e3 * NULL


def test_identify_json_names_the_invisible_directions(tmp_path):
    out = tmp_path / "position.json"
    assert main(["identify", "--robot", str(ROBOTS / "delta_printer.toml"), "--method", "position",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["unnamed_dimension"] == 1 and data["named_dimension"] == 27
    assert data["name_tolerance"] == NAME_TOLERANCE
    rods = [d for d in data["invisible"] if d["name"].endswith("moved as a whole (carriage joint and effector "
                                                                "joint together)")]
    assert [d["name"].split()[1] for d in rods] == ["a1", "a2", "b1", "b2", "c1", "c2"]
    assert all(d["dimension"] == 3 and 0 <= d["residual"] <= NAME_TOLERANCE for d in rods)
    assert sum(d["dimension"] for d in data["invisible"]) == 27
    assert data["n_params"] - data["rank"] == data["named_dimension"] + data["unnamed_dimension"]


def test_a_hexapod_names_nothing(tmp_path):
    """The Stewart-Gough platform's non-identifiable sets are the paper's: no new fields."""
    out = tmp_path / "hexapod.json"
    assert main(["identify", "--method", "position", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert "invisible" not in data and "unnamed_dimension" not in data
    assert gcal.identify("position").directions is None
