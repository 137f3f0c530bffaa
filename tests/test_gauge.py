"""The gauge of a calibration (gcal.estimation.gauge): from the campaign's own information, the saturating rows first."""
import numpy as np
import pytest

from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.gauge import saturating_rows
from gcal.estimation.gauge import campaign_gauge
from gcal.estimation.identifiability import campaign_identifiability
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.conftest import assert_one_line_error


@pytest.mark.parametrize("spec", [MethodSpec("position"), MethodSpec("locked", locked=("U1",)),
                                  MethodSpec("encoders", encoders=((1, 1),))], ids=lambda s: s.describe())
def test_the_saturating_rows_give_the_whole_campaigns_sets(spec):
    """A campaign of 400 configurations: the gauge from its first rows is the gauge of all of them."""
    rng = np.random.default_rng(11)
    truth = perturb_robot(TABLE_1, spec.layout(), spec.layout().names, rng)
    campaign, _, _ = simulate_campaign(truth, spec, 400, rng, noise=Noise())
    problem = Problem(TABLE_1, campaign, spec.layout(), Noise())
    state = initial_state(problem)
    whole = campaign_identifiability(problem, state, method=spec.describe())
    gauge = campaign_gauge(problem, state, method=spec.describe(), order=None, gauge=None)
    assert saturating_rows(campaign, problem.layout.size).size < 400       # the route of the first rows is taken
    assert gauge.n_configurations == 400
    assert gauge.rank == whole.rank
    assert gauge.non_identifiable == whole.non_identifiable


def test_the_command_line_holds_a_users_gauge_and_refuses_one_that_is_not_admissible(cli, tmp_path):
    """``calibrate --gauge``: the paper's inclinometer gauge gives the same fit; two names alone are refused."""
    import json
    data = tmp_path / "inc.csv"
    assert cli("simulate", "--method", "inclinometers", "--seed", 2, "--out", data)[0] == 0
    assert cli("calibrate", "--data", data, "--out", tmp_path / "own.json")[0] == 0
    code, _, err = cli("calibrate", "--data", data, "--gauge", "xA1,yA1,zA1,yA2,xB1,yB1,zB1", "--out", tmp_path / "g.json")
    assert code == 0, err
    own, held = (json.loads((tmp_path / f).read_text()) for f in ("own.json", "g.json"))
    assert {n for n, p in held["parameters"].items() if not p["identifiable"]} == {"xA1", "yA1", "zA1", "yA2", "xB1",
                                                                                   "yB1", "zB1"}
    assert held["rank"] == own["rank"] == 36
    assert held["fit"]["chi2"] == pytest.approx(own["fit"]["chi2"], rel=1e-6)   # another gauge, the same fit
    code, _, err = cli("calibrate", "--data", data, "--gauge", "xA1,yA1", "--out", tmp_path / "bad.json")
    assert_one_line_error(code, err, "not admissible", "zA6")
    assert not (tmp_path / "bad.json").exists()
