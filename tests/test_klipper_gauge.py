"""identify and calibrate with --model klipper-basic|klipper-extended, end to end, on Klipper's test printer and on
simulated printers: the numbers of Klipper's own test (facts), σ, the χ² test, the rank against an independent one."""
import json
import re

import numpy as np
import pytest

from benchmarks.klipper_descent import default_points, disc_points
from gcal.cli import main
from gcal.estimation.klipper_fit import Observations, fit_reduced, klipper_weights, noise_interval
from gcal.estimation.chi2 import cdf as chi2_cdf
from gcal.estimation.fit import CONSISTENT_NOISE_SCALE
from gcal.estimation.klipper_identify import RANK_TOLERANCE
from gcal.io.delta_files import read_delta_robot
from gcal.io.klipper import read_klipper_printer
from gcal.model.klipper_delta import BASIC, EXTENDED, analyze_distances, analyze_stable_pairs
from tests.conftest import ROOT
from tests.klipper_printer import ANALYZE, HEIGHTS, NOMINAL, SAVED, STABLE

EXAMPLES = ROOT / "examples" / "klipper"
ANGLE_OR_MM = 1e-4           # the bound on radius, angles and endstops (mm, degrees)
# Two runs of one Levenberg-Marquardt from two starts stop within their step test, 1e-12 of the parameters'
# size (about 1e3 mm): 1e-9 mm, far below every σ here (1e-5 mm and more).
SAME_OPTIMUM = 1e-7


def _import(tmp_path, cfg):
    robot, campaign = tmp_path / "printer.toml", tmp_path / "probes.csv"
    assert main(["import", "klipper", str(cfg), "--robot-out", str(robot), "--out", str(campaign)]) == 0
    return robot, campaign


def _calibrate(tmp_path, capsys, robot, campaign, model, *extra):
    out, robot_out = tmp_path / f"{model}.json", tmp_path / f"{model}.toml"
    capsys.readouterr()
    code = main(["calibrate", "--model", model, "--robot", str(robot), "--data", str(campaign), "--out", str(out),
                 "--robot-out", str(robot_out), *extra])
    printed = capsys.readouterr()
    return code, json.loads(out.read_text()), robot_out, printed


def _estimates(result):
    return np.array([p["estimate"] for p in result["parameters"].values()])


def _nominal_config(tmp_path):
    """printer.cfg started from its commented nominal values: those uncommented, the saved geometry removed."""
    text = (EXAMPLES / "printer.cfg").read_text()
    for key in ("delta_radius", "position_endstop", "arm_length"):
        text = text.replace(f"#{key}:", f"{key}:")
    text = re.sub(r"^#\*# (delta_radius|angle|arm_length|position_endstop) = .*\n", "", text, flags=re.M)
    path = tmp_path / "nominal.cfg"
    path.write_text(text)
    return path


def test_extended_through_the_command_line_is_the_in_process_fit(tmp_path, capsys):
    """Heights and DELTA_ANALYZE distances (converted at the nominal geometry, as Klipper does and as the
    import keeps them): the saved radius, angles and endstops within 1e-4, the arms within 2σ, at the fit's
    own optimum; the export gives the fitted values back as the block to paste."""
    robot, campaign = _import(tmp_path, EXAMPLES / "printer_analyzed.cfg")
    code, result, robot_out, _ = _calibrate(tmp_path, capsys, robot, campaign, "klipper-extended")
    assert code == 0 and result["converged"] and result["fit"]["dof"] == 10
    saved = read_klipper_printer(EXAMPLES / "printer_analyzed.cfg").probe
    d = analyze_distances(ANALYZE["center_dists"], ANALYZE["center_pillar_widths"], ANALYZE["outer_dists"],
                          ANALYZE["outer_pillar_widths"], ANALYZE["scale"])
    assert np.array_equal(saved.distances, d)
    for kept, converted in zip(saved.distance_stable, analyze_stable_pairs(NOMINAL, ANALYZE["scale"])):
        assert np.max(np.abs(kept - converted)) <= 5e-4        # Klipper saves the steps with three decimals
    hs, ds = klipper_weights(len(HEIGHTS), len(d))
    obs = Observations(heights=saved.heights, height_stable=saved.height_stable, distances=saved.distances,
                       distance_stable=saved.distance_stable, height_sigma=hs, distance_sigma=ds)
    inproc = fit_reduced(NOMINAL, obs, EXTENDED)
    got, std = _estimates(result), np.array([p["std"] for p in result["parameters"].values()])
    assert list(result["parameters"]) == list(EXTENDED)
    assert np.max(np.abs(got - inproc.model.vector(EXTENDED))) <= SAME_OPTIMUM
    np.testing.assert_allclose(std, inproc.std, rtol=1e-3)
    gap = got - SAVED.vector(EXTENDED)
    assert np.max(np.abs(gap[:6])) <= ANGLE_OR_MM and np.all(np.abs(gap) <= 2 * std)
    block = tmp_path / "klipper.cfg"
    assert main(["export", str(robot_out), "--format", "klipper", "--out", str(block)]) == 0
    text = block.read_text()
    assert f"delta_radius: {result['klipper']['delta_radius']:.6f}" in text
    for t in "abc":
        step = result["klipper"][f"stepper_{t}"]
        assert f"arm_length: {step['arm_length']:.6f}\nposition_endstop: {step['position_endstop']:.6f}" in text


