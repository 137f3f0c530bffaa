"""The rotary delta in the estimation: identify's rank against a numerical rank of the closures solved for the
pose (position and probe), the rod shifts it cannot see, the uniform scaling a probe cannot see, and a known
geometry recovered."""
from dataclasses import replace
from pathlib import Path

import numpy as np

import gcal
from gcal.analysis.paper import identify_method
from gcal.estimation.calibration import calibrate
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.io.rotary_delta_files import read_rotary_delta_robot
from gcal.model import kinematics
from gcal.model.delta import paired_pose
from gcal.simulation.sampling import sample_poses
from gcal.simulation.simulator import perturb_robot, simulate_campaign
from tests.tolerances import rounding

DELTA = read_rotary_delta_robot(Path(__file__).resolve().parent.parent / "robots" / "rotary_delta.toml")
ROBOT = DELTA.robot()
H = 1e-6          # central-difference step: truncation ~H², rounding ~1e-16/H, both below 1e-9
GAP = 1e-7        # the numerical rank: singular values above GAP of the largest (kept ones are above 1e-5)


def _tools(n, seed, on_bed=False):
    rng = np.random.default_rng(seed)
    z = np.zeros(n) if on_bed else rng.uniform(0.0, 0.1, n)
    return np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), z])


def _jacobian(measure, g0):
    return np.column_stack([(measure(g0 + H * e) - measure(g0 - H * e)) / (2 * H) for e in np.eye(len(g0))])


def _tool_jacobian(robot, tool):
    """d(tool points)/d(parameters) at the readings of ``tool``: the closures solved for the pose by the direct
    kinematics (closed to the rounding of ~0.3 m rods), owing nothing to the factors."""
    layout = robot.layout()
    R, q, ok = paired_pose(robot, tool)
    assert ok.all()

    def poses(g):
        R2, t2, converged = kinematics.direct_kinematics(q, robot.with_vector(layout, g), R, tool,
                                                         tol=rounding(0.35))
        assert converged.all()
        return R2, t2
    return layout, poses


def _rank(J):
    s = np.linalg.svd(J / np.maximum(np.linalg.norm(J, axis=0), 1e-300), compute_uv=False)
    s = s / s[0]
    rank = int(np.sum(s > GAP))
    assert s[rank - 1] > 1e-5 and s[rank] < 1e-9, s          # a clean gap
    return rank


def position_rank() -> int:
    """The numerical rank of the tool points' Jacobian at the ideal geometry, owing nothing to the factors."""
    layout, poses = _tool_jacobian(ROBOT, _tools(40, 5))
    return _rank(_jacobian(lambda g: poses(g)[1].ravel(), ROBOT.vector(layout)))


def probe_rank() -> int:
    """The numerical rank of the probe heights' Jacobian at the ideal geometry, at the configurations identify
    draws, owing nothing to the factors."""
    R, t = sample_poses(ROBOT, 80, np.random.default_rng(6))
    return _rank(_probe_jacobian(ROBOT, t)[0])


def test_identify_position_at_the_ideal_geometry_matches_the_numerical_rank():
    layout = ROBOT.layout()
    ident = gcal.identify("position", ROBOT)
    assert ident.rank == position_rank() == 44
    assert len(ident.identifiable) + len(ident.non_identifiable) == layout.size == 66


def _probe_jacobian(robot, tool):
    """d(probe heights above the bed)/d(geometry, probe offset, bed) with the probe on the bed, written from
    the pose: height = z − (bed_z + bed_tx·x + bed_ty·y) of the probe point ``R·o + t``."""
    layout, poses = _tool_jacobian(robot, tool)
    spec = MethodSpec("probe", architecture="rss")
    full = spec.layout()
    g0, n_geometry = robot.vector(full), layout.size

    def heights(g):
        R, t = poses(g[:n_geometry])
        o = g[full.indices(["probe_ox", "probe_oy", "probe_oz"])]
        bz, tx, ty = g[full.indices(["bed_z", "bed_tx", "bed_ty"])]
        p = R @ o + t
        return p[:, 2] - (bz + tx * p[:, 0] + ty * p[:, 1])
    assert full.names[:n_geometry] == layout.names
    return _jacobian(heights, g0), full, g0


def test_the_probe_at_the_ideal_geometry_sees_41_of_72_and_not_the_probe_offset_across():
    """The probe's heights at the sampled configurations (as identify draws them): 41 combinations seen. With
    the effector level, the probe's offset across (``probe_ox``, ``probe_oy``) moves no height at all."""
    R, t = sample_poses(ROBOT, 80, np.random.default_rng(6))
    J, full, _ = _probe_jacobian(ROBOT, t)
    zero = [n for n, c in zip(full.names, np.linalg.norm(J, axis=0)) if c == 0.0]
    assert zero == ["probe_ox", "probe_oy"]
    assert _rank(J) == 41


def test_identify_probe_at_the_ideal_geometry_matches_the_numerical_rank():
    assert gcal.identify("probe", ROBOT).rank == probe_rank()


