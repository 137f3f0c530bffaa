"""Tests of gcal.simulation.simulator: sampled workspace, locked-joint sets, perturbed robots, measurements."""
import math
from dataclasses import replace

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.model import kinematics
from gcal.io.campaign import read_campaign, write_campaign
from gcal.errors import GcalInputError
from gcal.factors.encoders import MEASUREMENT, predict_ujoint_angles
from gcal.factors.inclinometers import gamma_of, predict_inclinations
from gcal.factors.locked_joint import predict_sjoint_rotation
from gcal.model.lie import base_frame
from gcal.model.lie import logmap
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import GEOMETRY_NAMES, Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import (Workspace, measure, perturb_robot, sample_locked_sjoint, sample_locked_ujoint,
                           sample_poses, simulate_campaign)
from tests.tolerances import ROUNDING

R0, _ = base_frame(TABLE_1.base)


def assert_in_workspace(robot, R, t, workspace=Workspace()):
    lengths = kinematics.leg_lengths(R, t, robot)
    assert np.all(lengths >= robot.leg_length[0]) and np.all(lengths <= robot.leg_length[1])
    assert np.all(np.linalg.cond(kinematics.leg_jacobian(R, t, robot)) < workspace.max_condition)
    assert np.allclose(np.swapaxes(R, 1, 2) @ R, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)


def test_sample_poses_stay_in_the_box_with_legs_in_range_and_good_conditioning():
    ws = Workspace()
    R, t = sample_poses(TABLE_1, 500, np.random.default_rng(0), ws)
    assert R.shape == (500, 3, 3) and t.shape == (500, 3)
    assert_in_workspace(TABLE_1, R, t, ws)
    _, t_home = kinematics.home_pose(TABLE_1)
    assert np.all(np.abs(t - t_home) <= np.array(ws.translation) + 1e-12)
    # Roll/pitch/yaw each within ±15° bounds the total rotation angle by √3·15°.
    assert np.all(np.linalg.norm(logmap(R), axis=1) <= math.sqrt(3) * ws.rotation + 1e-12)


def test_sample_poses_is_reproducible_and_a_tight_condition_limit_is_honoured():
    a = sample_poses(TABLE_1, 50, np.random.default_rng(3))
    b = sample_poses(TABLE_1, 50, np.random.default_rng(3))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    ws = Workspace(max_condition=10.5)   # about 2 in 3 of Table 1's poses are this well conditioned
    R, t = sample_poses(TABLE_1, 200, np.random.default_rng(4), ws)
    assert_in_workspace(TABLE_1, R, t, ws)


def test_sample_poses_gives_up_with_a_clear_message_when_nothing_fits():
    with pytest.raises(GcalInputError, match="accepted in .* draws"):
        sample_poses(TABLE_1, 5, np.random.default_rng(0), Workspace(max_condition=1.5))


@pytest.mark.parametrize("kwargs", [{"n": 0}, {"n": 2.5}, {"n": True}])
def test_sample_poses_rejects_bad_counts(kwargs):
    with pytest.raises(GcalInputError, match="'n'"):
        sample_poses(TABLE_1, rng=np.random.default_rng(0), **kwargs)


@pytest.mark.parametrize("kwargs", [{"translation": (0.1, 0.1)}, {"translation": (0.1, -0.1, 0.1)},
                                    {"rotation": math.pi}, {"max_condition": 1.0},
                                    {"max_condition": float("nan")}])
def test_workspace_rejects_bad_ranges(kwargs):
    with pytest.raises(GcalInputError, match="workspace"):
        Workspace(**kwargs)


def test_workspace_describe():
    ws = Workspace(translation=(0.1, 0.1, 0.08), rotation=math.radians(15))
    assert ws.describe() == "±100 mm x, ±100 mm y, ±80 mm z, ±15° roll/pitch/yaw about home, leg Jacobian condition < 60"


@pytest.mark.parametrize("leg", [1, 4])
def test_locked_ujoint_keeps_the_leg_direction_and_varies_length_and_orientation(leg):
    R, t = sample_locked_ujoint(TABLE_1, leg, 100, np.random.default_rng(leg))
    assert_in_workspace(TABLE_1, R, t)
    a, b = TABLE_1.base[leg - 1], TABLE_1.platform[leg - 1]
    theta = predict_ujoint_angles(R, t, a, b, R0)
    assert np.max(np.abs(theta - theta[0])) < 1e-12
    lengths = kinematics.leg_lengths(R, t, TABLE_1)[:, leg - 1]
    assert np.ptp(lengths) > 0.05
    assert np.max(np.linalg.norm(logmap(np.swapaxes(R[:1], 1, 2) @ R), axis=1)) > math.radians(10)