def test_basic_on_the_heights_from_the_nominal_values(tmp_path, capsys):
    """DELTA_CALIBRATE's data from the config's commented nominal printer lands within 2e-4 of it; one degree
    of freedom is left, and the printout says what that means for σ."""
    robot, campaign = _import(tmp_path, _nominal_config(tmp_path))
    assert np.allclose(read_delta_robot(robot).rod_lengths, 0.333)
    code, result, _, printed = _calibrate(tmp_path, capsys, robot, campaign, "klipper-basic")
    assert code == 0 and result["fit"]["dof"] == 1
    assert np.max(np.abs(_estimates(result) - NOMINAL.vector(BASIC))) <= 2e-4
    low, high = result["fit"]["sigma_interval_95"]
    assert (round(low, 2), round(high, 1)) == (0.45, 31.9)
    assert result["fit"]["points_for_sigma_within_20_percent"] == 75
    assert "known from 1 degree of freedom: the true σ is 0.45 to 31.91 times the fit's (95 %); 75 measurements" \
        in printed.out


def _simulated_campaign(tmp_path, seed, sigma_mm, n_random=30):
    """A printer 0.1 mm and 0.05° off the nominal, probed at Klipper's 7 points and ``n_random`` in the disc."""
    rng = np.random.default_rng(seed)
    truth = NOMINAL.with_vector(BASIC, NOMINAL.vector(BASIC) + rng.normal(0, [0.1, 0.05, 0.05, 0.1, 0.1, 0.1]))
    xy = np.vstack([default_points(50.0), disc_points(50.0, n_random, rng)])
    stable = truth.stable_position(np.column_stack([xy, np.zeros(len(xy))]))
    q = stable * NOMINAL.step_distances[0] * 1e-3
    heights = rng.normal(0.0, sigma_mm, len(xy)) * 1e-3
    path = tmp_path / f"sim{seed}.csv"
    path.write_text("config,q1,q2,q3,probe_z\n" + "".join(
        f"p{i},{float(a)!r},{float(b)!r},{float(c)!r},{float(h)!r}\n"
        for i, ((a, b, c), h) in enumerate(zip(q, heights))))
    return truth, path


def test_stated_noise_recovers_a_printer_within_4_sigma_and_passes_the_chi2_test(tmp_path, capsys):
    robot, _ = _import(tmp_path, _nominal_config(tmp_path))
    truth, campaign = _simulated_campaign(tmp_path, 5, 0.02)
    code, result, robot_out, _ = _calibrate(tmp_path, capsys, robot, campaign, "klipper-basic", "--noise", "probe=2e-5")
    assert code == 0 and result["fit"]["passed"] and result["noise"]["stated"]
    std = np.array([p["std"] for p in result["parameters"].values()])
    assert np.all(np.abs(_estimates(result) - truth.vector(BASIC)) <= 4 * std)
    fitted = read_delta_robot(robot_out)
    assert np.allclose(fitted.step_distances, read_delta_robot(robot).step_distances, rtol=0, atol=0)


