"""Names and free text cannot inject a line into a controller file, or a tag into a report.

Text with a control character (newline, carriage return, NUL, tab, escape,
the Unicode line separator) is refused where it is read: exit status 2 and
one line naming the key, or the file, row and column. Printable but hostile
text (tags, quotes, a ``[section]``, TeX) is accepted and written so that it
stays text: in a HAL comment on its one line, as a JSON string, as a TOML
string that reads back the same, HTML-escaped in the report, quoted in CSV.
"""
import csv
import io
import json
import re

import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.io.campaign import Campaign, campaign_csv, read_campaign
from gcal.cli import main
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml
from gcal.text import one_line

REFUSED = {"newline": "lab hexapod\nsetp genhexkins.tool-offset 50\n#", "carriage return": "lab\rsetp x 1",
           "NUL": "lab\0hexapod", "tab": "lab\thexapod", "escape": "lab\x1b[2Jhexapod",
           "line separator": "lab\u2028setp x 1", "DEL": "lab\x7f", "next line": "lab\x85setp x 1"}
PRINTABLE = {"script": "</script><script>alert(1)</script>", "img": '<img src=x onerror="alert(1)">',
             "quotes": "the \"lab's\" hexapod", "section": "[JOINT_0]\nHOME = 5".replace("\n", " "),
             "TeX": r"$\frac{1}{$ cost", "comment": "# setp genhexkins.screw-lead 1", "backslash": "C:\\robots\\"}


def _robot_toml(name: str) -> str:
    return robot_toml(TABLE_1).replace('name = "paper-table-1"', f"name = {json.dumps(name)}", 1)


@pytest.mark.parametrize("case", REFUSED)
def test_a_robot_name_with_a_control_character_is_refused_naming_the_key(tmp_path, capsys, case):
    robot = tmp_path / "r.toml"
    robot.write_text(_robot_toml(REFUSED[case]))       # JSON escapes are TOML escapes: the file is valid TOML
    for fmt in ("linuxcnc", "json"):
        code = main(["export", str(robot), "--format", fmt, "--out", str(tmp_path / "h.out")])
        err = capsys.readouterr().err
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "'name'" in err and "U+" in err and str(robot) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.toml"]


def _hal_lines_are_setp_or_comments(text: str) -> list[str]:
    live = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    assert all(re.fullmatch(r"setp genhexkins\.[a-z.0-9-]+ -?[0-9.e+-]+", line) for line in live), live
    return live


@pytest.mark.parametrize("case", PRINTABLE)
def test_a_printable_hostile_name_stays_text_in_every_export_format(tmp_path, capsys, case):
    name = PRINTABLE[case]
    robot = tmp_path / "r.toml"
    robot.write_text(_robot_toml(name))
    assert load_robot(robot).name == name
    assert main(["export", str(robot), "--format", "linuxcnc", "--out", str(tmp_path / "h.hal")]) == 0
    assert main(["export", str(robot), "--format", "json",
                 "--out", str(tmp_path / "h.json")]) == 0
    hal = (tmp_path / "h.hal").read_text()
    (tmp_path / "plain.toml").write_text(robot_toml(TABLE_1))
    assert main(["export", str(tmp_path / "plain.toml"), "--format", "linuxcnc", "--out", str(tmp_path / "p.hal")]) == 0
    assert _hal_lines_are_setp_or_comments(hal) == _hal_lines_are_setp_or_comments((tmp_path / "p.hal").read_text())
    assert len(hal.splitlines()) == len((tmp_path / "p.hal").read_text().splitlines())
    assert name in hal.splitlines()[0]                                  # on the comment line, as written
    assert json.loads((tmp_path / "h.json").read_text())["robot"] == name
    capsys.readouterr()


def test_a_hal_comment_keeps_a_name_or_file_name_set_from_python_on_one_line(tmp_path):
    from gcal.io.controllers import linuxcnc_hal
    robot = TABLE_1.with_vector(TABLE_1.layout(), geometry_vector(TABLE_1, TABLE_1.layout()), name=REFUSED["newline"])
    hal = linuxcnc_hal(robot, source={"file": "r\nsetp genhexkins.spindle-offset 9\n.toml", "sha256": "0" * 64})
    _hal_lines_are_setp_or_comments(hal)
    assert "lab hexapod\\nsetp genhexkins.tool-offset 50\\n#" in hal.splitlines()[0]
    assert one_line("a\u2028b\0") == "a\\u2028b\\x00"


def test_a_hostile_name_round_trips_through_toml_and_is_escaped_in_the_html_report(tmp_path, capsys):
    name = PRINTABLE["script"] + " " + PRINTABLE["img"] + " " + PRINTABLE["TeX"]
    robot = tmp_path / "r.toml"
    robot.write_text(_robot_toml(name))
    assert main(["simulate", "--method", "position", "--configs", "40", "--seed", "3", "--robot", str(robot),
                 "--out", str(tmp_path / "c.csv")]) == 0
    code = main(["calibrate", "--data", str(tmp_path / "c.csv"), "--robot", str(robot), "--plots", str(tmp_path / "p"),
                 "--report", "--robot-out", str(tmp_path / "out.toml")])
    assert code == 0, capsys.readouterr().err
    assert load_robot(tmp_path / "out.toml").name.startswith(name)      # TOML: the same text back
    page = (tmp_path / "p" / "report.html").read_text()
    assert "<script" not in page and "onerror=" not in page.replace("onerror=&quot;", "")
    assert "&lt;/script&gt;&lt;script&gt;alert(1)&lt;/script&gt;" in page and "&lt;img src=x onerror=" in page
    assert page.count("<img ") == page.count('src="data:image/png;base64,')     # every <img> is one of our figures
    capsys.readouterr()


def test_a_campaign_or_plan_cell_with_a_line_break_is_refused_naming_row_and_column(tmp_path, capsys):
    assert main(["plan", "--method", "position", "--configs", "20", "--pool", "300", "--out",
                 str(tmp_path / "plan.csv")]) == 0
    assert main(["simulate", "--method", "position", "--configs", "40", "--out", str(tmp_path / "c.csv")]) == 0
    capsys.readouterr()
    for source, argv in (("c.csv", ["calibrate", "--data"]),
                         ("plan.csv", ["simulate", "--method", "position", "--out", str(tmp_path / "s.csv"), "--plan"])):
        rows = list(csv.reader(io.StringIO((tmp_path / source).read_text())))
        rows[0].append("operator")
        rows[1].append("Ann\nsetp genhexkins.tool-offset 50")
        rows[2:] = [r + ["Bob"] for r in rows[2:]]
        bad = tmp_path / f"bad-{source}"
        with open(bad, "w", newline="") as f:
            csv.writer(f, lineterminator="\n").writerows(rows)
        code = main(argv + [str(bad)])
        err = capsys.readouterr().err
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "row 1, column 'operator'" in err and "line feed" in err and str(bad) in err
    assert not (tmp_path / "s.csv").exists()


def test_free_text_columns_are_quoted_in_a_written_campaign_and_read_back_the_same(tmp_path):
    texts = ['a, b', 'say "hi"', "=cmd|'/C calc'!A0", PRINTABLE["script"]]
    q = np.full((4, 6), 0.1)
    campaign = Campaign(q=q, extra={"note": texts})
    (tmp_path / "c.csv").write_text(campaign_csv(campaign))
    assert read_campaign(tmp_path / "c.csv").extra["note"] == texts
