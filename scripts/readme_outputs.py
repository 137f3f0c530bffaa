"""Regenerate the outputs that README.md shows, from the commands it shows.

Each output block of README.md follows a line ``<!-- readme-output: NAME -->``.
This script runs the walk-through's commands (the ``<!-- readme-test: gcal … -->``
lines, in order, in-process, with ``OUT`` a temporary directory), keeps from
each command's output the lines the README shows (:data:`BLOCKS`), and writes
them into the blocks. The Python API program (the block after
``<!-- readme-test: python -->``) runs in a fresh interpreter. Run from anywhere:

    OPENBLAS_NUM_THREADS=1 python scripts/readme_outputs.py            # rewrite README.md
    OPENBLAS_NUM_THREADS=1 python scripts/readme_outputs.py --check    # exit 1, with a diff, if it is stale
    OPENBLAS_NUM_THREADS=1 python scripts/readme_outputs.py --montecarlo   # also the Monte-Carlo blocks

A shown line holds only numbers that do not depend on the build: the
stopping reason, the gradient at convergence and the times are cut (they
sit on rounding), the rank gap is printed to stable digits by ``gcal`` itself.
The Monte-Carlo blocks take minutes, so only ``--montecarlo`` reruns them;
their blocks say the command and the date they were measured.
"""
import argparse
import contextlib
import datetime
import difflib
import io
import os
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
ELLIPSIS = "…"


def _prefixes(*starts):
    return lambda line: line.startswith(starts)


def _status_word(line: str) -> str:
    """``status       converged: <reason> after 4 iterations (0.15 s)`` → ``status       converged: …``.

    Which stopping test fires first, the last gradient and the time depend on
    rounding and on the machine; whether it converged does not.
    """
    return re.sub(r"^(status\s+[a-z-]+):.*$", rf"\1: {ELLIPSIS}", line)


def _no_time(line: str) -> str:
    """A duration ``(1.69 s)`` shown as ``(… s)``."""
    return re.sub(r"\(\d+(\.\d+)? s\)", f"({ELLIPSIS} s)", line)


# name: (the command whose output it shows, the lines kept besides the empty ones, the edit of each kept
# line). Lines left out between two kept ones are shown as one "…" line.
BLOCKS = {
    "paper": ("gcal paper", lambda line: not line.startswith("wrote "), None),
    "calibrate": ("gcal calibrate --data OUT/campaign.csv",
                  lambda line: line.startswith(("method", "robot", "status", "fit", "linear", "rank", "parameter",
                                                "xA1 ", "yA1 ", "residual", "held-out", "  position")),
                  _status_word),
    "identify-frame": ("gcal identify --method position --frame estimate", _prefixes("rank  ", "non-identifiable"),
                       None),
    "tracker": ("gcal calibrate --data OUT/tracker.csv",
                lambda line: line.startswith(("rank", "instrument", "             ", "held-out", "  position")),
                None),
    "plan": ("gcal plan --method position", _prefixes("criterion", "              value", "plan", "largest",
                                                       "equivalent"), _no_time),
}

MONTECARLO = {   # name: the command, run from the root
    "montecarlo-position": "gcal montecarlo --method position --trials 200",
    "montecarlo-all": "python scripts/montecarlo_all_methods.py",
}


def commands(text: str) -> list[str]:
    """The walk-through's commands, in README order."""
    return re.findall(r"<!-- readme-test: (gcal .*?) -->", text)


def abridge(lines, keep, edit=None) -> list[str]:
    """The empty lines and those ``keep`` accepts (each through ``edit``), a run of left-out lines between two of
    them as one "…" (placed before an empty line that opened the run); empty lines at either end are dropped."""
    out, skipped = [], False
    for line in lines:
        if line == "":
            if not skipped:
                out.append(line)
        elif keep(line):
            if skipped and out:
                blank = out[-1] == ""
                out[-1:] = [ELLIPSIS, ""] if blank else [out[-1], ELLIPSIS]
            out.append(edit(line) if edit else line)
            skipped = False
        else:
            skipped = True
    while out and out[-1] == "":
        out.pop()
    while out and out[0] == "":
        out.pop(0)
    return out


