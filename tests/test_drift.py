"""Drift: repeated configurations found and their spread measured; a linear drift of the measured points estimated.

The campaign: :func:`gcal.drift_samples.drifting_campaign`, 121 positions in a
tracker's frame over 2 hours, the first pose measured again every 20
configurations (7 times), the tracker creeping at 0.1 mm/h.
"""
import functools
import json

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.api import calibration_layout
from gcal.drift_samples import RATE, drifting_campaign
from gcal.estimation.graph import Problem, initial_state
from gcal.estimation.repeats import TOLERANCE, repeat_groups, repeated_configurations
from gcal.factors import keys
from gcal.factors.position import MEASUREMENT as POSITION, make_drifting_position_factor
from gcal.factors.reflectors import MEASUREMENT as REFLECTORS
from gcal.io.campaign import write_campaign
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.lie import Frames, expmap
from gcal.model.parameters import DRIFT_NAMES, Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import simulate_campaign
from tests.conftest import assert_one_line_error
from tests.factors.jacobians import (assert_jacobians_match_numerical, assert_linearization_consistent,
                                     near_home_pose, perturbed_geometry, unit_noise)
from tests.tolerances import ROUNDING

N, HOURS = 121, 2.0
ORIGIN = Frames(expmap(np.array([0.1, -0.2, 0.7])), np.array([1.5, -0.4, 0.3]))


@functools.cache
def campaign_and_simulation(rate=RATE):
    return drifting_campaign(TABLE_1, N, seed=3, rate=rate, hours=HOURS)


@pytest.mark.parametrize("frame", [False, True], ids=["base", "instrument"])
@pytest.mark.parametrize("seed", range(3))
def test_the_drifting_position_factor_matches_its_numerical_derivative(frame, seed):
    rng = np.random.default_rng(seed)
    layout = Layout(frame=frame, drift=True)
    pose, g = near_home_pose(rng), perturbed_geometry(rng, layout)
    factor = make_drifting_position_factor(keys.pose(0), keys.GEOMETRY, rng.normal(size=3), layout, ORIGIN,
                                           rng.uniform(0, 2), unit_noise(3))
    assert_jacobians_match_numerical(factor, {keys.pose(0): pose, keys.GEOMETRY: g})
    assert_linearization_consistent(factor, {keys.pose(0): pose, keys.GEOMETRY: g})


@pytest.mark.parametrize("measurement, method", [(POSITION, "position"), (REFLECTORS, "reflectors")])
def test_the_factors_equal_the_batched_blocks_with_a_drift(measurement, method):
    campaign, _, _ = simulate_campaign(TABLE_1, MethodSpec(method), 8, np.random.default_rng(3), noise=Noise())
    campaign.extra["tracker_time"] = [f"2026-03-10T09:{10 + 3 * k:02d}:00" for k in range(campaign.n)]
    layout = calibration_layout(campaign, "estimate", drift="time")
    problem = Problem(TABLE_1, campaign, layout, frame_origin=ORIGIN, drift="time")
    np.testing.assert_allclose(problem.drift_clock, np.arange(8) * 0.05, rtol=0, atol=ROUNDING)
    state = initial_state(problem)
    state.g += np.random.default_rng(4).normal(scale=1e-3, size=state.g.size)
    factors, values, sigma = measurement.factors(problem), state.values(), Noise().position
    for block in measurement.blocks(problem, state):
        assert np.abs(block.H_geom[:, :, layout.drift_slice]).max() > 0
        for row in range(block.rows.size):
            A, b = factors.pop(0).linearize(values).jacobian()
            np.testing.assert_allclose(-b * sigma, block.error[row], rtol=0, atol=ROUNDING)
            np.testing.assert_allclose(A * sigma, np.hstack([block.H_pose[row], block.H_geom[row]]), rtol=0,
                                       atol=1e-12)
    assert not factors


