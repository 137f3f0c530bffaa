"""The paths a command is given: inputs read only when they are bounded regular files, outputs checked first."""
import os

import pytest

from gcal.errors import GcalInputError
from gcal.io.paths import HIDDEN_NAME, check_location, hidden_name, read_input, resolve_output


def test_read_input_returns_the_bytes_of_a_regular_file(tmp_path):
    p = tmp_path / "robot.toml"
    p.write_bytes(b"name = 'x'\n")
    assert read_input(p, "--robot robot.toml", 100) == b"name = 'x'\n"


@pytest.mark.parametrize("make, words", [
    (lambda d: d / "missing.csv", "no such file"),
    (lambda d: d, "is a directory"),
    (lambda d: (os.mkfifo(d / "fifo"), d / "fifo")[1], "is not a regular file"),
    (lambda d: ((d / "big").write_bytes(b"x" * 101), d / "big")[1], "101 bytes, more than the 100"),
])
def test_read_input_refuses_what_would_block_or_never_end(tmp_path, make, words):
    path = make(tmp_path)
    with pytest.raises(GcalInputError) as caught:
        read_input(path, "--data c.csv", 100)
    assert str(caught.value).startswith("--data c.csv: ") and words in str(caught.value)


@pytest.mark.parametrize("text, words", [("", "the path is empty"), ("  ", "the path is empty"),
                                         ("a\0b", "contains a NUL character")])
def test_unusable_path_strings_are_refused_naming_the_flag(text, words):
    with pytest.raises(GcalInputError, match=words) as caught:
        resolve_output("--out", text)
    assert str(caught.value).startswith("--out")


def test_a_location_is_refused_for_what_would_make_its_commit_fail(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("x")
    cases = [("file", tmp_path / "d", "is a directory; give a file name"),
             ("dir", tmp_path / "f", "exists and is not a directory"),
             ("file", tmp_path / "f" / "below", "is not a directory"),
             ("file", tmp_path / ("n" * 256), "too long for this file system"),
             ("file", "/proc/gcal.json", "/proc is a system file system")]
    for kind, path, words in cases:
        with pytest.raises(GcalInputError, match=words):
            check_location("--out", str(path), resolve_output("--out", path), kind)
    check_location("--out", "new.json", resolve_output("--out", tmp_path / "new.json"), "file")     # fine
    assert sorted(os.listdir(tmp_path)) == ["d", "f"]                                         # the probe is gone


def test_a_name_of_255_bytes_is_a_usable_output_because_the_hidden_names_are_short(tmp_path):
    name = "r" * 250 + ".json"
    check_location("--out", name, resolve_output("--out", tmp_path / name), "file")
    assert os.listdir(tmp_path) == []                                  # the probe (a short name) is gone


def test_hidden_names_are_short_and_recognised_whatever_the_target():
    for kind in ("new", "old", "probe", "journal", "journal.tmp", "ref"):
        name = hidden_name("/tmp", "0123abcd", kind).name
        assert HIDDEN_NAME.match(name).groups() == ("0123abcd", kind) and len(name) <= 26
    assert HIDDEN_NAME.match(".R.json.gcal-0123abcd.new")          # an earlier gcal's temporary
    assert not HIDDEN_NAME.match(".gcal-xyz.new") and not HIDDEN_NAME.match("gcal-0123abcd.new")
    with pytest.raises(ValueError, match="kind must be one of"):
        hidden_name("/tmp", "0123abcd", "tmp")
