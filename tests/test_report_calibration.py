"""The calibration report states what it was computed from and whether to trust it, on residuals that mean something."""
import hashlib
import re
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import numpy as np

from gcal.report import plots
from gcal.cli import main
from gcal.report.paper_report import verdict_html, calibration_report, correlated_pairs
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import save_robot
from tests.conftest import PNG_MAGIC, check_self_contained, small_calibration


def test_correlated_pairs_are_the_large_entries_of_the_correlation_matrix():
    result, *_ = small_calibration()
    pairs = correlated_pairs(result)
    C = result.correlation
    assert len(pairs) == int(np.sum(np.abs(C[np.triu_indices(len(C), k=1)]) > 0.9))
    assert all(abs(c) > 0.9 for _, _, c in pairs)
    assert [abs(c) for _, _, c in pairs] == sorted((abs(c) for _, _, c in pairs), reverse=True)


@dataclass(frozen=True)
class _Fit:                      # the fields CalibrationResult.fit carries
    chi2: float
    dof: int
    reduced_chi2: float
    noise_scale: float
    p_value: float
    consistent: bool
    linear: bool
    advice: str


class _WithFit:
    """A result with the honest-results fields, for the verdict box."""

    def __init__(self, result, fit):
        self._result, self.fit, self.status = result, fit, "converged"
        self.trusted = result.converged and fit.consistent

    def __getattr__(self, name):
        return getattr(self._result, name)


def test_verdict_box_reports_chi2_and_the_noise_floor():
    result, problem, before, after, *_ = small_calibration()
    z = plots.standardised_residuals(result, problem.noise)
    good = _Fit(1000.0, 980, 1000 / 980, (1000 / 980) ** 0.5, 0.31, True, True, "")
    text = verdict_html(_WithFit(result, good), problem, after, z)
    assert "Verdict: to be trusted" in text and "consistent with the stated noise" in text
    assert "χ² = 1000.0 for 980 degrees of freedom" in text
    bad = _Fit(4000.0, 980, 4000 / 980, (4000 / 980) ** 0.5, 0.0, False, True, "The noise is understated.")
    text = verdict_html(_WithFit(result, bad), problem, before, z)
    assert "Verdict: not to be trusted" in text and "not consistent with the stated noise" in text
    assert "The noise is understated." in text and "above the noise floor" in text
    floor = np.sqrt(3) * problem.noise.position
    assert f"noise floor of {1e6 * floor:.3g} µm" in text


def test_report_names_its_inputs_by_sha256(tmp_path, capsys):
    campaign, robot = tmp_path / "campaign.csv", tmp_path / "nominal.toml"
    save_robot(TABLE_1, robot)
    assert main(["simulate", "--method", "position", "--configs", "60", "--seed", "2", "--out", str(campaign)]) == 0
    argv = ["calibrate", "--data", str(campaign), "--robot", str(robot), "--noise", "q=2e-6,position=1e-5",
            "--holdout", "0.2", "--plots", str(tmp_path / "plots"), "--report"]
    assert main(argv) == 0
    capsys.readouterr()
    page = (tmp_path / "plots" / "report.html").read_text(encoding="utf-8")
    shown = dict(re.findall(r"<td><code>([^<]+)</code></td><td><code>([0-9a-f]{64})</code></td>", page))
    assert shown == {str(campaign): hashlib.sha256(campaign.read_bytes()).hexdigest(),
                     str(robot): hashlib.sha256(robot.read_bytes()).hexdigest()}
    assert "q = 2e-06 m — prismatic leg readings; position = 1e-05 m — measured F_E origin" in page
    assert "gcal calibrate --data " in page and "--holdout 0.2" in page
    assert re.search(r"gcal \d+\.\d+\.\d+, gtsam 4\.\d+\.\d+; computed \d{4}-\d\d-\d\d", page)
    assert "Verdict:" in page and "Standardised residuals" in page


def test_calibration_report_writes_every_figure(tmp_path):
    result, problem, before, after, held_out, truth = small_calibration()
    paths = calibration_report(tmp_path / "out", result, problem, before, after, held_out, truth=truth)
    names = [p.name for p in paths]
    assert names == ["estimates.png", "correlation.png", "residuals.png", "accuracy.png", "error_map.png",
                     "robot_3d.png", "report.html"]
    for p in paths[:-1]:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000, f"{p.name} looks empty ({len(data)} bytes)"
    page = check_self_contained(paths[-1])
    assert page.images == len(paths) - 1
    text = paths[-1].read_text(encoding="utf-8")
    for must in ("held at nominal", "Down-weighted", "RMS (µm)", result.message, "yB2"):
        assert must in text


def test_calibration_report_without_accuracy_or_html(tmp_path):
    result, problem, *_ = small_calibration()
    paths = calibration_report(tmp_path, result, problem, write_html=False)
    assert [p.name for p in paths] == ["estimates.png", "correlation.png", "residuals.png", "robot_3d.png"]
    assert not (tmp_path / "report.html").exists()