def test_understated_noise_exits_3_and_keeps_the_robot_file(tmp_path, capsys):
    robot, _ = _import(tmp_path, _nominal_config(tmp_path))
    _, campaign = _simulated_campaign(tmp_path, 6, 0.02)
    code, result, robot_out, printed = _calibrate(tmp_path, capsys, robot, campaign, "klipper-basic",
                                                  "--noise", "probe=2e-6")
    assert code == 3 and result["fit"]["passed"] is False and not robot_out.exists()
    assert "outside its 99.9 % interval" in printed.err and len(printed.err.splitlines()) == 1


def test_the_noise_interval_covers_the_true_sigma_in_95_percent_of_7_point_fits():
    """Fits of 6 parameters to 7 noisy heights, the noise estimated by each fit: the true σ lies inside the
    stated 0.45–31.9× interval of the fit's in 95 % of them (a wrong ν or a wrong law would miss)."""
    rng = np.random.default_rng(8)
    sigma, trials = 0.02, 2000
    low, high = noise_interval(1)
    stable = NOMINAL.stable_position(np.column_stack([default_points(50.0), np.zeros(7)]))
    inside = window = 0
    lo, hi = CONSISTENT_NOISE_SCALE
    for _ in range(trials):
        fit = fit_reduced(NOMINAL, Observations(heights=rng.normal(0, sigma, 7), height_stable=stable), BASIC)
        assert fit.dof == 1
        inside += low <= sigma / fit.noise_scale <= high
        window += lo <= fit.noise_scale / sigma <= hi          # the noise-scale window with σ stated
    assert abs(inside / trials - 0.95) <= 4 * np.sqrt(0.95 * 0.05 / trials)
    # docs/klipper.md: an honest fit with ν = 1 falls outside [0.5, 2] 43 % of the time
    outside = 1.0 - (chi2_cdf(hi ** 2, 1) - chi2_cdf(lo ** 2, 1))
    assert round(outside, 2) == 0.43
    assert abs((1 - window / trials) - outside) <= 4 * np.sqrt(outside * (1 - outside) / trials)


def _fd_jacobian(model, obs, names, h=1e-6):
    """Whitened residuals' derivatives by central differences of the kinematics alone (not the analytic rows)."""
    x = model.vector(names)

    def r(v):
        m = model.with_vector(names, v)
        parts = [(m.position(obs.height_stable)[:, 2] - obs.heights) / obs.height_sigma]
        if obs.distances is not None:
            a, b = m.position(obs.distance_stable[0]), m.position(obs.distance_stable[1])
            parts.append((np.linalg.norm(a - b, axis=1) - obs.distances) / obs.distance_sigma)
        return np.concatenate(parts)
    return np.column_stack([(r(x + h * e) - r(x - h * e)) / (2 * h) for e in np.eye(len(x))])


@pytest.mark.parametrize("model,label,rank", [("klipper-basic", "heights", 6), ("klipper-extended", "heights", 7),
                                              ("klipper-extended", "heights and distances", 9)])
def test_identify_rank_and_weakest_sigma_against_finite_differences(tmp_path, capsys, model, label, rank):
    robot, campaign = _import(tmp_path, EXAMPLES / "printer_analyzed.cfg")
    out = tmp_path / "ident.json"
    assert main(["identify", "--method", "probe", "--model", model, "--robot", str(robot), "--data", str(campaign),
                 "--noise", "probe=1e-5", "--json", str(out)]) == 0
    analysis = next(a for a in json.loads(out.read_text())["analyses"] if a["data"] == label)
    names = BASIC if model == "klipper-basic" else EXTENDED
    hs, ds = klipper_weights(7, 12)
    with_d = label != "heights"
    d = analyze_distances(ANALYZE["center_dists"], ANALYZE["center_pillar_widths"], ANALYZE["outer_dists"],
                          ANALYZE["outer_pillar_widths"])
    obs = Observations(heights=HEIGHTS, height_stable=STABLE, distances=d if with_d else None,
                       distance_stable=analyze_stable_pairs(NOMINAL) if with_d else None,
                       height_sigma=0.01, distance_sigma=0.01 * ds / hs)
    arc = np.array([SAVED.radius * np.pi / 180 if n.startswith("angle") else 1.0 for n in names])
    s = np.linalg.svd(_fd_jacobian(SAVED, obs, names) / arc, compute_uv=False)
    fd_rank = int(np.sum(s > 1e-6 * s[0]))          # the differences' own error is about 1e-9 relative
    assert analysis["rank"] == fd_rank == rank and analysis["n_params"] == len(names)
    assert len(analysis["undetermined"]) == len(names) - rank
    weakest = analysis["weak"][0]
    assert weakest["sigma_mm"] == pytest.approx(1.0 / s[rank - 1], rel=1e-4)
    if model == "klipper-extended":      # the weak arm combination: all three arms together, with the radius
        arms = np.array([weakest["coefficients"][f"arm_{t}"] for t in "abc"])
        assert np.all(arms * arms[0] > 0) and np.min(np.abs(arms)) > 0.5
    assert RANK_TOLERANCE * s[0] < s[rank - 1]