def test_repeated_readings_are_grouped_within_the_tolerance():
    q = np.zeros((6, 6)) + np.arange(6)[:, None] * 0.1
    q[3], q[5] = q[0] + 0.5 * TOLERANCE, q[1] - 0.9 * TOLERANCE
    q[4] = q[0] + 2 * TOLERANCE                  # not the same configuration
    assert [g.tolist() for g in repeat_groups(q)] == [[0, 3], [1, 5]]


def _groups_row_by_row(q, tolerance):
    """The grouping as defined: every row against every row not yet taken (n² work)."""
    groups, taken = [], np.zeros(len(q), bool)
    for k in range(len(q)):
        if not taken[k]:
            same = ~taken & (np.abs(q - q[k]).max(axis=1) <= tolerance)
            taken |= same
            if same.sum() > 1:
                groups.append(np.flatnonzero(same).tolist())
    return groups


@pytest.mark.parametrize("seed", range(4))
def test_the_grouping_equals_the_row_by_row_definition(seed):
    """Chains of near readings (a row near two groups' first rows), readings equal on some legs, repeats anywhere."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(0.8, 1.2, (300, 6))
    q[:, 2] = np.round(q[:, 2], 1)                     # one leg with few distinct readings: near on that leg alone
    first = rng.choice(300, 40, replace=False)
    for k, j in zip(first[:20], first[20:]):           # repeats, some within, some just beyond the tolerance
        q[j] = q[k] + rng.uniform(-1.6, 1.6, 6) * TOLERANCE
    q[first[:5] + 0] = q[first[5:10]] + 0.6 * TOLERANCE   # rows near rows that are near others
    expected = _groups_row_by_row(q, TOLERANCE)
    assert expected, "the campaign has repeats"
    assert [g.tolist() for g in repeat_groups(q)] == expected


def test_a_large_campaign_without_repeats_is_grouped_in_linear_time():
    q = np.random.default_rng(0).uniform(0.8, 1.2, (200_000, 6))
    assert repeat_groups(q) == []                      # row by row: 200000² comparisons, hours


def test_a_campaign_without_drift_repeats_within_its_noise():
    campaign, _ = campaign_and_simulation(rate=(0.0, 0.0, 0.0))
    repeats = repeated_configurations(campaign, Noise())
    assert [len(g) for g in repeats.groups] == [7] and repeats.dof == 18
    assert not repeats.exceeds_noise, repeats.p_value


def test_a_drift_is_detected_and_measured_by_the_repeats():
    """7 repeats over 2 h with σ 10 µm: the rate's σ is σ/√Σ(τ−τ̄)² per axis, the drift's that times 2 h."""
    campaign, _ = campaign_and_simulation()
    repeats = repeated_configurations(campaign, Noise())
    assert repeats.exceeds_noise
    tau = repeats.hours
    rate_sigma = Noise().position / np.sqrt(np.sum((tau - tau.mean()) ** 2))
    assert np.abs((repeats.rate - RATE) / rate_sigma).max() < 3, (repeats.rate, rate_sigma)
    assert abs(repeats.drift - np.linalg.norm(RATE) * HOURS) < 3 * rate_sigma * HOURS * np.sqrt(2)
    assert repeats.temperature is not None and np.ptp(repeats.temperature) > 1.5


def _calibrate(cli, tmp_path, *flags):
    data, out, plots = tmp_path / "drift.csv", tmp_path / "R.json", tmp_path / "plots"
    campaign, sim = campaign_and_simulation()
    write_campaign(campaign, data)
    code, printed, err = cli("calibrate", "--data", data, *flags, "--out", out, "--plots", plots)
    return code, printed, err, json.loads(out.read_text()) if out.exists() else None, sim


def test_without_drift_the_advice_names_the_drift(cli, tmp_path):
    code, printed, err, result, _ = _calibrate(cli, tmp_path)
    assert code == 3, err
    advice = result["fit"]["advice"]
    assert "the robot or instrument drifted by" in advice and "over the campaign" in advice, advice
    drifted = float(advice.split("drifted by ")[1].split(" µm")[0])
    assert 150 < drifted < 250                      # 200 µm, measured to about ±12 µm (1σ)
    assert result["repeats"]["exceeds_noise"] and len(result["repeats"]["rows"]) == 7
    assert result["repeats"]["drift_um"] == pytest.approx(drifted, rel=5e-3)
    assert "repeats      7 measurements" in printed
    assert (tmp_path / "plots" / "repeats.png").stat().st_size > 10_000


def test_with_drift_time_the_drift_and_the_geometry_are_recovered(cli, tmp_path):
    code, printed, err, result, sim = _calibrate(cli, tmp_path, "--drift", "time")
    assert code == 0, err
    assert result["fit"]["consistent"] and "drifted" not in result["fit"]["advice"]
    p = result["parameters"]
    z = [(p[n]["estimate"] - r) / p[n]["std"] for n, r in zip(DRIFT_NAMES, RATE)]
    assert np.abs(z).max() < 3, z
    layout = calibration_layout(sim.campaign, "estimate")
    true = dict(zip(layout.names, geometry_vector(sim.truth, layout)))
    scores = {n: (v["estimate"] - true[n]) / v["std"] for n, v in p.items() if v["identifiable"] and n in true}
    assert len(scores) == 33 and max(abs(s) for s in scores.values()) < 4, scores


def test_with_drift_temperature_the_rate_is_per_kelvin(cli, tmp_path):
    """The room warms 2 K in 2 h: 0.1 mm/h is 0.1 mm/K."""
    code, _, err, result, _ = _calibrate(cli, tmp_path, "--drift", "temperature")
    assert code == 0, err
    p = result["parameters"]
    rate_per_kelvin = np.asarray(RATE) * HOURS / 2.0
    z = [(p[n]["estimate"] - r) / p[n]["std"] for n, r in zip(DRIFT_NAMES, rate_per_kelvin)]
    assert np.abs(z).max() < 3, z


def _edited(tmp_path, column, fn):
    campaign, _ = campaign_and_simulation()
    campaign = campaign.subset(np.arange(campaign.n))
    if column is not None:
        campaign.extra[column] = fn(list(campaign.extra[column]))
    write_campaign(campaign, tmp_path / "d.csv")
    text = (tmp_path / "d.csv").read_text()
    return tmp_path / "d.csv", text


BAD = {
    "no time column": ("tracker_time", None, ["--drift time", "tracker_time or time"]),
    "a time that is no time stamp": ("tracker_time", lambda v: v[:4] + ["noon"] + v[5:],
                                     ["--drift time", "row 5", "'tracker_time'", "noon"]),
    "one time for every row": ("tracker_time", lambda v: [v[0]] * len(v), ["--drift time", "same tracker_time"]),
    "a temperature that is no number": ("temperature_c", lambda v: v[:2] + ["warm"] + v[3:],
                                        ["--drift temperature", "row 3", "'temperature_c'", "warm"]),
    "an unknown drift": (None, None, ["--drift", "invalid choice"]),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_drift_input_exits_2_with_one_line(cli, tmp_path, case):
    column, fn, words = BAD[case]
    if case == "no time column":
        data, text = _edited(tmp_path, None, None)
        data.write_text(text.replace(",tracker_time", ",clock"))
        flag = "time"
    else:
        data, _ = _edited(tmp_path, column, fn)
        flag = {"tracker_time": "time", "temperature_c": "temperature", None: "humidity"}[column]
    code, _, err = cli("calibrate", "--data", data, "--drift", flag, "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "R.json").exists()


def test_drift_is_refused_for_full_poses(cli, tmp_path):
    data = tmp_path / "pose.csv"
    assert cli("simulate", "--method", "pose", "--seed", 1, "--out", data)[0] == 0
    text = data.read_text().splitlines()
    text = [text[0] + ",time"] + [f"{r},2026-03-10T09:{k // 60:02d}:{k % 60:02d}" for k, r in enumerate(text[1:])]
    data.write_text("\n".join(text) + "\n")
    code, _, err = cli("calibrate", "--data", data, "--drift", "time", "--out", tmp_path / "R.json")
    assert_one_line_error(code, err, "--drift time", "full poses")
