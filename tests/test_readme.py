"""The README's walk-through commands run, so the walk-through cannot drift from the code.

Each ``<!-- readme-test: gcal … -->`` line of README.md is run in-process with
``OUT`` replaced by a temporary directory, from the repository root (the
example campaign is given by its path there). The ``python`` block after
``<!-- readme-test: python -->`` runs in a fresh interpreter and must print
the block after ``<!-- readme-test: python output -->``.
"""
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from gcal.cli import main

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = re.findall(r"<!-- readme-test: (gcal .*?) -->", (ROOT / "README.md").read_text())


def test_the_readme_has_a_walk_through():
    assert len(COMMANDS) >= 4
    assert any(c.startswith("gcal paper") for c in COMMANDS)


def test_the_console_blocks_show_the_tested_commands():
    text = (ROOT / "README.md").read_text()
    shown = [line[2:].strip() for line in text.splitlines() if line.startswith("$ gcal ")]
    assert [c.replace("OUT/", "") for c in COMMANDS] == shown


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command_runs(command, out_dir, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    argv = shlex.split(command.replace("OUT", str(out_dir)))[1:]
    assert main(argv) == 0, capsys.readouterr().err
    for arg in argv:
        if arg.startswith(str(out_dir)):
            assert Path(arg).exists(), arg


def _fenced_after(marker: str, text: str) -> str:
    """The fenced block that follows ``<!-- readme-test: MARKER -->`` in the README."""
    found = re.search(rf"<!-- readme-test: {marker} -->\n```[a-z]*\n(.*?)```\n", text, re.S)
    assert found, f"README.md has no block marked readme-test: {marker}"
    return found.group(1)


def test_the_python_api_section_prints_what_it_shows():
    text = (ROOT / "README.md").read_text()
    code, shown = _fenced_after("python", text), _fenced_after("python output", text)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == shown.splitlines()