@pytest.mark.parametrize("leg", [2, 6])
def test_locked_sjoint_keeps_the_leg_to_platform_rotation(leg):
    R, t = sample_locked_sjoint(TABLE_1, leg, 100, np.random.default_rng(leg))
    assert_in_workspace(TABLE_1, R, t)
    a, b = TABLE_1.base[leg - 1], TABLE_1.platform[leg - 1]
    R_rel = predict_sjoint_rotation(R, t, a, b, R0)
    assert np.max(np.abs(R_rel - R_rel[0])) < 1e-12
    theta = predict_ujoint_angles(R, t, a, b, R0)
    assert np.all(np.ptp(theta, axis=0) > math.radians(2))   # the leg does turn, on both axes
    assert np.ptp(kinematics.leg_lengths(R, t, TABLE_1)[:, leg - 1]) > 0.05


@pytest.mark.parametrize("sampler", [sample_locked_ujoint, sample_locked_sjoint])
@pytest.mark.parametrize("leg", [0, 7])
def test_locked_samplers_reject_a_leg_out_of_range(sampler, leg):
    with pytest.raises(GcalInputError, match="'leg'"):
        sampler(TABLE_1, leg, 10, np.random.default_rng(0))


def test_perturb_robot_changes_only_the_named_parameters():
    layout = Layout(measured=("gamma", "t1off2"))
    names = ("xA3", "zB5", "qoff2", "gamma", "t1off2")
    truth = perturb_robot(TABLE_1, layout, names, np.random.default_rng(0), length_sigma=1e-3, angle_sigma=1e-2)
    delta = geometry_vector(truth, layout) - geometry_vector(TABLE_1, layout)
    changed = {layout.names[i] for i in np.flatnonzero(delta)}
    assert changed == set(names)
    assert np.all(np.abs(delta[layout.indices(names[:3])]) < 5e-3)
    assert truth.name == "paper-table-1-truth"
    assert truth.leg_length == TABLE_1.leg_length


def test_perturb_robot_rejects_unknown_names():
    with pytest.raises(GcalInputError, match="unknown parameter 'gamma'"):
        perturb_robot(TABLE_1, Layout(), ("xA1", "gamma"), np.random.default_rng(0))


def test_measure_without_noise_reproduces_the_poses():
    truth = perturb_robot(TABLE_1, Layout(), GEOMETRY_NAMES, np.random.default_rng(1))
    R, t = sample_poses(truth, 200, np.random.default_rng(2))
    campaign = measure(truth, MethodSpec("pose"), R, t)
    R_dkm, t_dkm, converged = kinematics.direct_kinematics(campaign.q, truth)
    assert converged.all()
    assert np.max(np.abs(R_dkm - R)) < 1e-9 and np.max(np.abs(t_dkm - t)) < 1e-9
    assert np.array_equal(campaign.position, t)
    qw, qx, qy, qz = campaign.orientation.T
    assert np.all(qw >= 0)
    # Rotation matrix of a unit quaternion, element (0, 1) and (2, 0).
    assert np.allclose(2 * (qx * qy - qw * qz), R[:, 0, 1], atol=1e-12)
    assert np.allclose(2 * (qx * qz - qw * qy), R[:, 2, 0], atol=1e-12)


def test_measure_fills_only_what_the_method_measures():
    truth = perturb_robot(TABLE_1, Layout(measured=("gamma",)), ("gamma",), np.random.default_rng(0), angle_sigma=1e-2)
    R, t = sample_poses(truth, 20, np.random.default_rng(1))
    position = measure(truth, MethodSpec("position"), R, t)
    assert position.has_position.all() and not position.has_pose.any() and not position.has_alpha.any()
    incl = measure(truth, MethodSpec("inclinometers"), R, t)
    assert np.array_equal(incl.alpha, predict_inclinations(R, gamma_of(truth)))
    assert not incl.has_position.any() and not incl.encoder_mask.any()
    enc_spec = MethodSpec("encoders", encoders=((1, 1), (3, 2)))
    offsets = dict.fromkeys(MEASUREMENT.nominal_parameters(truth.base, truth.platform), 1e-3)   # every t<j>off<i>
    enc_truth = replace(truth, measured=truth.measured | offsets)
    enc = measure(enc_truth, enc_spec, R, t)
    assert enc.encoder_mask.sum() == 2 * 20
    R0_truth, _ = base_frame(enc_truth.base)
    theta3 = predict_ujoint_angles(R, t, enc_truth.base[2], enc_truth.platform[2], R0_truth)
    assert np.allclose(enc.encoders[:, 2, 1], theta3[:, 1] + 1e-3, atol=ROUNDING)


