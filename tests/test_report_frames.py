"""The report's frames: the instrument's pose with σ, the estimate in a best-fit frame, and the gauge in words.

Every σ shown is checked against sampling: parameters drawn from the
calibration's own covariance (seeded), carried through the same display map,
give the spread the report states.
"""
import html
import re
import tomllib
from functools import lru_cache

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from gcal.api import load_campaign, setup_calibration
from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.estimation.frame import pose_from_spec, register_points
from gcal.report.calibration_report import calibration_figures
from gcal.report.frames import (_base_columns, _full_covariance, _moved_to_fit, _pose_values, displayed,
                                largest_base_change, parse_report_frame, shown_poses)
from gcal.model.robot import TABLE_1
from tests.tolerances import ROUNDING, rounding

TRACKER = "2.5,0,0,0,0,40"
SAMPLES = 4000        # spread of a σ estimate from N samples: 1/√(2N) ≈ 1.1 %; checked to 6 %


@lru_cache(maxsize=1)
def _tracker(tmp):
    """A tracker campaign 2.5 m and 40° from the base, calibrated with its frame estimated and 20 % held out."""
    from pathlib import Path
    out = Path(tmp) / "tracker.csv"
    assert main(["simulate", "--method", "position", "--configs", "80", "--seed", "4", "--instrument-frame",
                 TRACKER, "--out", str(out)]) == 0
    fit = setup_calibration(load_campaign(out, 6), TABLE_1, holdout=0.2, seed=0).run()
    truth = tomllib.loads((Path(tmp) / "tracker.truth.toml").read_text())
    return fit, truth


@pytest.fixture(scope="module")
def tracker(tmp_path_factory):
    return _tracker(str(tmp_path_factory.mktemp("tracker")))


def _sampled_std(f, mean, C, seed):
    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal(mean, C, size=SAMPLES, method="eigh")
    return np.std([f(x) for x in draws], axis=0)


def test_report_frame_values():
    assert parse_report_frame(None, 6) is None and parse_report_frame("robot", 6) is None
    assert parse_report_frame("best-fit-base", 6) == tuple(range(6))
    assert parse_report_frame("best-fit:A1,A3,A5", 6) == (0, 2, 4)
    for bad, words in (("tilted", "must be"), ("best-fit:A1,A2", "at least three"), ("best-fit:A1,A2,A9", "A9"),
                       ("best-fit:A1,A1,A2", "twice"), ("best-fit:B1,A2,A3", "B1")):
        with pytest.raises(GcalInputError, match=words):
            parse_report_frame(bad, 6)


def test_the_instrument_pose_is_shown_as_simulated_within_3_sigma(tracker):
    fit, truth = tracker
    (pose,) = shown_poses(fit.result)
    R, t = pose_from_spec(TRACKER)
    true_R, true_t = np.array(truth["measurement_frame"]["rotation"]), np.array(truth["measurement_frame"]["translation"])
    np.testing.assert_allclose(true_R, R, atol=ROUNDING)
    np.testing.assert_allclose(true_t, t, atol=rounding(np.abs(true_t).max()))
    expected = np.array([*t, 0.0, 0.0, 40.0, *(-R.T @ t)])
    assert np.all(pose.std > 0)
    assert np.all(np.abs(pose.values - expected) <= 3 * pose.std), (pose.values - expected) / pose.std


def test_the_instrument_pose_sigma_is_the_spread_of_poses_drawn_from_the_covariance(tracker):
    fit, _ = tracker
    result = fit.result
    (pose,) = shown_poses(result)
    idx = [result.names.index(n) for n in ("frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y", "frame_z")]
    f = _pose_values(result.frame_origin.instrument_R_base, result.frame_origin.instrument_t_base)
    sampled = _sampled_std(f, result.estimate[idx], _full_covariance(result)[np.ix_(idx, idx)], seed=1)
    np.testing.assert_allclose(pose.std, sampled, rtol=0.06)


def test_best_fit_frame_display_removes_the_rigid_part_and_keeps_the_rest(tracker):
    result = tracker[0].result
    shown = displayed(result, tuple(range(6)))
    cols = _base_columns(result.names, 6)
    nominal = result.nominal_vector[cols]
    R, t = register_points(shown.estimate[cols], nominal)
    # Displayed joints are already in their best-fit frame: the fit onto nominal is the identity, to rounding
    # of metre-sized coordinates (1e-16 m each, a few hundred operations).
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t, 0.0, atol=1e-12)
    # Relative geometry is unchanged: every distance between two base joints.
    d = lambda A: np.linalg.norm(A[:, None] - A[None], axis=-1)                        # noqa: E731
    np.testing.assert_allclose(d(shown.estimate[cols]), d(result.estimate[cols]), rtol=0, atol=1e-12)
    others = np.setdiff1d(np.arange(len(result.names)), cols.ravel())
    np.testing.assert_array_equal(shown.estimate[others], result.estimate[others])
    np.testing.assert_array_equal(shown.std[others], result.std[others])
    # The gauge's effect: the frame-defining joints no longer carry the largest corrections.
    assert largest_base_change(shown)[1] < largest_base_change(result)[1]
    np.testing.assert_array_equal(result.robot.base, result.estimate[cols])          # the result is untouched


