"""The measurement registry: what each type declares, and that the rest of gcal reads it from there."""
from dataclasses import replace

import numpy as np
import pytest

from gcal.api import infer_method as api_infer_method
from gcal.io.campaign import Campaign, known_columns
from gcal.factors import registry
from gcal.estimation.graph import Problem, initial_state, residual_blocks, residual_errors
from gcal.io.methods import METHODS, MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure, sample_poses
from tests.tolerances import ROUNDING, rounding


def mixed_campaign():
    """Ten rows of each of five methods and two lock sets, measured on Table 1."""
    rng = np.random.default_rng(0)
    R, t = sample_poses(TABLE_1, 40, rng)
    specs = [MethodSpec("pose"), MethodSpec("position"), MethodSpec("inclinometers"),
             MethodSpec("encoders", encoders=((2, 1), (5, 2), (1, 1)))]
    parts = [measure(TABLE_1, spec, R[10 * i:10 * i + 10], t[10 * i:10 * i + 10]) for i, spec in enumerate(specs)]
    parts.append(measure(TABLE_1, MethodSpec("locked", locked=("U3",)), R[:3], t[:3], lock="U3", lock_set=0))
    return Campaign.concatenate(parts)


def test_noise_keys_and_defaults_are_those_of_the_command_line():
    keys = [(k.name, k.default, k.unit) for k in registry.noise_keys()]
    assert keys[:5] == [("q", 2e-6, "m"), ("position", 1e-5, "m"), ("orientation", 2e-5, "rad"),
                        ("angle", 2e-5, "rad"), ("lock", 1e-6, "rad")]
    assert [k for k, _, _ in keys] == list(Noise.__dataclass_fields__)


def test_methods_are_in_the_papers_order():
    assert METHODS[:5] == ("pose", "position", "inclinometers", "locked", "encoders")
    for method in METHODS:
        assert registry.serving(method), method


def test_every_csv_column_belongs_to_one_type():
    columns = [c for m in registry.REGISTRY for c in m.csv_columns(6)]
    assert len(columns) == len(set(columns))
    assert set(known_columns()) == set(columns)


def test_the_registry_infers_the_method_the_api_reports():
    campaign = mixed_campaign()
    assert registry.infer_method(campaign) == api_infer_method(campaign)
    assert registry.infer_method(campaign) == "pose+position+inclinometers+locked U3+encoders 1.1,2.1,5.2"
    assert registry.infer_method(Campaign.empty(campaign.q)) == ""


def test_the_blocks_come_in_registry_order_and_the_counts_are_the_campaigns_equations():
    campaign = mixed_campaign()
    problem = Problem(TABLE_1, campaign, MethodSpec("inclinometers").layout())
    blocks = residual_blocks(problem, initial_state(problem))
    order = [m.name for m in registry.REGISTRY]
    assert [order.index(b.kind) for b in blocks] == sorted(order.index(b.kind) for b in blocks)
    # 43 rows: 10 poses (6 equations, 3 of them position), 10 positions, 10 inclinometer pairs, 10 of three
    # encoder angles, and a lock set of 3 rows whose first pays for the set's shared unknown.
    counts = {name: value for name, value in campaign.measurement_counts().items() if value}
    assert counts == {"q": 6 * 43, "position": 60, "orientation": 30, "angle": 20,
                      "encoder": 30, "lock": 4}


@pytest.mark.parametrize("m", registry.REGISTRY, ids=lambda m: m.name)
def test_each_type_declares_its_display(m):
    for name, label, units, scale in m.displays():
        assert label and units in ("µm", "µrad") and scale == 1e6
        assert name in registry.residual_displays()


def test_each_types_errors_without_jacobians_equal_its_blocks_errors():
    # Away from the nominal geometry and the measured poses, so that every residual is non-zero.
    campaign = mixed_campaign()
    problem = Problem(TABLE_1, campaign, MethodSpec("inclinometers").layout())
    state, rng = initial_state(problem), np.random.default_rng(3)
    state = replace(state, g=state.g + rng.normal(0.0, 1e-3, state.g.shape),
                    world_t_ee=state.world_t_ee + rng.normal(0.0, 1e-3, state.world_t_ee.shape))
    for m in registry.REGISTRY:
        blocks = m.blocks(problem, state)
        errors = m.errors(problem, state)
        assert len(errors) == len(blocks), m.name
        for b, e in zip(blocks, errors):
            assert e.shape == b.error.shape and np.abs(b.error).max() > 1e-6
            np.testing.assert_allclose(e, b.error, rtol=ROUNDING, atol=rounding(np.abs(b.error).max()), err_msg=m.name)
    assert len(residual_errors(problem, state)) == len(residual_blocks(problem, state))