def test_measure_noise_has_the_requested_spread():
    R, t = sample_poses(TABLE_1, 2000, np.random.default_rng(5))
    noise = Noise(q=3e-6, position=2e-5, orientation=4e-5, angle=5e-5)
    exact = measure(TABLE_1, MethodSpec("pose"), R, t)
    noisy = measure(TABLE_1, MethodSpec("pose"), R, t, rng=np.random.default_rng(6), noise=noise)
    assert np.std(noisy.q - exact.q) == pytest.approx(noise.q, rel=0.1)
    assert np.std(noisy.position - exact.position) == pytest.approx(noise.position, rel=0.1)
    qw, qv = exact.orientation[:, 0], exact.orientation[:, 1:]
    pw, pv = noisy.orientation[:, 0], noisy.orientation[:, 1:]
    # Body rotation error of q⁻¹p, vector part, is ≈ ν/2.
    err = 2 * (qw[:, None] * pv - pw[:, None] * qv - np.cross(qv, pv))
    assert np.std(err) == pytest.approx(noise.orientation, rel=0.1)
    incl = MethodSpec("inclinometers")
    d_alpha = (measure(TABLE_1, incl, R, t, np.random.default_rng(7), noise).alpha
               - measure(TABLE_1, incl, R, t).alpha)
    assert np.std(d_alpha) == pytest.approx(noise.angle, rel=0.1)


def test_measure_validates_its_arguments():
    R, t = sample_poses(TABLE_1, 4, np.random.default_rng(0))
    with pytest.raises(GcalInputError, match="rng"):
        measure(TABLE_1, MethodSpec("pose"), R, t, noise=Noise())
    with pytest.raises(GcalInputError, match="lock"):
        measure(TABLE_1, MethodSpec("locked", locked=("U1",)), R, t)
    with pytest.raises(GcalInputError, match="names no joint"):
        measure(TABLE_1, MethodSpec("locked", locked=("U1",)), R, t, lock="U7", lock_set=0)
    with pytest.raises(GcalInputError, match="poses"):
        measure(TABLE_1, MethodSpec("pose"), R[:, :2], t)


@pytest.mark.parametrize("spec", [MethodSpec("pose"), MethodSpec("position"), MethodSpec("inclinometers"),
                                  MethodSpec("encoders", encoders=((1, 1), (1, 2), (4, 2))),
                                  MethodSpec("locked", locked=("U1", "S4", "U5"))],
                         ids=lambda s: s.describe())
def test_simulated_campaign_round_trips_through_csv(spec, tmp_path):
    campaign, R, t = simulate_campaign(TABLE_1, spec, 20, np.random.default_rng(0), noise=Noise())
    assert campaign.n == 20 and R.shape == (20, 3, 3) and t.shape == (20, 3)
    assert_in_workspace(TABLE_1, R, t)
    write_campaign(campaign, tmp_path / "c.csv")
    back = read_campaign(tmp_path / "c.csv")
    for attr in ("q", "position", "orientation", "alpha", "encoders", "lock_set"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(campaign, attr))
    assert back.lock == campaign.lock


def test_locked_campaign_splits_the_configurations_over_the_lock_sets():
    spec = MethodSpec("locked", locked=("U1", "s4", "U5"))
    campaign, R, t = simulate_campaign(TABLE_1, spec, 20, np.random.default_rng(1))
    sets = campaign.lock_sets()
    assert [(kind, leg, len(rows)) for kind, leg, rows in sets.values()] == [("U", 1, 7), ("S", 4, 7), ("U", 5, 6)]
    rows_u1, rows_s4 = sets[0][2], sets[1][2]
    theta = predict_ujoint_angles(R[rows_u1], t[rows_u1], TABLE_1.base[0], TABLE_1.platform[0], R0)
    assert np.max(np.abs(theta - theta[0])) < 1e-12
    R_rel = predict_sjoint_rotation(R[rows_s4], t[rows_s4], TABLE_1.base[3], TABLE_1.platform[3], R0)
    assert np.max(np.abs(R_rel - R_rel[0])) < 1e-12
    with pytest.raises(GcalInputError, match="at least 6"):
        simulate_campaign(TABLE_1, spec, 5, np.random.default_rng(1))
