"""Output files of one command, checked before the work and written as one unit.

A command declares its outputs first (:meth:`OutputUnit.expect_file`,
:meth:`OutputUnit.expect_dir`), which checks each location and that no
output is an input or another output; only then does the work start. At the
end it adds the contents it decided to write and calls
:meth:`OutputUnit.commit`.

How a commit works, and what a kill at any instant leaves
-----------------------------------------------------------
1. *Stage.* Every output is written in full under a hidden name in its
   target's directory, ``.gcal-TOKEN.new`` (a file, or a directory that a
   callback fills, e.g. the PNGs of a plots directory). Nothing visible
   changes. A kill here leaves only hidden temporaries.
2. *Commit point.* A journal ``.gcal-TOKEN.journal`` listing every
   ``(target, staged)`` pair, relative to its own directory, is written in
   the first target directory and renamed into place (one atomic rename,
   after fsync); every other target directory holds a reference to it
   (:mod:`gcal.io.journal`).
3. *Apply.* Each staged file is renamed onto its target; a directory target
   is first renamed to ``.gcal-TOKEN.old``, then the staged directory takes
   its name (a plots directory is replaced as a whole, so new PNGs never sit
   beside an old ``report.html``). Then the references and the journal are
   removed and the old directories deleted.

SIGINT and SIGTERM are held from the commit point to the end of step 3, in
every thread (:func:`gcal.io.signals.held`), and acted on right after.

The guarantee: at every instant the outputs are all the old ones, or all
the new ones, or a journal exists. Every gcal command, before it reads
anything, finishes the journals that touch the directories of its inputs
and outputs (roll forward: the apply step is idempotent) and removes the
hidden temporaries that no journal claims (roll back); so does every
commit, and :func:`recover`. Directories are locked (``flock``) while they
are recovered and committed, so two gcal runs do not remove each other's
temporaries. What this does not cover: a reader outside gcal that opens the
files in the instant between two renames of step 3 (a few system calls),
and a power loss on a file system that reorders renames despite fsync.

Test hook: the environment variable ``GCAL_TEST_COMMIT_DELAY`` (seconds,
default 0), read by :meth:`OutputUnit.commit` only, sleeps that long after
each rename of step 3, so that tests can send signals between the renames.
"""
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from gcal.errors import GcalInputError
from gcal.io import journal, signals
from gcal.io.paths import (check_location, hidden_name, inside, new_token, read_input,  # noqa: F401 (read_input
                           resolve_output, same_file, show)                             # re-exported)

TEST_DELAY_VARIABLE = "GCAL_TEST_COMMIT_DELAY"


@dataclass(frozen=True)
class _Target:
    flag: str           # the option that named it, e.g. "--out"
    path: Path          # absolute, symlinks resolved
    kind: str           # "file" or "dir"


# --- the unit ------------------------------------------------------------------------------------

