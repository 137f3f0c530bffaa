"""Property-based fuzzing of the robot reader, the campaign reader and the option parser.

Whatever the bytes or the argument list, the result is a valid object or a
:class:`GcalInputError`: never another exception. Hypothesis runs
derandomized (a fixed sequence of examples, no example database), with a
bounded number of examples per property.
"""
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcal.io.campaign import Campaign, campaign_csv, read_campaign
from gcal.cli import parse_args
from gcal.errors import GcalInputError
from gcal.factors.inclinometers import gamma_of
from gcal.io.methods import MethodSpec
from gcal.model.robot import TABLE_1, Robot
from gcal.io.robot_file import load_robot, robot_toml
from gcal.simulation.simulator import simulate_campaign

FUZZ = settings(derandomize=True, database=None, deadline=None, max_examples=250,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

TOKENS = ["0", "-1", "1e200", "1e308", "1e400", "-1e400", "nan", "inf", "-inf", "NaN", "1_0", "0x10", "true", "false",
          '"x"', "''", "[", "]", "[[", "]]", ",", ", ,", "=", "\n", "\r\n", "#", "\ufeff", "\x00", "\xe9", "{}",
          "9" * 40, "1." * 20, "U1", "S9", "u7", "99999999999999999999", "-0", "+5", " ", '"', '""', "\\", "é"]
VALID_ROBOT = robot_toml(TABLE_1)
VALID_CAMPAIGN = campaign_csv(simulate_campaign(TABLE_1, MethodSpec("locked", locked=("U1", "S4")), 8,
                                                np.random.default_rng(0))[0])


@st.composite
def mutated(draw, text: str):
    """``text`` with a few random edits: a number swapped for a token, a slice replaced by a token or random
    characters, deleted or repeated."""
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["number", "number", "token", "text", "delete", "repeat"]))
        numbers = list(re.finditer(r"-?[0-9][0-9.e+-]*", text))
        if kind == "number" and numbers:
            m = numbers[draw(st.integers(0, len(numbers) - 1))]
            i, j = m.span()
        else:
            i = draw(st.integers(0, len(text)))
            j = draw(st.integers(i, min(len(text), i + 12)))
        if kind in ("token", "number"):
            piece = draw(st.sampled_from(TOKENS))
        elif kind == "text":
            piece = draw(st.text(max_size=8))
        elif kind == "repeat":
            piece = text[i:j] * draw(st.integers(2, 3))
        else:
            piece = ""
        text = text[:i] + piece + text[j:]
    return text


def _write(tmp_path: Path, name: str, data) -> Path:
    path = tmp_path / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8", "surrogatepass"))
    return path


def _valid_robot(robot):
    assert isinstance(robot, Robot)
    assert np.all(np.isfinite(robot.base)) and np.all(np.isfinite(robot.platform))
    assert 0 < robot.leg_length[0] < robot.leg_length[1] and 0 < gamma_of(robot) < np.pi


def _valid_campaign(campaign):
    assert isinstance(campaign, Campaign) and campaign.n >= 1
    assert np.all(np.isfinite(campaign.q))
    campaign.lock_sets()
    campaign.measurement_counts()


READERS = {"robot": ("robot.toml", VALID_ROBOT, load_robot, _valid_robot),
           "campaign": ("campaign.csv", VALID_CAMPAIGN, read_campaign, _valid_campaign)}


def _valid_or_input_error(kind, path):
    _, _, read, valid = READERS[kind]
    try:
        result = read(path)
    except GcalInputError as exc:
        assert str(exc)
        return
    valid(result)


@pytest.mark.parametrize("kind", READERS)
@FUZZ
@given(data=st.binary(max_size=2000))
def test_reader_on_any_bytes(tmp_path, kind, data):
    _valid_or_input_error(kind, _write(tmp_path, READERS[kind][0], data))


@pytest.mark.parametrize("kind", READERS)
@FUZZ
@given(data=st.data())
def test_reader_on_a_mutated_valid_file(tmp_path, kind, data):
    name, text = READERS[kind][:2]
    _valid_or_input_error(kind, _write(tmp_path, name, data.draw(mutated(text))))


COMMANDS = ["identify", "simulate", "calibrate", "montecarlo", "paper", "fly", ""]
FLAGS = ["--method", "--robot", "--configs", "--seed", "--noise", "--locked", "--encoders", "--encoder-offsets",
         "--order", "--json", "--out", "--truth", "--data", "--holdout", "--robust", "--plots", "--report",
         "--robot-out", "--trials", "--reach-margin", "--length-error", "--angle-error", "--noise-free", "-", "--"]
VALUES = ["pose", "position", "inclinometers", "locked", "encoders", "U1,S4", "U7", "1.1,3.2", "9.9", "1.1,1.1",
          "q=1e-6", "q=1e-320,position=1e3", "q=1,q=2", "0", "-1", "1", "2", "0.5", "0.999", "1e9", "nan", "inf",
          "huber", "cauchy", "", " ", "x", "a.csv", "/proc/x"] + TOKENS


@FUZZ
@given(argv=st.lists(st.one_of(st.sampled_from(FLAGS), st.sampled_from(VALUES), st.text(max_size=6)), max_size=8),
       command=st.sampled_from(COMMANDS))
def test_option_parser_on_any_argument_list(argv, command, capsys):
    try:
        args = parse_args(([command] if command else []) + argv)
    except GcalInputError as exc:
        assert str(exc)
        return
    assert args.command is None or callable(args.run)     # bare `gcal`: the help


@pytest.mark.parametrize("argv", [["identify", "--method", "pose"], ["calibrate", "--data", "x.csv"],
                                  ["simulate", "--method", "locked", "--out", "s.csv"]])
def test_option_parser_accepts_valid_command_lines(argv):
    assert callable(parse_args(argv).run)
