"""The leg block's compact geometry Jacobian: the same Jacobian as the dense one, read the same way.

The leg block keeps only the columns a leg's reading depends on (its attachment points, its offset and
its type's own parameters). These tests check that nothing is lost: the compact values, spread over
every column, equal central differences of the predicted readings by every geometry parameter (so the
columns left out are zero), and each consumer (the whitening, the scaled gradient, the finiteness
check, the Schur reduction, the free columns) gives from the compact block what it gives from a dense
copy of it.
"""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcal.estimation import schur
from gcal.estimation.graph import Problem, initial_state, residual_blocks
from gcal.estimation.lm import scaled_gradient
from gcal.factors.leg_length import leg_columns, predict_closure_readings, predict_leg_readings
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.tolerances import EPS, ROUNDING, rounding

ROBOTS = Path(__file__).resolve().parent.parent / "robots"
ROBOT_FILES = {"ups": None, "pus": ROBOTS / "hexaglide.toml", "rus": ROBOTS / "rotary_hexapod.toml"}
STEP = 1e-6   # m or rad: truncation ~STEP²·q‴ ≈ 1e-12 and rounding ~1e-16/STEP = 1e-10, both far below 1e-7


def _problem(arch, method="position", n=40, seed=3):
    robot = TABLE_1 if ROBOT_FILES[arch] is None else load_robot(ROBOT_FILES[arch])
    extra = {"encoders": ((1, 1), (4, 2))} if method == "encoders" else {}
    spec = MethodSpec(method, architecture=robot.architecture, **extra)
    layout = spec.layout()
    rng = np.random.default_rng(seed)
    truth = perturb_robot(robot, layout, layout.names, rng, length_sigma=1e-3, angle_sigma=1e-3)
    campaign, _, _ = simulate_campaign(truth, spec, n, rng, noise=Noise())
    problem = Problem(robot, campaign, layout, Noise())
    return problem, initial_state(problem)


def _dense(block):
    return replace(block, geom=block.H_geom.copy(), geom_cols=None, n_geom=0)


def _legs(problem, state):
    blocks = residual_blocks(problem, state)
    legs = next(b for b in blocks if b.kind == "q")
    assert legs.compact and legs.geom.shape[-1] < problem.layout.size
    return blocks, legs


@pytest.mark.parametrize("arch", sorted(ROBOT_FILES))
def test_the_compact_columns_hold_every_non_zero_of_the_leg_jacobian(arch):
    problem, state = _problem(arch, n=8)
    _, legs = _legs(problem, state)
    lay = problem.layout

    def readings(g):
        if lay.architecture == "ups":
            return predict_leg_readings(state.world_R_ee, state.world_t_ee, lay.base_points(g),
                                        lay.platform_points(g), lay.offsets(g))
        return predict_closure_readings(state.world_R_ee, state.world_t_ee, g, lay)

    numerical = np.zeros(legs.H_geom.shape)
    for j in range(lay.size):
        d = np.zeros(lay.size)
        d[j] = STEP
        numerical[..., j] = (readings(state.g + d) - readings(state.g - d)) / (2 * STEP)
    # Readings are O(1 m) with O(1) derivatives: the central difference is good to about 1e-10.
    assert np.abs(legs.H_geom - numerical).max() < 1e-7
    cols = leg_columns(lay)
    outside = np.ones(numerical.shape[1:], dtype=bool)
    outside[np.arange(lay.n_legs)[:, None], cols] = False
    assert np.all(numerical[:, outside] == 0.0)
    assert all(len(set(row)) == len(row) for row in cols.tolist())   # a column at most once per leg


