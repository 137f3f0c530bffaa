"""Bad input, case by case: one line ``gcal: error: …`` naming what is wrong, exit status 2, nothing written.

Each case runs ``gcal.cli.main`` in-process in a directory holding a valid
campaign and robot file, and checks that the directory is exactly as it was
afterwards. The categories are the rows of docs/bad-input.md.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcal.io.campaign import read_campaign, write_campaign
from gcal.cli import main
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml
from gcal.simulation.simulator import simulate_campaign

ROOT = Path(__file__).resolve().parent.parent
GOOD_ROBOT = robot_toml(TABLE_1)


@pytest.fixture(scope="module")
def campaign_text(tmp_path_factory):
    d = tmp_path_factory.mktemp("good")
    assert main(["simulate", "--method", "position", "--configs", "40", "--seed", "1", "--out", str(d / "c.csv")]) == 0
    return (d / "c.csv").read_text()


@pytest.fixture
def work(tmp_path, campaign_text, monkeypatch):
    """A directory with a valid campaign ``c.csv``, robot ``r.toml`` and an empty ``sub/``; the cwd."""
    (tmp_path / "c.csv").write_text(campaign_text)
    (tmp_path / "r.toml").write_text(GOOD_ROBOT)
    (tmp_path / "sub").mkdir()
    (tmp_path / "file").write_text("a file\n")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not gcal's\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): (p.is_dir(), p.stat().st_mtime_ns, p.stat().st_size)
            for p in sorted(d.rglob("*"))} | {".": sorted(os.listdir(d))}


def assert_refused(work, capsys, argv, *words):
    before = snapshot(work)
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("gcal: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    assert snapshot(work) == before, "something was written"


CALIBRATE = ["calibrate", "--data", "c.csv", "--out", "R.json", "--robot-out", "T.toml"]

# --- output locations ---------------------------------------------------------------------------------

OUTPUT_CASES = {
    "parent is a file": (["calibrate", "--data", "c.csv", "--out", "file/R.json"], ["file", "not a directory"]),
    "out is a directory": (["calibrate", "--data", "c.csv", "--out", "sub"], ["--out sub", "is a directory"]),
    "name too long": (["calibrate", "--data", "c.csv", "--out", "x" * 256], ["too long", "at most 255 bytes"]),
    "a missing parent of a long name": (["calibrate", "--data", "c.csv", "--out", "z" * 300 + "/R.json"], ["too long"]),
    "/proc": (["calibrate", "--data", "c.csv", "--out", "/proc/R.json"], ["/proc"]),
    "/dev/null": (["identify", "--method", "pose", "--json", "/dev/null"], ["/dev"]),
    "empty --out": (["calibrate", "--data", "c.csv", "--out", ""], ["--out", "empty"]),
    "empty --robot-out": (["calibrate", "--data", "c.csv", "--robot-out", " "], ["--robot-out", "empty"]),
    "empty --plots": (["calibrate", "--data", "c.csv", "--plots", ""], ["--plots", "empty"]),
    "the root directory": (["calibrate", "--data", "c.csv", "--plots", "/"], ["--plots"]),
    "plots is a file": (["calibrate", "--data", "c.csv", "--plots", "file"], ["--plots file", "not a directory"]),
    "plots holds other files": (["calibrate", "--data", "c.csv", "--plots", "other"],
                                ["--plots", "gcal did not write", "notes.txt"]),
    "plots is the working directory": (["calibrate", "--data", "c.csv", "--plots", "."], ["--plots"]),
    "report without plots": (["calibrate", "--data", "c.csv", "--report", "--out", "R.json"], ["--report", "--plots"]),
    "--out is --data": (["calibrate", "--data", "c.csv", "--out", "c.csv"], ["--out", "input --data"]),
    "--out is --data by another path": (["calibrate", "--data", "c.csv", "--out", "sub/../c.csv"], ["input --data"]),
    "--out is --robot": (["calibrate", "--data", "c.csv", "--robot", "r.toml", "--out", "r.toml"], ["input --robot"]),
    "--robot-out is --robot": (["calibrate", "--data", "c.csv", "--robot", "r.toml", "--robot-out", "./r.toml"],
                               ["--robot-out", "input --robot"]),
    "--out is --robot-out": (["calibrate", "--data", "c.csv", "--out", "X", "--robot-out", "X"], ["same path"]),
    "--plots holds --data": (["calibrate", "--data", "sub/c2.csv", "--plots", "sub"], ["holds the input --data"]),
    "--out inside --plots": (["calibrate", "--data", "c.csv", "--plots", "P", "--out", "P/R.json"], ["inside"]),
    "simulate --truth is --out": (["simulate", "--method", "pose", "--out", "s.csv", "--truth", "s.csv"],
                                  ["same path"]),
    "simulate --truth is --robot": (["simulate", "--method", "pose", "--robot", "r.toml", "--out", "s.csv",
                                     "--truth", "r.toml"], ["--truth", "input --robot"]),
    "simulate --out is --robot": (["simulate", "--method", "pose", "--robot", "r.toml", "--out", "r.toml"],
                                  ["--out", "input --robot"]),
    "simulate default truth is --robot": (["simulate", "--method", "pose", "--robot", "r.truth.toml",
                                           "--out", "r.csv"], ["--truth", "input --robot"]),
    "simulate --out is a directory": (["simulate", "--method", "pose", "--out", "sub"], ["is a directory"]),
    "identify --json is --order": (["identify", "--method", "pose", "--order", "o.txt", "--json", "o.txt"],
                                   ["input --order"]),
    "montecarlo --json in /sys": (["montecarlo", "--method", "pose", "--trials", "2", "--json", "/sys/x"], ["/sys"]),
    "paper --out is --robot": (["paper", "--robot", "r.toml", "--out", "r.toml"], ["input --robot"]),
    "paper --out empty": (["paper", "--out", ""], ["empty"]),
}


@pytest.mark.parametrize("case", list(OUTPUT_CASES))
def test_bad_output_location(work, capsys, case):
    argv, words = OUTPUT_CASES[case]
    if "sub/c2.csv" in argv:
        (work / "sub" / "c2.csv").write_text((work / "c.csv").read_text())
    if "o.txt" in argv:
        (work / "o.txt").write_text(" ".join(MethodSpec("pose").layout().priority_order()))
    if "r.truth.toml" in argv:
        (work / "r.truth.toml").write_text(GOOD_ROBOT)
    assert_refused(work, capsys, argv, *words)


def test_an_output_through_a_symlink_or_hard_link_to_an_input(work, capsys):
    os.symlink(work / "c.csv", work / "link.csv")
    assert_refused(work, capsys, ["calibrate", "--data", "c.csv", "--out", "link.csv"], "input --data")
    os.link(work / "c.csv", work / "hard.csv")
    assert_refused(work, capsys, ["calibrate", "--data", "c.csv", "--out", "hard.csv"], "input --data")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_a_read_only_directory(work, capsys):
    ro = work / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert_refused(work, capsys, ["calibrate", "--data", "c.csv", "--out", "ro/R.json"], "not writable")
    finally:
        ro.chmod(0o755)


# --- robot files --------------------------------------------------------------------------------------

def robot(**changes) -> str:
    lines = GOOD_ROBOT.splitlines()
    out = []
    for line in lines:
        key = line.split(" = ")[0]
        if key in changes:
            if changes[key] is not None:
                out.append(f"{key} = {changes[key]}")
        else:
            out.append(line)
    return "\n".join(out + [f"{k} = {v}" for k, v in changes.items() if v is not None and
                            not any(line.startswith(k + " = ") for line in lines)]) + "\n"


COLLINEAR_BASE = "[[0, 0, 0], [1, 0, 0], [0.9, 0.2, 0], [0.5, 0.9, 0], [0.3, 0.9, 0], [2, 0, 0]]"
COLLINEAR_PLATFORM = "[[0, 0, 0], [0.1, 0, 0], [0.3, 0.4, 0], [0.3, 0.5, 0], [-0.2, 0.5, 0], [-0.1, 0, 0]]"
ROBOT_CASES = {
    "string as number": (robot(offsets='[0.85, "0.85", 0.85, 0.85, 0.85, 0.85]'), ["'offsets'", "entry 2", "'0.85'"]),
    "bool as number": (robot(gamma="true"), ["'gamma'", "True"]),
    "inf": (robot(leg_length="[0.86, inf]"), ["'leg_length'", "non-finite", "entry 2"]),
    "nan": (robot(base=COLLINEAR_BASE.replace("[2, 0, 0]", "[nan, 0, 0]")), ["'base'", "row 6, column 1"]),
    "collinear base A1 A2 A6": (robot(base=COLLINEAR_BASE), ["'base'", "A1, A2 and A6", "collinear"]),
    "collinear platform B1 B2 B6": (robot(platform=COLLINEAR_PLATFORM), ["'platform'", "B1, B2 and B6"]),
    "coincident A1 A2": (robot(base=COLLINEAR_BASE.replace("[1, 0, 0]", "[0, 0, 0]")), ["A1, A2 and A6"]),
    "leg_length min >= max": (robot(leg_length="[1.2, 1.2]"), ["'leg_length'", "min < max"]),
    "leg_length min <= 0": (robot(leg_length="[0, 1.2]"), ["'leg_length'"]),
    "leg_length huge": (robot(leg_length="[0.86, 1e200]"), ["'leg_length'"]),
    "gamma 0": (robot(gamma="0.0"), ["'gamma'", "(0, π)"]),
    "gamma pi": (robot(gamma="3.141592653589793"), ["'gamma'"]),
    "gamma negative": (robot(gamma="-1.0"), ["'gamma'"]),
    "gamma string": (robot(gamma='"right"'), ["'gamma'", "number"]),
    "coordinate 1e200": (robot(base=COLLINEAR_BASE.replace("[2, 0, 0]", "[0, 1e200, 0]")),
                         ["'base'", "row 6, column 2"]),
    "TOML float overflow": (robot(offsets="[1e400, 0.85, 0.85, 0.85, 0.85, 0.85]"), ["'offsets'", "entry 1"]),
    "TOML integer beyond float": (robot(offsets=f"[{10**400}, 0.85, 0.85, 0.85, 0.85, 0.85]"), ["'offsets'"]),
    "duplicate key": (GOOD_ROBOT + "offsets = [0.85, 0.85, 0.85, 0.85, 0.85, 0.85]\n", ["not valid TOML"]),
    "unknown key": (robot(colour='"red"'), ["unknown key", "'colour'"]),
    "missing key": (robot(platform=None), ["missing key", "'platform'"]),
    "five base rows": (robot(base="[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0]]"), ["'base'", "6 rows"]),
    "two coordinates": (robot(platform="[[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 1.5], [0, 0.5]]"), ["'platform' row 1"]),
    "a table for an array": (robot(offsets="{a = 1}"), ["'offsets'"]),
    "name not a string": (robot(name="42"), ["'name'"]),
    "name too long": (robot(name='"' + "n" * 500 + '"'), ["'name'", "200"]),
    "empty file": ("", ["missing key"]),
    "binary garbage": (bytes(range(256)) * 4, ["not a UTF-8 text file"]),
    "non-UTF-8": ("name = \"caf\xe9\"\n".encode("latin-1") + GOOD_ROBOT.encode(), ["not a UTF-8 text file"]),
    "not TOML at all": ("q1,q2\n1,2\n", ["not valid TOML"]),
    "a BOM then garbage": (b"\xef\xbb\xbf[[[", ["not valid TOML"]),
}


@pytest.mark.parametrize("case", list(ROBOT_CASES))
def test_bad_robot_file(work, capsys, case):
    content, words = ROBOT_CASES[case]
    path = work / "bad.toml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    assert_refused(work, capsys, ["identify", "--method", "pose", "--robot", path, "--json", "J.json"],
                   "robot file", str(path), *words)


def test_robot_file_that_is_missing_or_a_directory(work, capsys):
    assert_refused(work, capsys, ["identify", "--method", "pose", "--robot", "absent.toml"], "no such file")
    assert_refused(work, capsys, ["identify", "--method", "pose", "--robot", "sub"], "is a directory")


def test_a_byte_order_mark_is_accepted(work, capsys):
    (work / "bom.toml").write_bytes(b"\xef\xbb\xbf" + GOOD_ROBOT.encode())
    (work / "bom.csv").write_bytes(b"\xef\xbb\xbf" + (work / "c.csv").read_bytes())
    assert robot_toml(load_robot(work / "bom.toml")) == robot_toml(load_robot(work / "r.toml")).replace('"r"', '"bom"')
    np.testing.assert_array_equal(read_campaign(work / "bom.csv").q, read_campaign(work / "c.csv").q)


# --- campaign files -----------------------------------------------------------------------------------

def edit_cell(text, row, column, value):
    lines = text.splitlines()
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n"


def add_column(text, name, value_of_row):
    lines = text.splitlines()
    return "\n".join([lines[0] + "," + name] + [l + "," + value_of_row(k) for k, l in enumerate(lines[1:])]) + "\n"


CAMPAIGN_CASES = {
    "cell over the csv field limit": (lambda t: edit_cell(t, 3, "config", "x" * 200_000), ["field larger"]),
    "lock_set integer overflow": (lambda t: add_column(add_column(t, "lock", lambda k: "U1" if k < 3 else ""),
                                                       "lock_set", lambda k: "99999999999999999999" if k < 3 else ""),
                                  ["row 1", "'lock_set'", "integer"]),
    "1e308 in a position": (lambda t: edit_cell(t, 4, "px", "1e308"), ["row 4", "'px'", "1e308"]),
    "1e200 in a reading": (lambda t: edit_cell(t, 5, "q2", "1e200"), ["row 5", "'q2'"]),
    "1e400 overflows": (lambda t: edit_cell(t, 5, "py", "1e400"), ["row 5", "'py'"]),
    "inclinometer angle beyond pi/2": (lambda t: add_column(add_column(t, "alpha1", lambda k: "2.0"), "alpha2",
                                                            lambda k: "0.1"), ["row 1", "'alpha1'", "±1.571"]),
    "encoder angle beyond pi/2": (lambda t: add_column(t, "theta2_1", lambda k: "-1.7"), ["'theta2_1'"]),
    "theta of leg 7": (lambda t: add_column(t, "theta1_7", lambda k: "0.1"), ["'theta1_7'", "names no measurement"]),
    "theta3 of leg 1": (lambda t: add_column(t, "theta3_1", lambda k: "0.1"), ["'theta3_1'"]),
    "alpha3": (lambda t: add_column(t, "alpha3", lambda k: "0.1"), ["'alpha3'"]),
    "q7": (lambda t: add_column(t, "q7", lambda k: "0.1"), ["'q7'"]),
    "upper-case PX": (lambda t: add_column(t, "PX", lambda k: "0.1"), ["'PX'", "lower case"]),
    "duplicate header": (lambda t: add_column(t, "px", lambda k: "0.1"), ["duplicate column", "'px'"]),
    "empty header name": (lambda t: add_column(t, "", lambda k: "0.1"), ["empty header"]),
    "empty file": (lambda t: "", ["empty file"]),
    "header only": (lambda t: t.splitlines()[0] + "\n", ["no configurations"]),
    "binary garbage": (lambda t: bytes(range(1, 256)) * 8, ["not a UTF-8 text file"]),
    "NUL bytes": (lambda t: t.replace("q1", "q1\0", 1), ["NUL"]),
    "non-UTF-8": (lambda t: t.replace("config", "c\xf6nfig", 1).encode("latin-1"), ["not a UTF-8 text file"]),
    "string where a number belongs": (lambda t: edit_cell(t, 2, "q4", "0.3m"), ["row 2", "'q4'", "'0.3m'"]),
    "underscore digits": (lambda t: edit_cell(t, 2, "q4", "1_0"), ["row 2", "'q4'"]),
    "inf": (lambda t: edit_cell(t, 3, "px", "inf"), ["row 3", "'px'", "finite"]),
    "nan": (lambda t: edit_cell(t, 3, "q1", "NaN"), ["row 3", "'q1'", "finite"]),
    "empty reading": (lambda t: edit_cell(t, 3, "q6", ""), ["row 3", "'q6'", "required"]),
    "missing column": (lambda t: t.replace("q5", "q5x", 1), ["missing column", "'q5'"]),
    "a short row": (lambda t: t.replace("\n", "\n1,2\n", 2).replace("\n1,2\n", "\n", 1), ["cells"]),
    "partial position": (lambda t: edit_cell(t, 2, "py", ""), ["row 2", "px, py, pz"]),
    "lock without lock_set": (lambda t: add_column(t, "lock", lambda k: "U1"), ["no column 'lock_set', which goes with 'lock'"]),
    "lock label naming no joint": (lambda t: add_column(add_column(t, "lock", lambda k: "U7"), "lock_set",
                                                        lambda k: "0"), ["U7", "names no joint"]),
    "lock set of one row": (lambda t: add_column(add_column(t, "lock", lambda k: "S2" if k == 0 else ""), "lock_set",
                                                 lambda k: "0" if k == 0 else ""), ["one row"]),
    "readings out of reach": (lambda t: edit_cell(t, 7, "q3", "2.5"), ["configuration 7", "leg 3", "reach"]),
    "leg readings only": (lambda t: "\n".join(",".join(c for c, h in zip(l.split(","), t.splitlines()[0].split(","))
                                                       if h not in ("px", "py", "pz"))
                                              for l in t.splitlines()) + "\n", ["leg readings only"]),
    "quoted garbage": (lambda t: t + '"unterminated,1,2\n', ["cells"]),
}


@pytest.mark.parametrize("case", list(CAMPAIGN_CASES))
def test_bad_campaign_file(work, capsys, case):
    edit, words = CAMPAIGN_CASES[case]
    content = edit((work / "c.csv").read_text())
    path = work / "bad.csv"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    argv = ["calibrate", "--data", path, "--frame", "base", "--out", "R.json", "--robot-out", "T.toml",
            "--plots", "P", "--report"]
    assert_refused(work, capsys, argv, *words)


def test_campaign_that_is_a_directory(work, capsys):
    assert_refused(work, capsys, ["calibrate", "--data", "sub"], "is a directory")


# --- options ------------------------------------------------------------------------------------------

OPTION_CASES = {
    "negative seed": (["identify", "--method", "pose", "--seed", "-1"], ["--seed", "non-negative"]),
    "seed not a number": (["calibrate", "--data", "c.csv", "--seed", "x"], ["--seed"]),
    "seed beyond 63 bits": (["simulate", "--method", "pose", "--out", "s.csv", "--seed", str(2**64)], ["--seed"]),
    "holdout 1": (["calibrate", "--data", "c.csv", "--holdout", "1"], ["--holdout"]),
    "holdout negative": (["calibrate", "--data", "c.csv", "--holdout", "-0.1"], ["--holdout"]),
    "holdout nan": (["calibrate", "--data", "c.csv", "--holdout", "nan"], ["--holdout"]),
    "holdout leaving too few": (CALIBRATE + ["--holdout", "0.99"], ["--holdout 0.99 leaves"]),
    "holdout holding out none": (CALIBRATE + ["--holdout", "0.001"], ["holds out none"]),
    "holdout leaving too few for the method": (CALIBRATE + ["--holdout", "0.8"], ["too few configurations"]),
    "noise underflow": (["calibrate", "--data", "c.csv", "--noise", "q=1e-320"], ["--noise", "q=1e-320"]),
    "noise absurdly large": (["calibrate", "--data", "c.csv", "--noise", "position=1e3"], ["--noise", "position"]),
    "noise zero": (["simulate", "--method", "pose", "--out", "s.csv", "--noise", "angle=0"], ["'angle'"]),
    "noise nan": (["simulate", "--method", "pose", "--out", "s.csv", "--noise", "q=nan"], ["'q'"]),
    "noise key twice": (["calibrate", "--data", "c.csv", "--noise", "q=1e-6,q=2e-6"], ["twice"]),
    "noise unknown key": (["calibrate", "--data", "c.csv", "--noise", "laser=1e-6"], ["'laser=1e-6'"]),
    "noise not key=value": (["calibrate", "--data", "c.csv", "--noise", "1e-6"], ["--noise"]),
    "configs huge": (["identify", "--method", "pose", "--configs", "1000000000"], ["--configs"]),
    "configs beyond memory": (["identify", "--method", "pose", "--configs", "999999"], ["--configs", "GB"]),
    "configs zero": (["simulate", "--method", "pose", "--configs", "0", "--out", "s.csv"], ["--configs"]),
    "configs negative": (["montecarlo", "--method", "pose", "--configs", "-5"], ["--configs"]),
    "configs 1 for lock sets": (["simulate", "--method", "locked", "--configs", "1", "--out", "s.csv"],
                                ["two configurations per lock set"]),
    "montecarlo configs 1": (["montecarlo", "--method", "position", "--configs", "1", "--trials", "2",
                              "--json", "M.json"], ["too few configurations"]),
    "montecarlo trials 1": (["montecarlo", "--method", "pose", "--trials", "1"], ["--trials"]),
    "montecarlo trials a billion": (["montecarlo", "--method", "pose", "--trials", "1000000000"], ["--trials"]),
    "reach margin negative": (["calibrate", "--data", "c.csv", "--reach-margin", "-0.01"], ["--reach-margin"]),
    "reach margin nan": (["calibrate", "--data", "c.csv", "--reach-margin", "nan"], ["--reach-margin"]),
    "length error nan": (["simulate", "--method", "pose", "--out", "s.csv", "--length-error", "nan"],
                         ["--length-error"]),
    "angle error 1 rad": (["simulate", "--method", "pose", "--out", "s.csv", "--angle-error", "1"], ["--angle-error"]),
    "robust kernel unknown": (["calibrate", "--data", "c.csv", "--robust", "tukey"], ["--robust"]),
    "method the campaign lacks": (["calibrate", "--data", "c.csv", "--method", "pose"], ["--method pose"]),
    "encoder offsets without encoders": (["calibrate", "--data", "c.csv", "--encoder-offsets"], ["--encoder-offsets"]),
    "encoder naming no joint": (["identify", "--method", "encoders", "--encoders", "9.9"], ["9.9"]),
    "encoder listed twice": (["identify", "--method", "encoders", "--encoders", "1.1,1.1"], ["twice"]),
    "unknown command": (["fly"], ["fly"]),
    "unknown option": (["identify", "--method", "pose", "--colour", "red"], ["--colour"]),
    "order file empty": (["identify", "--method", "pose", "--order", "empty.txt"], ["--order", "no parameter names"]),
    "order file with a name twice": (["identify", "--method", "pose", "--order", "twice.txt"], ["more than once"]),
    "order file with an unknown name": (["identify", "--method", "pose", "--order", "unknown.txt"], ["'xA7'"]),
    "order file missing names": (["identify", "--method", "pose", "--order", "short.txt"], ["missing"]),
    "order file missing": (["identify", "--method", "pose", "--order", "absent.txt"], ["--order"]),
}


@pytest.mark.parametrize("case", list(OPTION_CASES))
def test_bad_option(work, capsys, case):
    names = list(MethodSpec("pose").layout().priority_order())
    (work / "empty.txt").write_text("# nothing here\n\n")
    (work / "twice.txt").write_text(" ".join(names + names[:1]))
    (work / "unknown.txt").write_text(" ".join(names + ["xA7"]))
    (work / "short.txt").write_text(" ".join(names[:-2]))
    argv, words = OPTION_CASES[case]
    assert_refused(work, capsys, argv, *words)


# --- the reach check ----------------------------------------------------------------------------------

def test_a_robot_2_cm_off_nominal_is_calibrated_and_a_small_margin_refuses_it(tmp_path, capsys):
    true = TABLE_1.__class__(**{**TABLE_1.__dict__, "offsets": TABLE_1.offsets + [0.02, 0, 0, -0.02, 0, 0]})
    spec = MethodSpec("pose")
    campaign, _, _ = simulate_campaign(true, spec, 200, np.random.default_rng(4), noise=Noise())
    legs = campaign.q + TABLE_1.offsets
    lo, hi = TABLE_1.leg_length
    assert np.maximum(lo - legs, legs - hi).max() > 0.01      # the old fixed 10 mm margin refused this campaign
    write_campaign(campaign, tmp_path / "off.csv")
    code = main(["calibrate", "--data", str(tmp_path / "off.csv"), "--out", str(tmp_path / "R.json")])
    out, err = capsys.readouterr()
    assert code == 0, err
    estimate = json.loads((tmp_path / "R.json").read_text())["parameters"]
    assert abs(estimate["qoff1"]["estimate"] - true.offsets[0]) < 1e-4
    code = main(["calibrate", "--data", str(tmp_path / "off.csv"), "--reach-margin", "0.005"])
    err = capsys.readouterr().err
    assert code == 2 and "leg " in err and "mm" in err and "--reach-margin" in err and len(err.splitlines()) == 1


# --- process faults -----------------------------------------------------------------------------------

GCAL = [sys.executable, "-m", "gcal"]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


def test_a_closed_stdout_loses_no_result_file(work):
    """``gcal calibrate … | head -1``: files are written before the table; no traceback, no 'Exception ignored'."""
    argv = GCAL + CALIBRATE + ["--plots", "P", "--report"]
    proc = subprocess.run(" ".join(argv) + " | head -c 1 > /dev/null; exit ${PIPESTATUS[0]}", shell=True,
                          executable="/bin/bash", cwd=work, env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert json.loads((work / "R.json").read_text())["method"] == "position"
    assert load_robot(work / "T.toml").name.endswith("calibrated")
    assert (work / "P" / "report.html").exists()


def _loaded(pid: int, library: str) -> bool:
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.parametrize("moment, library, delay", [
    ("while GTSAM loads (start-up)", "gtsam", 0.0),
    ("while matplotlib loads (checking the inputs)", "matplotlib", 0.0),
    ("during the calibration", "matplotlib", 0.3),
])
def test_ctrl_c_is_one_line_and_status_130(work, moment, library, delay):
    """SIGINT during start-up imports or the work: one line, status 130, nothing written.

    (Ctrl-C in the tenth of a second while Python itself starts, before gcal's first line, gets Python's
    own message; docs/bad-input.md says so.)
    """
    before = snapshot(work)
    proc = subprocess.Popen(GCAL + CALIBRATE + ["--plots", "P"], cwd=work, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not _loaded(proc.pid, library) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal")
    assert proc.returncode == 130, err
    assert err.strip() == "gcal: interrupted"
    assert snapshot(work) == before


@pytest.mark.parametrize("numerics, words", [
    (lambda: np.float64(1e308) * np.float64(10.0), "overflow"),
    (lambda: np.float64(0.0) / np.float64(0.0), "invalid"),
    (lambda: np.mean(np.array([])), "empty"),
])
def test_numpy_warnings_never_reach_stderr(capsys, monkeypatch, numerics, words):
    """Numerics that go non-finite end in one line (status 3), not RuntimeWarnings beside it."""
    import gcal.cli as cli
    monkeypatch.setattr(cli, "cmd_identify", lambda args: int(numerics()))
    code = main(["identify", "--method", "pose"])
    err = capsys.readouterr().err
    assert code == 3 and err.startswith("gcal: error: ") and len(err.splitlines()) == 1
    assert "RuntimeWarning" not in err and words in err
