"""The README's walk-through commands run, and the outputs it shows are what they print.

Each ``<!-- readme-test: gcal … -->`` line of README.md is run in-process with
``OUT`` replaced by a temporary directory, from the repository root (the
example campaign is given by its path there), once for the module. Each block
after ``<!-- readme-output: NAME -->`` is regenerated from those outputs by
``scripts/readme_outputs.py`` (the Python program after
``<!-- readme-test: python -->`` in a fresh interpreter) and must equal what
README.md shows; the Monte-Carlo blocks, minutes long, must say their command
and the date they were measured.
"""
import importlib.util
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TEXT = (ROOT / "README.md").read_text()
_spec = importlib.util.spec_from_file_location("readme_outputs", ROOT / "scripts" / "readme_outputs.py")
readme_outputs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(readme_outputs)
COMMANDS = readme_outputs.commands(TEXT)


def test_the_readme_has_a_walk_through():
    assert len(COMMANDS) >= 4
    assert any(c.startswith("gcal paper") for c in COMMANDS)


def test_the_console_blocks_show_the_tested_commands():
    shown = [line[2:].strip() for line in TEXT.splitlines() if line.startswith("$ gcal ")]
    assert [c.replace("OUT/", "") for c in COMMANDS] == shown


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


@pytest.fixture(scope="module")
def results(out_dir):
    return readme_outputs.run_commands(TEXT, out_dir)


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command_runs(command, results, out_dir):
    code, _, err = results[command]
    assert code == 0, err
    for arg in shlex.split(command)[1:]:
        if arg.startswith("OUT/"):
            assert (out_dir / arg[4:]).exists(), arg


def test_every_shown_output_is_what_the_code_prints(results):
    shown = readme_outputs.shown_blocks(TEXT)
    regenerated = readme_outputs.quick_blocks(TEXT, results)
    assert set(regenerated) | set(readme_outputs.MONTECARLO) == set(shown)
    for name, text in regenerated.items():
        assert shown[name] == text, f"README block {name!r} is stale: run python scripts/readme_outputs.py"


def test_the_measured_monte_carlo_blocks_say_their_command_and_date():
    shown = readme_outputs.shown_blocks(TEXT)
    for name, command in readme_outputs.MONTECARLO.items():
        first = shown[name].splitlines()[0]
        assert re.fullmatch(rf"\$ OPENBLAS_NUM_THREADS=1 {re.escape(command)} +# measured \d{{4}}-\d\d-\d\d", first), first


def test_abridging_marks_each_run_of_left_out_lines_once():
    lines = ["a1", "b", "c", "a2", "d", "a3", "e"]
    assert readme_outputs.abridge(lines, lambda s: s.startswith("a")) == ["a1", "…", "a2", "…", "a3"]
    assert readme_outputs.abridge(["x", "a"], lambda s: s == "a", str.upper) == ["A"]
    assert readme_outputs.abridge(["a1", "", "b", "a2", "c", "", "a3", ""], lambda s: s[0] == "a") == [
        "a1", "…", "", "a2", "…", "a3"]
