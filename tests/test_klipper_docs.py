"""docs/klipper.md: every ``$ gcal …`` and ``$ python …`` command there prints what the page shows."""
import re
import shlex
import subprocess
import sys

from tests.conftest import ROOT

PAGE = ROOT / "docs" / "klipper.md"


def _sessions():
    """(command, expected output lines) for every ``$`` line of the page's code blocks, in order."""
    blocks = re.findall(r"```\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.S)
    out = []
    for block in blocks:
        for chunk in re.split(r"^\$ ", block, flags=re.M)[1:]:
            lines = chunk.rstrip("\n").split("\n")
            out.append((lines[0], lines[1:]))
    return out


def _replace_first(path_in, path_out, old, new):
    text = path_in.read_text()
    assert old in text
    path_out.write_text(text.replace(old, new, 1))


def test_the_pages_commands_print_what_it_shows(tmp_path):
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    sessions = _sessions()
    assert len(sessions) >= 5
    for command, expected in sessions:
        words = shlex.split(command.split(">")[0])
        if words[0] == "sed":          # the page's edit of one rod length, done here without GNU sed
            _replace_first(tmp_path / "printer.toml", tmp_path / "tilted.toml", "length = 0.333000032",
                           "length = 0.333300032")
            continue
        argv = [sys.executable, "-m", "gcal", *words[1:]] if words[0] == "gcal" else [sys.executable, *words[1:]]
        run = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                             env={"OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
        assert run.returncode == 0, (command, run.stderr)
        assert run.stdout.rstrip("\n").split("\n") == expected, command
