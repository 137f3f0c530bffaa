"""The scenarios run end to end (as a user runs them), so that they cannot rot."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gcal.analysis.paper import PAPER_ROWS

ROOT = Path(__file__).parent.parent
SCENARIOS = ROOT / "scenarios"
SECOND_HEXAPOD = ROOT / "robots" / "second_hexapod.toml"


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCENARIOS / script), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def test_every_paper_section_has_a_scenario():
    stems = {p.stem for p in SCENARIOS.glob("s4_*.py")}
    assert len(stems) == len(PAPER_ROWS)


@pytest.mark.slow      # the whole paper table, twice: some 15 s each on a busy machine
@pytest.mark.parametrize("robot", [(), ("--robot", str(SECOND_HEXAPOD))], ids=["table-1", "second-hexapod"])
def test_paper_table_prints_every_row_beside_the_paper_and_saves_one_figure(tmp_path, robot):
    done = run("paper_table.py", "--out", str(tmp_path), *robot)
    assert done.returncode == 0, done.stderr
    for row in PAPER_ROWS:
        # §, method, configs, eqs, rank, paper's rank, ...
        line = re.search(rf"^{re.escape(row.section)}\s+{re.escape(row.spec.describe())}\s+\d+\s+\d+\s+(\d+)\s+(\d+)",
                         done.stdout, re.MULTILINE)
        assert line, f"no table line for §{row.section} {row.spec.describe()}"
        assert line.groups() == (str(row.rank), str(row.rank))
    assert "DIFFERS" not in done.stdout
    assert [p.suffix for p in tmp_path.iterdir()] == [".png"]


def test_a_section_scenario_prints_identifiability_and_calibration_and_saves_its_plot(tmp_path):
    done = run("s4_2_position.py", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert re.search(r"^rank\s+39\s+\(paper 39\)$", out, re.MULTILINE)
    assert re.search(r"^non-identifiable\s+yB2 zB2 zB6$", out, re.MULTILINE)
    assert re.search(r"^condition number\s+\d+\s+\(paper about 2000\)$", out, re.MULTILINE)
    assert re.search(r"^rank gap\s+\d+\.\d decades", out, re.MULTILINE)
    assert re.search(r"^\s+xB3 [+-] [\d.]+·yB2", out, re.MULTILINE)                      # a grouping relation
    assert re.search(r"^qoff1\s+[\d.]+\s+[\d.]+\s", out, re.MULTILINE)                   # recovered vs true
    assert (tmp_path / "s4_2_position.png").stat().st_size > 0


def test_a_bad_robot_file_is_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "no base"\n')
    done = run("s4_1_pose.py", "--robot", str(bad), "--out", str(tmp_path))
    assert done.returncode == 2
    assert done.stdout == "" and len(done.stderr.strip().splitlines()) == 1 and "missing key" in done.stderr