def test_identify_bed_tilt_is_what_a_tilted_bed_does_to_the_fit(tmp_path, capsys):
    """The parameter change identify states for a bed tilted 1 mm/m along x is the change of a fit to heights
    measured on a bed so tilted (to first order: the tilt is small)."""
    robot, campaign = _import(tmp_path, _nominal_config(tmp_path))
    out = tmp_path / "ident.json"
    assert main(["identify", "--method", "probe", "--model", "klipper-basic", "--robot", str(robot), "--data",
                 str(campaign), "--noise", "probe=1e-5", "--json", str(out)]) == 0
    stated = json.loads(out.read_text())["analyses"][0]["bed_tilt"]["x"]
    xy = NOMINAL.position(STABLE)[:, :2]
    base = fit_reduced(NOMINAL, Observations(heights=HEIGHTS, height_stable=STABLE), BASIC)
    small = 1e-2             # a hundredth of the tilt, scaled back: the first order the statement is
    tilted = fit_reduced(NOMINAL, Observations(heights=HEIGHTS + small * 1e-3 * xy[:, 0], height_stable=STABLE),
                         BASIC)
    change = (tilted.model.vector(BASIC) - base.model.vector(BASIC)) / small
    got = np.array([stated["change"][n] for n in BASIC])
    assert np.max(np.abs(got - change)) <= 1e-2 * np.max(np.abs(change))
    assert stated["absorbed"] > 0.99