def test_best_fit_frame_sigma_is_the_spread_of_joints_drawn_from_the_covariance(tracker):
    result = tracker[0].result
    shown = displayed(result, (0, 2, 4))
    cols = _base_columns(result.names, 6)
    nominal = result.nominal_vector[cols]
    C = _full_covariance(result)[np.ix_(cols.ravel(), cols.ravel())]
    f = lambda flat: _moved_to_fit(flat.reshape(6, 3), nominal, (0, 2, 4)).ravel()  # noqa: E731
    sampled = _sampled_std(f, result.estimate[cols].ravel(), C, seed=2)
    # A1, A3, A5 lie in a plane of the fit: their z in its frame is exact (σ 0, shown as 0 below 1 nm).
    np.testing.assert_allclose(shown.std[cols.ravel()], sampled, rtol=0.06, atol=1e-9)
    assert np.all(shown.std[cols[[0, 2, 4], 2]] == 0)


def test_error_map_shows_held_out_positions_in_the_base_frame(tracker):
    fit = tracker[0]
    held = fit.campaign.subset(fit.held_out)
    figs = calibration_figures(fit.result, fit.problem, fit.before, fit.after, held)
    ax = figs["error_map"].axes[0]
    assert ax.get_xlabel() == "x (mm, base frame F_-1)" and ax.get_ylabel() == "y (mm, base frame F_-1)"
    assert ax.get_title().startswith("before: registered nominal")
    from gcal.model.kinematics import direct_kinematics
    _, t, ok = direct_kinematics(held.q, fit.result.robot)
    shown = ax.collections[0].get_offsets()
    # Measured positions carried into F_-1 by the estimated frame: the calibrated robot's positions there,
    # to the measurement noise (10 µm) and the frame's σ; 0.1 mm is ten times that.
    np.testing.assert_allclose(shown, 1e3 * t[:, :2], rtol=0, atol=0.1)


def test_estimates_have_one_unit_per_axis(tracker, tmp_path):
    fit = tracker[0]
    (ax,) = calibration_figures(fit.result, fit.problem)["estimates"].axes
    assert ax.get_ylabel() == "estimate − nominal (mm)"
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert not any(t.startswith(("frame_", "target_")) for t in ticks) and "xA3" in ticks
    # With an angle (inclinometers: gamma) the angles get their own axis in mrad.
    out = tmp_path / "inclinometers.csv"
    assert main(["simulate", "--method", "inclinometers", "--seed", "1", "--out", str(out)]) == 0
    fit = setup_calibration(load_campaign(out, 6), TABLE_1).run()
    lengths, angles = calibration_figures(fit.result, fit.problem)["estimates"].axes
    assert lengths.get_ylabel() == "estimate − nominal (mm)" and angles.get_ylabel() == "estimate − nominal (mrad)"
    assert [t.get_text() for t in angles.get_xticklabels()] == ["gamma"]
    assert "gamma" not in [t.get_text() for t in lengths.get_xticklabels()]


def test_report_page_has_one_verdict_the_pose_and_the_registered_nominal(tmp_path, capsys):
    campaign = tmp_path / "tracker.csv"
    assert main(["simulate", "--method", "position", "--configs", "80", "--seed", "4", "--instrument-frame",
                 TRACKER, "--out", str(campaign)]) == 0
    pages = {}
    for frame in ("robot", "best-fit-base"):
        plots, robot_out = tmp_path / f"plots-{frame}", tmp_path / f"robot-{frame}.toml"
        assert main(["calibrate", "--data", str(campaign), "--holdout", "0.2", "--plots", str(plots), "--report",
                     "--report-frame", frame, "--robot-out", str(robot_out)]) == 0
        pages[frame] = html.unescape((plots / "report.html").read_text(encoding="utf-8"))
    capsys.readouterr()
    assert (tmp_path / "robot-robot.toml").read_text() == (tmp_path / "robot-best-fit-base.toml").read_text()
    for frame, page in pages.items():
        assert page.count("Verdict:") == 1
        assert page.count("cannot be trusted") <= 1
        assert "<td>registered nominal (before)</td>" in page and "<td>nominal (before)</td>" not in page
        assert "<code>instrument_T_base</code>" in page and "frame_ry" not in page.split("id='instrument'")[0]
        assert "Frames and the gauge." in page
    assert "shown in the best-fit frame of all base joints" in pages["best-fit-base"]
    assert "Base coordinates are shown\nin the robot file's base frame" in pages["robot"]
    # The gauge paragraph's two numbers: the largest base correction in each frame, as measured.
    found = re.search(r"largest base correction is (\w+) ([\d.]+) mm; .* it is (\w+) ([\d.]+) mm", pages["robot"])
    assert found and float(found.group(4)) < float(found.group(2))


@pytest.mark.parametrize("argv, words", [
    (["--report-frame", "best-fit-base"], ["--report-frame", "--plots"]),
    (["--plots", "PLOTS", "--report-frame", "sideways"], ["--report-frame", "sideways"]),
    (["--plots", "PLOTS", "--report-frame", "best-fit:A1,A2,A7"], ["--report-frame", "A7"]),
])
def test_bad_report_frame_exits_2_and_writes_nothing(tmp_path, capsys, argv, words):
    campaign = tmp_path / "c.csv"
    assert main(["simulate", "--method", "position", "--configs", "20", "--out", str(campaign)]) == 0
    capsys.readouterr()
    argv = [str(tmp_path / "plots") if a == "PLOTS" else a for a in argv]
    code = main(["calibrate", "--data", str(campaign), *argv])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err
    assert not (tmp_path / "plots").exists()