class OutputUnit:
    """The output files and directories of one command, checked first and committed together.

    ``inputs``: ``{flag: path or None}`` of the files the command reads;
    no output may be one of them, or contain one.
    """

    def __init__(self, inputs: dict | None = None):
        self._inputs = {}
        for flag, path in (inputs or {}).items():
            if path is not None:
                self._inputs[flag] = (os.fspath(path), Path(os.path.realpath(os.path.abspath(os.fspath(path)))))
        self._targets: dict[str, _Target] = {}
        self._contents: dict[str, object] = {}

    # declaring (before the work) -----------------------------------------------------------
    def expect_file(self, flag: str, path) -> Path | None:
        """Declare that ``flag`` names an output file; ``None`` declares nothing. Returns the resolved path."""
        return self._expect(flag, path, "file")

    def expect_dir(self, flag: str, path, allowed: Callable[[str], bool] = lambda name: True) -> Path | None:
        """Declare an output directory, replaced as a whole on commit.

        ``allowed(name)``: whether an existing entry of the directory is one
        this command writes; a directory holding anything else is refused (a
        commit would delete it).
        """
        target = self._expect(flag, path, "dir")
        if target is not None and target.is_dir():
            foreign = sorted(n for n in os.listdir(target) if not allowed(n))
            if foreign:
                raise GcalInputError(f"{flag} {show(path)}: the directory holds files gcal did not write "
                                     f"({', '.join(foreign[:3])}{', …' if len(foreign) > 3 else ''}); it would be "
                                     "replaced as a whole: give a new or empty directory")
        return target

    def _expect(self, flag: str, path, kind: str) -> Path | None:
        if path is None:
            return None
        resolved = resolve_output(flag, path)
        try:
            check_location(flag, path, resolved, kind)
        except OSError as exc:                                   # e.g. a symlink loop
            raise GcalInputError(f"{flag} {show(path)}: {exc.strerror or exc}") from None
        for in_flag, (shown, in_path) in self._inputs.items():
            if same_file(resolved, in_path):
                raise GcalInputError(f"{flag} {show(path)}: is also the input {in_flag} {shown}; "
                                     "write the result to another file")
            if kind == "dir" and inside(in_path, resolved):
                raise GcalInputError(f"{flag} {show(path)}: holds the input {in_flag} {shown}, and the "
                                     "directory is replaced as a whole; choose another directory")
        for other in self._targets.values():
            if same_file(resolved, other.path):
                raise GcalInputError(f"{flag} and {other.flag} name the same path {show(path)}")
            for a, b in ((resolved, other), (other.path, _Target(flag, resolved, kind))):
                if b.kind == "dir" and inside(a, b.path):
                    raise GcalInputError(f"{flag} {show(path)} and {other.flag}: one output lies inside "
                                         "the other's directory, which is replaced as a whole")
        self._targets[flag] = _Target(flag, resolved, kind)
        return resolved

    def path(self, flag: str) -> Path:
        return self._targets[flag].path

    def __contains__(self, flag: str) -> bool:
        return flag in self._targets

    # adding contents (after the work) ------------------------------------------------------
    def add_text(self, flag: str, text: str) -> None:
        self.add_bytes(flag, text.encode("utf-8"))

    def add_bytes(self, flag: str, data: bytes) -> None:
        self._require(flag, "file")
        self._contents[flag] = bytes(data)

    def add_dir(self, flag: str, fill: Callable[[Path], object]) -> None:
        """``fill(directory)`` writes the directory's files into the (hidden, temporary) ``directory``."""
        self._require(flag, "dir")
        self._contents[flag] = fill

    @property
    def added(self) -> tuple[str, ...]:
        """The flags whose contents were added: what :meth:`commit` will write."""
        return tuple(self._contents)

    def _require(self, flag, kind):
        if flag not in self._targets or self._targets[flag].kind != kind:
            raise KeyError(f"{flag} was not declared as an output {kind}")

    # committing ----------------------------------------------------------------------------
    def commit(self) -> list[Path]:
        """Write every added output as one unit (see the module docstring). Returns the targets written."""
        targets = [self._targets[f] for f in self._contents]
        if not targets:
            return []
        for t in targets:
            t.path.parent.mkdir(parents=True, exist_ok=True)
        dirs = sorted({t.path.parent for t in targets}, key=str)
        journal.recover(dirs)
        with journal.DirectoryLocks(dirs):
            journal.recover_locked(dirs)
            token = new_token()
            entries = [{"target": t.path, "kind": t.kind, "staged": hidden_name(t.path.parent, new_token(), "new"),
                        "old": hidden_name(t.path.parent, new_token(), "old")} for t in targets]
            final, draft = hidden_name(dirs[0], token, "journal"), hidden_name(dirs[0], token, "journal.tmp")
            refs = [hidden_name(d, token, "ref") for d in dirs[1:]]
            committed = False
            try:
                for t, e in zip(targets, entries):
                    self._stage(t, e["staged"])
                _write_journal(draft, final, refs, entries, dirs)
                with signals.held():
                    os.replace(draft, final)                  # the commit point
                    committed = True
                    journal.fsync_dir(final.parent)
                    journal.finish(final, entries, refs, delay=_test_delay())
            except BaseException:
                if committed:
                    journal.finish(final, entries, refs)
                else:
                    journal.discard(draft, refs, entries)
                raise
        return [t.path for t in targets]

    def _stage(self, target: _Target, staged: Path) -> None:
        """Write one output under its hidden name; a failure of the file system names the target, not the name."""
        content = self._contents[target.flag]
        try:
            if target.kind == "file":
                journal.write_synced(staged, content, mode=0o666)   # the umask applies, as for open()
                return
            staged.mkdir()
            content(staged)
            for p in staged.iterdir():
                if p.is_file():
                    with open(p, "rb") as f:
                        os.fsync(f.fileno())
            journal.fsync_dir(staged)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror or str(exc), str(target.path)) from None


def _write_journal(draft: Path, final: Path, refs: list[Path], entries: list[dict], dirs: list[Path]) -> None:
    """The journal (not yet in place) and its references; a failure names the directory, not the hidden name."""
    for path, data in ((draft, journal.journal_bytes(final, entries, dirs)),
                       *((ref, journal.ref_bytes(ref, final)) for ref in refs)):
        try:
            journal.write_synced(path, data)
            journal.fsync_dir(path.parent)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path.parent)) from None


def _test_delay() -> float:
    try:
        return max(0.0, float(os.environ.get(TEST_DELAY_VARIABLE, "0") or 0))
    except ValueError:
        return 0.0


def atomic_write_text(path, text: str, flag: str = "output") -> None:
    """Write one text file as a unit of one: complete or absent, never half-written."""
    unit = OutputUnit()
    unit.expect_file(flag, path)
    unit.add_text(flag, text)
    unit.commit()


def recover(paths) -> None:
    """Finish or undo what a killed gcal commit left beside ``paths`` (what every gcal command does first)."""
    journal.recover({Path(os.path.realpath(os.path.abspath(os.fspath(p)))).parent for p in paths})