@pytest.mark.parametrize("args,words", [
    (["--robot", str(ROOT / "robots" / "eight_legs.toml")], ["--robot must be a delta robot file"]),
    (["--noise", "q=1e-6"], ["--noise", "probe=σ and distance=σ"]),
    (["--noise", "probe=1e-5,distance=abc"], ["distance must be a number"]),
    (["--noise", "distance=1e-5"], ["needs probe=σ"]),
    (["--holdout", "0.2"], ["--holdout: not with --model klipper-basic"]),
    (["--report"], ["--report: not with --model klipper-basic"]),
    (["--method", "position"], ["--method position", "--method probe"]),
    (["--noise-scale", "estimate"], ["--noise-scale estimate: not with --model klipper-basic"]),
    (["--leg-units", "mm"], ["--leg-units mm"]),
], ids=["hexapod", "noise-key", "noise-value", "distance-alone", "holdout", "report", "method", "noise-scale", "leg-units"])
def test_calibrate_klipper_refusals(tmp_path, capsys, args, words):
    robot, campaign = _import(tmp_path, EXAMPLES / "printer.cfg")
    argv = ["calibrate", "--model", "klipper-basic", "--robot", str(robot), "--data", str(campaign),
            "--out", str(tmp_path / "r.json"), *args]
    if args[0] == "--robot":
        argv = argv[:3] + argv[5:] + args
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and all(w in err for w in words), err
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("rows,words", [
    ("config,q1,q2,q3,probe_z\na,0.3,0.3,0.3,\n", ["row 1", "one of probe_z"]),
    ("config,q1,q2,q3,probe_z,tool_z\na,0.3,0.3,0.3,0,0\n", ["row 1", "probe_z, tool_z"]),
    ("config,q1,q2,q3,probe_z,bogus\na,0.3,0.3,0.3,0,1\n", ["'bogus'"]),
    ("config,q1,q2,probe_z\na,0.3,0.3,0\n", ["missing column 'q3'"]),
    ("config,q1,q2,q3,probe_z\na,0.3,x,0.3,0\n", ["row 1", "q2"]),
    ("config,q1,q2,q3,distance\na,0.3,0.3,0.3,0.06\n", ["row 1", "distance_q1"]),
    ("config,q1,q2,q3,probe_z\na,0.3,0.3,0.3,0\n", ["6 parameters", "5 more"]),
], ids=["nothing", "two", "unknown", "no-q3", "not-a-number", "distance-alone", "too-few"])
def test_malformed_delta_campaigns(tmp_path, capsys, rows, words):
    robot, _ = _import(tmp_path, EXAMPLES / "printer.cfg")
    bad = tmp_path / "bad.csv"
    bad.write_text(rows)
    code = main(["calibrate", "--model", "klipper-basic", "--robot", str(robot), "--data", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and all(w in err for w in words), err


def test_a_robot_klippers_model_cannot_describe_is_refused(tmp_path, capsys):
    robot, campaign = _import(tmp_path, EXAMPLES / "printer.cfg")
    tilted = tmp_path / "tilted.toml"
    tilted.write_text(robot.read_text().replace("length = 0.333000032", "length = 0.333300032", 1))
    code = main(["calibrate", "--model", "klipper-basic", "--robot", str(tilted), "--data", str(campaign)])
    err = capsys.readouterr().err
    assert code == 2 and "not one Klipper's model describes" in err and "--model full" in err


def test_the_docs_figures_are_made_by_their_script(tmp_path):
    import subprocess
    import sys
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "klipper_figures.py"), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    for name in ("klipper_noise.png", "klipper_combinations.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (ROOT / "docs" / name).exists() and f"]({name})" in (ROOT / "docs" / "klipper.md").read_text()


def test_montecarlo_nees_of_klipper_basic_is_inside_its_interval(tmp_path, capsys):
    """200 trials of 37 simulated heights each, the noise stated: the mean NEES of the 6 parameters is inside
    its exact 99.9 % interval [χ²_0.0005(1200), χ²_0.9995(1200)]/200."""
    from gcal.estimation.chi2 import quantile
    robot, _ = _import(tmp_path, EXAMPLES / "printer_analyzed.cfg")
    out = tmp_path / "mc.json"
    code = main(["montecarlo", "--method", "probe", "--model", "klipper-basic", "--robot", str(robot),
                 "--trials", "200", "--seed", "1", "--noise", "probe=2e-5", "--json", str(out)])
    mc = json.loads(out.read_text())
    low, high = quantile(0.0005, 1200) / 200, quantile(0.9995, 1200) / 200
    assert mc["nees_interval_999"] == pytest.approx([low, high], rel=1e-12)
    assert code == 0 and mc["inside"] and low <= mc["mean_nees"] <= high and mc["n_points"] == 37


@pytest.mark.parametrize("args,words", [
    (["--configs", "20"], ["--configs: not with --model klipper-extended"]),
    (["--frame", "estimate"], ["--frame estimate"]),
    ([], ["--data is required"]),
], ids=["configs", "frame", "no-data"])
def test_identify_klipper_refusals(tmp_path, capsys, args, words):
    robot, campaign = _import(tmp_path, EXAMPLES / "printer.cfg")
    data = [] if not args else ["--data", str(campaign)]
    code = main(["identify", "--method", "probe", "--model", "klipper-extended", "--robot", str(robot), *data, *args,
                 "--json", str(tmp_path / "i.json")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and all(w in err for w in words), err
    assert not (tmp_path / "i.json").exists()


def test_calibrate_writes_the_gauges_figures(tmp_path, capsys):
    robot, campaign = _import(tmp_path, EXAMPLES / "printer_analyzed.cfg")
    plots = tmp_path / "plots"
    code, _, _, printed = _calibrate(tmp_path, capsys, robot, campaign, "klipper-extended", "--plots", str(plots))
    assert code == 0 and f"wrote 2 files to {plots}" in printed.out
    assert sorted(p.name for p in plots.iterdir()) == ["klipper_combinations.png", "klipper_noise.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in plots.iterdir())