def test_uniform_scaling_about_the_bed_is_invisible_to_a_probe_and_seen_by_a_position_instrument():
    """Every length (joints, crank radii, rods, probe offset, bed height) times 1 + ε, every angle kept: the
    crank angles put the effector at the scaled pose, so a probe on the bed (height 0) reads the same."""
    J, full, g0 = _probe_jacobian(ROBOT, _tools(60, 6, on_bed=True))
    lengths = np.array([n not in full.angle_names() and n not in ("bed_tx", "bed_ty") for n in full.names])
    scale = np.where(lengths, g0, 0.0)
    assert np.linalg.norm(J @ scale) <= 1e-8 * np.linalg.norm(J) * np.linalg.norm(scale)
    layout, poses = _tool_jacobian(ROBOT, _tools(40, 5))
    Jp = _jacobian(lambda g: poses(g)[1].ravel(), ROBOT.vector(layout))
    seen = Jp @ scale[:layout.size]
    assert np.linalg.norm(seen) > 1e-2 * np.linalg.norm(Jp) * np.linalg.norm(scale[:layout.size])


def _rod_shifts(layout):
    """(P, 18): rod i's two ends (A0_i and B_i) moved by the same unit vector along x, y or z."""
    V = np.zeros((layout.size, 18))
    for i in range(6):
        for k, axis in enumerate("xyz"):
            V[layout.index(f"{axis}A{i + 1}"), 3 * i + k] = V[layout.index(f"{axis}B{i + 1}"), 3 * i + k] = 1.0
    return V


def test_rod_shifts_are_exactly_invisible_and_12_of_them_keep_each_crank_rigid():
    """At the ideal geometry the effector never turns, so a rod moved whole leaves every closure: the 18
    shifts of the seam's rods are in the null space of the position Jacobian. 12 of them keep each crank one
    rigid body (its two joint circles centred on one axis): each rod along its crank's axis (6), and each
    crank moved across its axis with its effector joints (2 per crank)."""
    layout, poses = _tool_jacobian(ROBOT, _tools(40, 5))
    J = _jacobian(lambda g: poses(g)[1].ravel(), ROBOT.vector(layout))
    V = _rod_shifts(layout)
    assert np.max(np.abs(J @ V)) <= 1e-8 * np.max(np.abs(J))
    rigid = np.zeros((6, layout.size))      # across the axis, both joints' circle centres move alike
    for c in range(3):
        w = DELTA.axes[c]
        across = np.linalg.svd(np.eye(3) - np.outer(w, w))[0][:, :2]      # two unit vectors normal to w
        for k in range(2):
            for j, sign in ((0, 1.0), (1, -1.0)):
                rigid[2 * c + k, layout.indices([f"{a}A{2 * c + j + 1}" for a in "xyz"])] = sign * across[:, k]
    s = np.linalg.svd(rigid @ V, compute_uv=False)
    assert V.shape[1] - int(np.sum(s > 1e-9)) == 12


def test_with_the_cranks_perturbed_the_rod_shifts_become_weakly_visible():
    truth = perturb_robot(ROBOT, ROBOT.layout(), ROBOT.layout().names, np.random.default_rng(3),
                          length_sigma=2e-4, angle_sigma=2e-4)
    layout, poses = _tool_jacobian(truth, _tools(40, 5))
    J = _jacobian(lambda g: poses(g)[1].ravel(), truth.vector(layout))
    seen = np.linalg.norm(J @ _rod_shifts(layout), axis=0) / np.max(np.linalg.norm(J, axis=0))
    assert 1e-7 < seen.max() < 1e-2


def _parallel_truth(rng, sigma=5e-4):
    """The robot file with each crank's radius, zero angle and two rods' length moved by ``sigma`` (m, rad),
    the rods of a crank alike: the parallelograms stay exact and only parameters identify can see change."""
    lengths = DELTA.rod_lengths + np.repeat(rng.normal(0, sigma, (3, 1)), 2, axis=1)
    return replace(DELTA, crank_radii=DELTA.crank_radii + rng.normal(0, sigma, 3),
                   offsets=DELTA.offsets + rng.normal(0, sigma, 3), rod_lengths=lengths).robot()


def test_a_noise_free_position_campaign_recovers_a_known_geometry_to_1e_9():
    spec = MethodSpec("position", architecture="rss")
    ident = identify_method(ROBOT, spec)
    layout = spec.layout()
    rng = np.random.default_rng(12)
    truth = _parallel_truth(rng)
    campaign, _, _ = simulate_campaign(truth, spec, spec.default_configurations() * 3, rng, noise=None)
    result = calibrate(Problem(ROBOT, campaign, layout, Noise()), method="position")
    assert result.converged, result.message
    idx = layout.indices(ident.identifiable)
    error = result.robot.vector(layout)[idx] - truth.vector(layout)[idx]
    lengths = np.array([n not in layout.angle_names() for n in np.array(layout.names)[idx]])
    assert np.max(np.abs(error[lengths])) <= 1e-9 and np.max(np.abs(error[~lengths])) <= 1e-8
    held = np.setdiff1d(np.arange(layout.size), idx)
    np.testing.assert_array_equal(result.robot.vector(layout)[held], ROBOT.vector(layout)[held])
