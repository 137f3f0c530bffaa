"""Each command loads only the libraries it uses: checked on ``sys.modules`` in a fresh interpreter.

matplotlib (about a second to import) is for the commands and options that draw;
scipy for the commands that compute a χ² quantile (gcal.estimation.chi2 computes the p-values itself);
pyarrow (the CSV reader and writer) for the commands that read or write a campaign, plan
or candidate file.
"""
import json
import os
import subprocess
import sys

import pytest

from tests.conftest import ROOT

HEAVY = ("matplotlib", "scipy", "pyarrow")
CAMPAIGN = str(ROOT / "examples" / "tracker_campaign.csv")

# What runs in the child: one command through gcal.cli.main, then the heavy modules it loaded, as JSON.
CHILD = """
import contextlib, io, json, sys
from gcal.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    try:
        code = main(sys.argv[1:])
    except SystemExit as exc:        # --help and --version leave through argparse
        code = exc.code
print(json.dumps({"code": code, "loaded": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


def loaded_by(tmp_path, *argv):
    """``(exit status, heavy modules in sys.modules)`` after ``gcal ARGV`` in a fresh Python process."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", CHILD, *map(str, argv)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    return result["code"], set(result["loaded"])


@pytest.mark.parametrize("argv, code, expected", [
    (["--help"], 0, set()),
    (["--version"], 0, set()),
    (["calibrate", "--help"], 0, set()),
    (["identify", "--method", "position"], 0, set()),
    (["identify", "--method", "encoders", "--configs", "300"], 0, set()),
    (["simulate", "--method", "position", "--configs", "50", "--out", "s.csv"], 0, {"pyarrow"}),
    (["calibrate", "--data", CAMPAIGN, "--out", "r.json"], 0, {"pyarrow"}),
    (["calibrate", "--data", CAMPAIGN, "--out", "r.json", "--plots", "figures"], 0, {"pyarrow", "matplotlib"}),
    (["montecarlo", "--method", "position", "--trials", "3", "--configs", "100"], 0, {"scipy"}),
    (["plan", "--method", "position", "--configs", "20", "--pool", "200", "--out", "plan.csv"], 0, {"pyarrow"}),
    (["export", ROOT / "robots" / "second_hexapod.toml", "--out", "robot.json", "--format", "json"], 0, set()),
])
def test_a_command_loads_only_what_it_uses(tmp_path, argv, code, expected):
    assert loaded_by(tmp_path, *argv) == (code, expected)


def test_simulating_from_a_plan_reads_it_without_drawing(tmp_path):
    assert loaded_by(tmp_path, "plan", "--method", "position", "--configs", "20", "--pool", "200",
                     "--out", "plan.csv")[0] == 0
    code, loaded = loaded_by(tmp_path, "simulate", "--method", "position", "--plan", "plan.csv", "--out", "s.csv")
    assert (code, loaded) == (0, {"pyarrow"})


# What `gcal calibrate` never calls: the other commands' modules, the tracker readers, the planner, the
# version's metadata (read for --version and the exports), and tqdm when stderr is no terminal.
NOT_FOR_CALIBRATE = ("gcal.cli.design", "gcal.cli.simulation", "gcal.cli.klipper_model",
                     "gcal.io.tracker_exports", "gcal.io.tracker_import", "gcal.io.tracker_pairing",
                     "gcal.planning.plan", "gcal.planning.scheduler", "gcal.planning.parallel",
                     "gcal.planning.candidates", "gcal.planning.search", "gcal.simulation.workspace",
                     "importlib.metadata", "tqdm")

MODULES_CHILD = CHILD.replace("%r" % (HEAVY,), "%r" % (NOT_FOR_CALIBRATE,))


def test_calibrate_loads_no_other_commands_modules(tmp_path):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", MODULES_CHILD, "calibrate", "--data", CAMPAIGN, "--out", "r.json"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert (result["code"], result["loaded"]) == (0, [])


def test_the_modules_left_out_are_real_modules(tmp_path):
    """A misspelt name in the list above would pass the check vacuously: each must import."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    code = "import importlib, sys; [importlib.import_module(m) for m in %r]; print('ok')" % (NOT_FOR_CALIBRATE,)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    assert out.stdout.strip() == "ok"
