"""The linear delta in the estimation: one reading per carriage (its noise counted once), the sampled
workspace, and identify's rank against a numerical rank of the closures solved for the pose."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector, nominal_values
import gcal
from gcal.arguments import as_noise, method_spec
from gcal.estimation.chi2 import quantile
from gcal.factors.leg_length import PAIR_WEIGHT, residual_leg_readings
from gcal.io.delta_files import read_delta_robot
from gcal.model import kinematics
from gcal.model.delta import paired_pose
from gcal.model.lie import logmap
from gcal.simulation.sampling import sample_poses
from gcal.simulation.simulator import measure
from tests.tolerances import ROUNDING, rounding

DELTA = read_delta_robot(Path(__file__).resolve().parent.parent / "robots" / "delta_printer.toml")


def _perturbed(sigma, seed=3):
    rng = np.random.default_rng(seed)
    return replace(DELTA, rod_lengths=DELTA.rod_lengths + rng.normal(0, sigma, (3, 2)),
                   carriage_joints=DELTA.carriage_joints + rng.normal(0, sigma, (3, 2, 3)),
                   effector_joints=DELTA.effector_joints + rng.normal(0, sigma, (3, 2, 3)))


def _tools(n, rng):
    return np.column_stack([rng.uniform(-0.06, 0.06, (n, 2)), rng.uniform(0.0, 0.1, n)])


def test_paired_pose_closes_the_six_rods_at_three_readings():
    robot = _perturbed(3e-4).robot()
    tool = _tools(30, np.random.default_rng(1))
    R, q, ok = paired_pose(robot, tool)
    assert ok.all()
    np.testing.assert_array_equal(q[:, 0::2], q[:, 1::2])
    assert kinematics.closure_miss(q, robot, R, tool).max() <= 1e-13
    assert np.max(np.abs(R - np.eye(3))) > 1e-4           # unequal rods tilt the effector


def test_sampled_delta_poses_are_reachable_with_one_reading_per_carriage():
    robot = _perturbed(3e-4).robot()
    R, t = sample_poses(robot, 40, np.random.default_rng(2))
    q = kinematics.readings(R, t, robot)
    # the closed-form reading of each rod: equal on a carriage to Newton's tolerance over the transmission
    assert np.max(np.abs(q[:, 0::2] - q[:, 1::2])) <= 1e-12
    lo, hi = robot.leg_length
    assert np.all((q + robot.offsets >= lo) & (q + robot.offsets <= hi))


def test_a_carriage_reading_is_one_measurement_whose_noise_is_counted_once():
    truth = _perturbed(2e-4).robot()
    rng = np.random.default_rng(4)
    tool = _tools(300, rng)
    R, _, ok = paired_pose(truth, tool)
    assert ok.all()
    noise = as_noise("q=2e-6,position=1e-5")
    campaign = measure(truth, method_spec("position", 6, "pss"), R, tool, rng, noise)
    np.testing.assert_array_equal(campaign.q[:, 0::2], campaign.q[:, 1::2])   # one noise on both rods
    layout = truth.layout()
    e, _, _ = residual_leg_readings(R, tool, geometry_vector(truth, layout), layout, campaign.q)
    # at the truth the constraint rows hold to Newton's closure tolerance, weighted by PAIR_WEIGHT
    assert np.max(np.abs(e[:, 1::2])) <= PAIR_WEIGHT * 1e-12
    chi2 = float(np.sum((e[:, 0::2] / noise.q) ** 2))
    dof = 3 * len(tool)                                   # three readings per configuration, not six
    assert quantile(0.0005, dof) <= chi2 <= quantile(0.9995, dof), chi2


def numerical_jacobian(robot, method, n=40, seed=5, h=1e-6):
    """d(measurements)/d(parameters) at fixed readings, by central differences of the seam's direct
    kinematics (the closures solved for the pose), and the parameter names of its columns.

    ``method``: ``position`` (the tool point), ``pose`` (rotation vector and tool point) or ``probe`` (the
    probe point's height above the bed, written here from the robot's probe values, not the factor's).
    """
    layout = method_spec(method, 6, "pss").layout()
    g0 = geometry_vector(robot, layout)
    tool = _tools(n, np.random.default_rng(seed))
    R, q, ok = paired_pose(robot, tool)
    assert ok.all()

    def measured(g):
        # closed to the rounding of ~0.35 m rods (the default 1e-13 m would put 1e-7 of noise in the differences)
        r = robot.with_vector(layout, g)
        R2, t2, converged = kinematics.direct_kinematics(q, r, R, tool, tol=rounding(0.35))
        assert converged.all()
        if method == "position":
            return t2.ravel()
        if method == "pose":
            return np.concatenate([np.array([logmap(x) for x in R2]).ravel(), t2.ravel()])
        v = nominal_values(r)
        p = np.einsum("nij,j->ni", R2, [v["probe_ox"], v["probe_oy"], v["probe_oz"]]) + t2
        return ((p[:, 2] - v["bed_z"] - v["bed_tx"] * p[:, 0] - v["bed_ty"] * p[:, 1])
                / np.hypot(1.0, np.hypot(v["bed_tx"], v["bed_ty"])))

    J = np.column_stack([(measured(g0 + h * e) - measured(g0 - h * e)) / (2 * h) for e in np.eye(len(g0))])
    return J, layout.names


def _numerical_spectrum(robot, method, n=40, seed=5, h=1e-6):
    """Singular values (largest first) of :func:`numerical_jacobian` with columns of unit norm.

    Columns below 1e-10 of the largest are rounding (a probe's x offset under a level effector) and left
    out, as identify leaves them out. Returns the spectrum and the number of such columns.
    """
    J, _ = numerical_jacobian(robot, method, n, seed, h)
    norms = np.linalg.norm(J, axis=0)
    kept = norms > 1e-10 * norms.max()
    s = np.linalg.svd(J[:, kept] / norms[kept], compute_uv=False)
    return s / s[0], int(np.sum(~kept))


@pytest.mark.parametrize("method, expected", [("probe", 29), ("position", 32), ("pose", 36)])
def test_identify_on_an_exact_delta_matches_the_numerical_rank(method, expected):
    """Exact parallelograms: identify's rank (the practical R-diagonal threshold of a delta) equals the rank
    of an independent finite-difference Jacobian, whose spectrum has a clean gap there."""
    robot = DELTA.robot()
    s, zero = _numerical_spectrum(robot, method)
    rank = int(np.sum(s > 1e-8))
    # the kept directions above 1e-7 of the largest, the rest at the differences' noise
    # (rounding 1e-16/h over a 1e-5 column scale: below 1e-9)
    assert s[rank - 1] > 1e-7 and s[rank] < 1e-9, (s[rank - 1], s[rank])
    assert zero == (2 if method == "probe" else 0)            # probe_ox, probe_oy under a level effector
    ident = gcal.identify(method, robot)
    assert ident.rank == rank == expected
    assert ident.rank_gap_decades > 3.5


def test_the_probe_on_a_delta_measures_the_height_above_the_files_bed():
    delta = replace(_perturbed(3e-4), probe_offset=np.array([0.025, -0.004, -0.002]),
                    bed_point=np.array([0.01, -0.02, 0.003]),
                    bed_normal=np.array([0.01, -0.02, 1.0]) / np.linalg.norm([0.01, -0.02, 1.0]))
    robot = delta.robot()
    R, t = sample_poses(robot, 20, np.random.default_rng(6))
    campaign = measure(robot, method_spec("probe", 6, "pss"), R, t)
    probe_point = np.einsum("nij,j->ni", R, delta.probe_offset) + t
    expected = (probe_point - delta.bed_point) @ delta.bed_normal       # the file's plane, written directly
    np.testing.assert_allclose(campaign.measurements["probe"][:, 0], expected, rtol=0, atol=ROUNDING)


def test_the_paired_rows_geometry_jacobian_kept_compact_is_the_whole_one():
    """A carriage's two rows touch both its rods' columns: the block's compact values at its columns, spread
    over every column, equal central differences of the paired errors by every geometry parameter."""
    from gcal.factors.leg_length import compact_leg_readings, leg_block_columns
    truth = _perturbed(2e-4).robot()
    tool = _tools(6, np.random.default_rng(8))
    R, q, ok = paired_pose(truth, tool)
    assert ok.all()
    layout = truth.layout()
    g = geometry_vector(truth, layout)
    _, _, values = compact_leg_readings(R, tool, g, layout, q)
    cols = leg_block_columns(layout)
    assert values.shape[-1] == cols.shape[-1] == 2 * (cols.shape[-1] // 2)
    dense = np.zeros(values.shape[:2] + (layout.size,))
    for i in range(layout.n_legs):
        np.add.at(dense[:, i], (slice(None), cols[i]), values[:, i])
    h, numerical = 1e-6, np.zeros_like(dense)
    for j in range(layout.size):
        d = np.zeros(layout.size)
        d[j] = h
        numerical[..., j] = (residual_leg_readings(R, tool, g + d, layout, q)[0]
                             - residual_leg_readings(R, tool, g - d, layout, q)[0]) / (2 * h)
    # the constraint rows carry PAIR_WEIGHT: a central difference good to ~1e-9 of unit-scale derivatives
    scale = np.maximum(1.0, np.abs(numerical).max(axis=-1, keepdims=True))
    assert np.max(np.abs(dense - numerical) / scale) < 1e-6
    np.testing.assert_array_equal(residual_leg_readings(R, tool, g, layout, q)[2], dense)


def test_a_rigid_carriage_keeps_its_held_rod_at_nominal():
    """One rail and one offset per carriage; where a calibration holds one rod's tilt (``ty6``), its carriage's
    other rod takes that held value, so the true robot differs from the nominal only where a fit can see."""
    from gcal.model.delta import rigid_carriages
    seam = DELTA.robot()
    rng = np.random.default_rng(9)
    x = seam.leg_parameters + np.column_stack([rng.normal(0, 1e-3, (6, 2)), np.zeros(6)])
    x[5, 1] = seam.leg_parameters[5, 1]                                       # held parameters stay nominal
    offsets = seam.offsets + np.r_[rng.normal(0, 1e-4, 4), 0.0, 0.0]
    moved = replace(seam, leg_parameters=x, offsets=offsets)
    rigid = rigid_carriages(moved, held={"ty6", "qoff5", "qoff6"})
    t, off = rigid.leg_parameters[:, :2], rigid.offsets
    np.testing.assert_array_equal(t[0::2], t[1::2])
    np.testing.assert_array_equal(off[0::2], off[1::2])
    np.testing.assert_array_equal(t[0::2, 0], x[0::2, 0])                   # the first rod's where none is held
    assert t[4, 1] == t[5, 1] == seam.leg_parameters[5, 1]                   # ty6 held: ty5 takes it
    assert off[4] == off[5] == seam.offsets[4]                               # both held: nominal