def run_commands(text: str, out_dir: Path) -> dict[str, tuple[int, str, str]]:
    """``{command: (exit status, stdout, stderr)}`` of every walk-through command, run in order from the root."""
    from gcal.cli import main
    results = {}
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        for command in commands(text):
            stdout, stderr = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                code = main(shlex.split(command.replace("OUT", str(out_dir)))[1:])
            shown = str(out_dir) + os.sep
            results[command] = (code, stdout.getvalue().replace(shown, ""), stderr.getvalue())
    finally:
        os.chdir(cwd)
    return results


def python_output(text: str) -> str:
    """What the README's Python API program prints, run in a fresh interpreter from the root."""
    found = re.search(r"<!-- readme-test: python -->\n```python\n(.*?)```\n", text, re.S)
    if not found:
        raise SystemExit("README.md has no block marked readme-test: python")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-c", found.group(1)], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    if run.returncode != 0:
        raise SystemExit(f"the README's Python program failed:\n{run.stderr}")
    return run.stdout


def quick_blocks(text: str, results: dict) -> dict[str, str]:
    """``{block name: its text}`` of every block but the Monte-Carlo ones, from the commands' ``results``."""
    blocks = {}
    for name, (start, keep, edit) in BLOCKS.items():
        command = next((c for c in results if c.startswith(start)), None)
        if command is None:
            raise SystemExit(f"README.md block {name!r}: no walk-through command starts with {start!r}")
        code, stdout, stderr = results[command]
        if code != 0:
            raise SystemExit(f"{command} exited {code}: {stderr.strip()}")
        blocks[name] = "\n".join(abridge(stdout.splitlines(), keep, edit)) + "\n"
    blocks["python"] = python_output(text)
    return blocks


def montecarlo_blocks() -> dict[str, str]:
    """The Monte-Carlo blocks, each headed by its command and today's date (minutes of computing).

    The per-parameter rows of ``gcal montecarlo`` are abridged to the first two and the last.
    """
    blocks = {}
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for name, command in MONTECARLO.items():
        argv = shlex.split(command)
        argv = [sys.executable, *argv[1:]] if argv[0] == "python" else argv
        run = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
        if run.returncode != 0:
            raise SystemExit(f"{command} exited {run.returncode}: {run.stderr.strip()}")
        lines = run.stdout.splitlines()
        if argv[0] == "gcal":
            end = next(k for k, line in enumerate(lines) if line.startswith("ratio RMS"))
            lines = lines[:4] + [ELLIPSIS] + lines[end - 1:]
        date = datetime.date.today().isoformat()
        blocks[name] = f"$ OPENBLAS_NUM_THREADS=1 {command}      # measured {date}\n" + "\n".join(lines) + "\n"
    return blocks


def replace_blocks(text: str, blocks: dict[str, str]) -> str:
    """``text`` with the fenced block after each ``<!-- readme-output: NAME -->`` set to ``blocks[NAME]``."""
    for name, body in blocks.items():
        pattern = re.compile(rf"(<!-- readme-output: {re.escape(name)} -->\n```[a-z]*\n)(.*?)(```\n)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"README.md has no block marked readme-output: {name}")
        text = pattern.sub(lambda m: m.group(1) + body + m.group(3), text, count=1)
    return text


def shown_blocks(text: str) -> dict[str, str]:
    """``{name: text}`` of every ``readme-output`` block README.md shows now."""
    return dict(re.findall(r"<!-- readme-output: (\S+) -->\n```[a-z]*\n(.*?)```\n", text, re.S))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 with a diff if README.md is stale")
    parser.add_argument("--montecarlo", action="store_true", help="also rerun the Monte-Carlo blocks (minutes)")
    args = parser.parse_args(argv)
    text = README.read_text()
    with tempfile.TemporaryDirectory() as out_dir:
        blocks = quick_blocks(text, run_commands(text, Path(out_dir)))
    if args.montecarlo:
        blocks |= montecarlo_blocks()
    new = replace_blocks(text, blocks)
    if args.check:
        if new != text:
            sys.stdout.writelines(difflib.unified_diff(text.splitlines(True), new.splitlines(True), "README.md",
                                                       "regenerated"))
            return 1
        return 0
    README.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
