"""The all-or-nothing output unit: declared first, staged hidden, committed together (see test_faults for kills)."""
import json
import os

import pytest

from gcal.errors import GcalInputError
from gcal.io.files import OutputUnit, atomic_write_text, recover


def _visible(d):
    return sorted(p.name for p in d.iterdir() if not p.name.startswith("."))


def _hidden(d):
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def test_a_commit_writes_every_output_and_replaces_a_directory_as_a_whole(tmp_path):
    (tmp_path / "plots").mkdir()
    (tmp_path / "plots" / "old.png").write_bytes(b"old")
    unit = OutputUnit()
    unit.expect_file("--out", tmp_path / "R.json")
    unit.expect_dir("--plots", tmp_path / "plots")
    unit.add_text("--out", "{}")
    unit.add_dir("--plots", lambda d: (d / "new.png").write_bytes(b"new"))
    assert unit.added == ("--out", "--plots")
    written = unit.commit()
    assert written == [tmp_path / "R.json", tmp_path / "plots"]
    assert (tmp_path / "R.json").read_text() == "{}"
    assert _visible(tmp_path / "plots") == ["new.png"]            # no old file beside the new ones
    assert _hidden(tmp_path) == []


def test_a_failure_while_staging_leaves_the_old_outputs_and_no_temporaries(tmp_path):
    (tmp_path / "R.json").write_text("old")
    unit = OutputUnit()
    unit.expect_file("--out", tmp_path / "R.json")
    unit.expect_dir("--plots", tmp_path / "plots")
    unit.add_text("--out", "new")

    def fail(d):
        (d / "half.png").write_bytes(b"half")
        raise RuntimeError("drawing failed")

    unit.add_dir("--plots", fail)
    with pytest.raises(RuntimeError, match="drawing failed"):
        unit.commit()
    assert (tmp_path / "R.json").read_text() == "old" and not (tmp_path / "plots").exists()
    assert _hidden(tmp_path) == []


def test_declaring_the_same_path_twice_or_an_input_as_output_is_bad_input(tmp_path):
    data = tmp_path / "c.csv"
    data.write_text("q1\n")
    unit = OutputUnit(inputs={"--data": data})
    with pytest.raises(GcalInputError, match="is also the input --data"):
        unit.expect_file("--out", data)
    unit.expect_file("--out", tmp_path / "R.json")
    with pytest.raises(GcalInputError, match="name the same path"):
        unit.expect_file("--json", tmp_path / "R.json")
    with pytest.raises(GcalInputError, match="holds the input --data"):
        unit.expect_dir("--plots", tmp_path)
    with pytest.raises(KeyError, match="--json was not declared"):
        unit.add_text("--json", "{}")


def test_a_directory_with_foreign_files_is_refused_before_the_work(tmp_path):
    (tmp_path / "plots").mkdir()
    (tmp_path / "plots" / "thesis.tex").write_text("mine")
    with pytest.raises(GcalInputError, match="holds files gcal did not write"):
        OutputUnit().expect_dir("--plots", tmp_path / "plots", allowed=lambda name: name.endswith(".png"))


def test_atomic_write_text_writes_a_whole_file(tmp_path):
    atomic_write_text(tmp_path / "a.toml", "x = 1\n")
    assert (tmp_path / "a.toml").read_text() == "x = 1\n" and _hidden(tmp_path) == []


def test_recover_rolls_a_committed_journal_forward_and_removes_unclaimed_temporaries(tmp_path):
    target, other = tmp_path / "R.json", tmp_path / "T.toml"
    target.write_text("old")
    staged = tmp_path / ".gcal-0123abcd.new"
    staged.write_text("new")
    stray = tmp_path / ".gcal-89abcdef.new"              # staged by a run killed before its commit point
    stray.write_text("half")
    entry = {"target": "R.json", "kind": "file", "staged": staged.name, "old": ".gcal-01234567.old"}
    (tmp_path / ".gcal-0123abcd.journal").write_text(json.dumps({"format": "gcal-journal", "format_version": 2,
                                                                  "dirs": ["."], "entries": [entry]}))
    recover([target, other])
    assert target.read_text() == "new" and not other.exists()
    assert _hidden(tmp_path) == []
    recover([target, other])                              # idempotent
    assert os.listdir(tmp_path) == ["R.json"]


def test_a_full_file_system_names_the_output_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    import errno
    from gcal.io import journal
    from gcal.cli import main
    real = journal.os.write

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(journal.os, "write", full)
    code = main(["identify", "--method", "position", "--configs", "60", "--json", str(tmp_path / "i.json")])
    monkeypatch.setattr(journal.os, "write", real)
    err = capsys.readouterr().err
    assert code == 2 and err.strip().splitlines() == [f"gcal: error: {tmp_path / 'i.json'}: No space left on device; "
                                                      "nothing was written"], err
    assert os.listdir(tmp_path) == []