@pytest.mark.parametrize("arch", sorted(ROBOT_FILES))
def test_every_consumer_reads_the_compact_block_as_the_dense_one(arch):
    problem, state = _problem(arch)
    blocks, legs = _legs(problem, state)
    dense = _dense(legs)
    rng = np.random.default_rng(5)
    free = np.sort(rng.choice(problem.layout.size, problem.layout.size - 7, replace=False))
    rows = np.array([0, 3, 4, 17])
    assert np.array_equal(legs.geom_free(free), dense.geom_free(free))
    assert np.array_equal(legs.geom_free(free, rows), dense.geom_free(free, rows))
    runs = schur.columns(problem, free).runs
    scale = rng.uniform(0.5, 2.0, legs.error.shape)[..., None]
    out_c, out_d = np.full(legs.error.shape + (free.size,), np.nan), np.full(legs.error.shape + (free.size,), np.nan)
    legs.whiten_geom_into(out_c, scale, slice(None), free, runs)
    dense.whiten_geom_into(out_d, scale, slice(None), free, runs)
    assert np.array_equal(out_c, out_d)
    r, s = rng.normal(size=legs.error.shape), scale[..., 0]
    for compact_part, dense_part in zip(legs.geom_gradient(r, s), dense.geom_gradient(r, s)):
        # Sums of the same products in another order: off by a few EPS of the sum of their magnitudes.
        bound = 8 * legs.error.size * EPS * (np.abs(dense.H_geom).reshape(-1, dense.H_geom.shape[-1]).T
                                             @ np.abs(r * s).ravel() + np.abs(dense_part))
        assert np.all(np.abs(compact_part - dense_part) <= bound + 8 * EPS * np.abs(dense_part).max())
    swapped = [dense if b is legs else b for b in blocks]
    assert np.isclose(scaled_gradient(problem, blocks, free), scaled_gradient(problem, swapped, free),
                      rtol=1e-12, atol=0.0)
    assert legs.geom_finite() and dense.geom_finite()
    legs.geom[2, 1, 3] = np.nan
    assert not legs.geom_finite()


@pytest.mark.parametrize("arch,method", [("ups", "position"), ("ups", "encoders"), ("pus", "pose"),
                                         ("rus", "position")])
@pytest.mark.parametrize("elimination", ["cholesky", "qr"])
def test_the_schur_reduction_from_the_compact_block_equals_the_dense_one(arch, method, elimination, monkeypatch):
    monkeypatch.setattr(schur, "CHUNK", 16)          # several chunks, the last one short
    problem, state = _problem(arch, method, n=40)
    blocks, legs = _legs(problem, state)
    swapped = [_dense(b) if b is legs else b for b in blocks]
    free = np.arange(problem.layout.size)[1:]
    cols = schur.columns(problem, free)
    compact = schur.reduce_poses(problem, blocks, cols, None, 1e-4, elimination)
    dense = schur.reduce_poses(problem, swapped, cols, None, 1e-4, elimination)
    # The whitened rows are the same numbers in the same places, so the arithmetic is the same.
    assert np.array_equal(compact.K, dense.K)
    for s in (dense.normal if elimination == "cholesky" else dense.root):
        a = (compact.normal if elimination == "cholesky" else compact.root)[s]
        b = (dense.normal if elimination == "cholesky" else dense.root)[s]
        assert np.array_equal(a, b)


def test_a_column_named_twice_in_a_row_adds_up():
    problem, state = _problem("ups", n=5)
    _, legs = _legs(problem, state)
    cols = legs.geom_cols.copy()
    cols[0, 1] = cols[0, 0]                          # leg 1's second value lands on its first column
    twice = replace(legs, geom_cols=cols)
    H = twice.H_geom
    assert np.array_equal(H[:, 0, cols[0, 0]], legs.geom[:, 0, 0] + legs.geom[:, 0, 1])
    free = np.arange(problem.layout.size)
    out = np.empty(legs.error.shape + (free.size,))
    twice.whiten_geom_into(out, np.ones(legs.error.shape + (1,)), slice(None), free,
                          schur.columns(problem, free).runs)
    assert np.array_equal(out, H)
    g, _ = twice.geom_gradient(np.ones(legs.error.shape), np.ones(legs.error.shape))
    assert np.allclose(g, H.sum(axis=(0, 1)), rtol=ROUNDING, atol=ROUNDING * np.abs(H).sum())
