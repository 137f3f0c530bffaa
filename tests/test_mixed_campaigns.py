"""Mixed campaigns: every row's columns decide its factors (docs/files.md)."""
import numpy as np

from gcal.factors.registry import geometry_vector
from gcal.estimation.calibration import calibrate
from gcal.io.campaign import Campaign, campaign_csv, read_campaign
from gcal.estimation.graph import Problem
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.parameters import FRAME_NAMES, GEOMETRY_NAMES, Layout
from gcal.model.robot import TABLE_1
from gcal.simulation.simulator import measure, perturb_robot, sample_locked_ujoint, sample_poses


def test_a_few_full_poses_with_many_positions_identify_everything(tmp_path):
    rng = np.random.default_rng(11)
    true = perturb_robot(TABLE_1, Layout(), GEOMETRY_NAMES, rng)
    R, t = sample_poses(true, 105, rng)
    campaign = Campaign.concatenate([measure(true, MethodSpec("pose"), R[:5], t[:5], rng, Noise()),
                            measure(true, MethodSpec("position"), R[5:], t[5:], rng, Noise())])
    path = tmp_path / "mixed.csv"
    path.write_text(campaign_csv(campaign))
    result = calibrate(Problem(TABLE_1, read_campaign(path), Layout()), method="pose+position")
    assert result.converged and result.rank == 42          # the 5 poses fix what positions alone cannot
    z = (result.estimate - geometry_vector(true, Layout())) / result.std
    assert np.abs(z).max() < 4
    assert set(result.residual_rms) == {"q", "position", "orientation"}


def test_encoders_with_a_locked_set_recover_the_geometry_without_noise():
    rng = np.random.default_rng(12)
    identifiable = [n for n in GEOMETRY_NAMES if n not in FRAME_NAMES]
    true = perturb_robot(TABLE_1, Layout(), identifiable, rng)
    R, t = sample_poses(true, 60, rng)
    R2, t2 = sample_locked_ujoint(true, 2, 40, rng)
    campaign = Campaign.concatenate([measure(true, MethodSpec("encoders", encoders=((1, 1),)), R, t),
                            measure(true, MethodSpec("locked", locked=("U2",)), R2, t2, lock="U2", lock_set=0)])
    result = calibrate(Problem(TABLE_1, campaign, Layout()), method="encoders+locked")
    assert result.converged and result.rank == 30
    assert set(np.array(result.names)[~result.identifiable]) == set(FRAME_NAMES)
    assert np.abs(result.estimate - geometry_vector(true, Layout())).max() < 1e-9
