"""The rotary delta robot file through the command line: identify's rank against the independent numerical
ranks, a simulate → calibrate round trip from a truth with each crank rigid (a rotary delta file out that reads
back), the methods and the export that do not apply refused with one line."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from gcal.cli import main
from gcal.io.methods import MethodSpec
from gcal.io.rotary_delta_files import read_rotary_delta_robot
from gcal.model.delta import rigid_carriages
from gcal.model.lie import wrap_angle
from tests.test_rotary_delta_estimation import probe_rank, position_rank

ROBOT = Path(__file__).resolve().parent.parent / "robots" / "rotary_delta.toml"
DELTA = read_rotary_delta_robot(ROBOT)
# At the default perturbation (1 mm, 1 mrad) the position fit stops at its 100 iterations (exit 3; seeds 1-3);
# at 0.5 mm one seed in three converges, at 0.2 mm all three: the round trip is tested there.
PERTURBATION = "2e-4"


@pytest.mark.parametrize("method, rank", [("probe", probe_rank), ("position", position_rank)])
def test_identify_on_a_rotary_delta_file_gives_the_independent_rank(tmp_path, capsys, method, rank):
    out = tmp_path / "i.json"
    assert main(["identify", "--robot", str(ROBOT), "--method", method, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["rank"] == rank()


def _readings(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows, np.array([[float(r[f"q{k}"]) for k in (1, 2, 3)] for r in rows])


def test_simulate_and_calibrate_a_rotary_delta_recover_every_identifiable_parameter(tmp_path, capsys):
    data, out, result = tmp_path / "c.csv", tmp_path / "cal.toml", tmp_path / "r.json"
    assert main(["simulate", "--robot", str(ROBOT), "--method", "position", "--seed", "2", "--length-error",
                 PERTURBATION, "--angle-error", PERTURBATION, "--out", str(data)]) == 0
    truth = read_rotary_delta_robot(tmp_path / "c.truth.toml")
    rows, q = _readings(data)
    assert list(rows[0]) == ["config", "q1", "q2", "q3", "px", "py", "pz"]      # one reading per crank
    seam = truth.robot()
    np.testing.assert_array_equal(rigid_carriages(seam).leg_parameters, seam.leg_parameters)   # cranks rigid
    np.testing.assert_array_equal(rigid_carriages(seam).offsets, seam.offsets)
    assert np.max(np.abs(truth.rod_lengths - DELTA.rod_lengths)) > 1e-5           # perturbed
    assert main(["calibrate", "--robot", str(ROBOT), "--data", str(data), "--frame", "base", "--robot-out",
                 str(out), "--out", str(result)]) == 0
    fit = json.loads(result.read_text())
    layout = MethodSpec("position", architecture="rss").layout()
    g = seam.vector(layout)
    z = {}
    for i, name in enumerate(layout.names):
        p = fit["parameters"][name]
        if p["identifiable"]:
            d = p["estimate"] - g[i]
            z[name] = (wrap_angle(d) if name.startswith(("az", "el", "qoff")) else d) / p["std"]
    assert len(z) == fit["rank"] == position_rank()
    assert max(abs(v) for v in z.values()) < 4, sorted(z.items(), key=lambda kv: -abs(kv[1]))[:3]
    # the file written is the rigid-crank rotary delta of the fitted seam (each crank's two rods' axes, radii
    # and zero angles averaged), and reads back to it
    estimate = np.array([fit["parameters"][name]["estimate"] for name in layout.names])
    expected = DELTA.with_seam(DELTA.robot().with_vector(layout, estimate))
    calibrated = read_rotary_delta_robot(out)
    assert calibrated.name.startswith(DELTA.name)
    for f in ("axes", "offsets", "crank_radii", "crank_joints", "effector_joints", "rod_lengths"):
        np.testing.assert_allclose(getattr(calibrated, f), getattr(expected, f), rtol=0, atol=1e-12)
    _, tool, converged = calibrated.tool_at(q)
    assert converged.all()


def test_a_rotary_delta_is_written_back_from_its_own_seam():
    same = DELTA.with_seam(DELTA.robot())
    for f in ("shoulder_points", "axes", "offsets", "crank_radii", "crank_joints", "effector_joints",
              "rod_lengths", "bed_point", "bed_normal", "probe_offset"):
        np.testing.assert_allclose(getattr(same, f), getattr(DELTA, f), rtol=0, atol=1e-15)


@pytest.mark.parametrize("argv, words", [
    (["identify", "--robot", str(ROBOT), "--method", "ballbar"], ["does not apply to a delta", "probe"]),
    (["montecarlo", "--robot", str(ROBOT), "--method", "inclinometers", "--trials", "2"], ["does not apply"]),
    (["export", str(ROBOT), "--format", "klipper", "--out", "k.cfg"], ["rotary delta", "not"]),
    (["export", str(ROBOT), "--format", "linuxcnc", "--out", "k.hal"], ["--format klipper"]),
])
def test_what_does_not_apply_to_a_rotary_delta_is_one_line(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err
    assert not list(tmp_path.iterdir())


def test_a_rotary_delta_campaign_names_a_reading_it_cannot_use(tmp_path, capsys):
    data = tmp_path / "c.csv"
    data.write_text("config,q1,q2,q3,q4,px,py,pz\n1,0.1,0.1,0.1,0.1,0,0,0.2\n")
    assert main(["calibrate", "--robot", str(ROBOT), "--data", str(data), "--robot-out", str(tmp_path / "r.toml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "'q4'" in err and str(data) in err, err
    assert not (tmp_path / "r.toml").exists()
