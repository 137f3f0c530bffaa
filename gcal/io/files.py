"""Output files of one command, checked before the work and written as one unit.

A command declares its outputs first (:meth:`OutputUnit.expect_file`,
:meth:`OutputUnit.expect_dir`), which checks each location and that no
output is an input or another output; only then does the work start. At the
end it adds the contents it decided to write and calls
:meth:`OutputUnit.commit`.

How a commit works, and what a kill at any instant leaves
-----------------------------------------------------------
1. *Stage.* Every output is written in full into a hidden temporary beside
   its target: ``.NAME.gcal-TOKEN.new`` (a file, or a directory that a
   callback fills, e.g. the PNGs of a plots directory). Nothing visible
   changes. A kill here leaves only hidden temporaries.
2. *Commit point.* A journal ``.gcal-TOKEN.journal`` listing every
   ``(target, staged)`` pair is written beside the first target and renamed
   into place (one atomic rename, after fsync).
3. *Apply.* Each staged file is renamed onto its target; a directory target
   is first renamed to ``.NAME.gcal-TOKEN.old``, then the staged directory
   takes its name (a plots directory is replaced as a whole, so new PNGs never
   sit beside an old ``report.html``). Then the journal is removed and the
   old directories deleted.

The guarantee: at every instant the outputs are all the old ones, or all
the new ones, or a journal exists. The next ``gcal`` run that writes into
the same directories first finishes any journal it finds there (roll
forward: the apply step is idempotent) and removes hidden temporaries of its
targets that no journal claims (roll back); :func:`recover` does the same
on its own. So after a kill and that recovery the outputs are never a mix.
Directories of the targets are locked (``flock``) while a unit recovers and
commits, so two gcal runs do not remove each other's temporaries.
What this does not cover: a reader that opens the files in the instant
between two renames of step 3 (a few system calls), and a power loss on a
file system that reorders renames despite fsync.
"""
import errno
import fcntl
import json
import os
import re
import shutil
import signal
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from gcal.errors import GcalInputError
from gcal.io.paths import (_TOKEN, _check_location, _inside, _is_temp_of, _resolve, _same_file, _show,
                        _temp_name, read_input)  # noqa: F401 (read_input re-exported)

_JOURNAL = re.compile(rf"^\.gcal-({_TOKEN})\.journal(\.tmp)?$")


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
                raise GcalInputError(f"{flag} {_show(path)}: the directory holds files gcal did not write "
                                     f"({', '.join(foreign[:3])}{', …' if len(foreign) > 3 else ''}); it would be "
                                     "replaced as a whole: give a new or empty directory")
        return target

    def _expect(self, flag: str, path, kind: str) -> Path | None:
        if path is None:
            return None
        resolved = _resolve(flag, path)
        try:
            _check_location(flag, path, resolved, kind)
        except OSError as exc:                                   # e.g. a symlink loop
            raise GcalInputError(f"{flag} {_show(path)}: {exc.strerror or exc}") from None
        for in_flag, (shown, in_path) in self._inputs.items():
            if _same_file(resolved, in_path):
                raise GcalInputError(f"{flag} {_show(path)}: is also the input {in_flag} {shown}; "
                                     "write the result to another file")
            if kind == "dir" and _inside(in_path, resolved):
                raise GcalInputError(f"{flag} {_show(path)}: holds the input {in_flag} {shown}, and the "
                                     "directory is replaced as a whole; choose another directory")
        for other in self._targets.values():
            if _same_file(resolved, other.path):
                raise GcalInputError(f"{flag} and {other.flag} name the same path {_show(path)}")
            for a, b in ((resolved, other), (other.path, _Target(flag, resolved, kind))):
                if b.kind == "dir" and _inside(a, b.path):
                    raise GcalInputError(f"{flag} {_show(path)} and {other.flag}: one output lies inside "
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
        dirs = sorted({t.path.parent for t in targets})
        with _locked(dirs):
            _recover_locked(dirs, [t.path for t in targets])
            token = secrets.token_hex(4)
            entries = [{"target": str(t.path), "kind": t.kind, "staged": str(_temp_name(t.path, token, "new")),
                        "old": str(_temp_name(t.path, token, "old"))} for t in targets]
            journal = dirs[0] / f".gcal-{token}.journal"
            committed = False
            try:
                for t, e in zip(targets, entries):
                    self._stage(t, Path(e["staged"]))
                _write_synced(journal.with_name(journal.name + ".tmp"),
                              json.dumps({"entries": entries}).encode())
                with _signals_held():
                    os.replace(journal.with_name(journal.name + ".tmp"), journal)   # the commit point
                    committed = True
                    _fsync_dir(journal.parent)
                    _apply(journal, entries)
            except BaseException:
                if committed:
                    _apply(journal, entries)
                else:
                    _discard(journal, entries)
                raise
        return [t.path for t in targets]

    def _stage(self, target: _Target, staged: Path) -> None:
        content = self._contents[target.flag]
        if target.kind == "file":
            _write_synced(staged, content, mode=0o666)   # the umask applies, as for open()
            return
        staged.mkdir()
        content(staged)
        for p in staged.iterdir():
            if p.is_file():
                with open(p, "rb") as f:
                    os.fsync(f.fileno())
        _fsync_dir(staged)


def atomic_write_text(path, text: str, flag: str = "output") -> None:
    """Write one text file as a unit of one: complete or absent, never half-written."""
    unit = OutputUnit()
    unit.expect_file(flag, path)
    unit.add_text(flag, text)
    unit.commit()


def recover(paths) -> None:
    """Finish or undo what a killed gcal commit left beside the output ``paths`` (what every commit does first)."""
    resolved = [Path(os.path.realpath(os.path.abspath(os.fspath(p)))) for p in paths]
    dirs = sorted({p.parent for p in resolved if p.parent.is_dir()})
    with _locked(dirs):
        _recover_locked(dirs, resolved)


# --- the steps ------------------------------------------------------------------------------------

def _apply(journal: Path, entries: list[dict]) -> None:
    """Rename every staged output into place; safe to repeat after a kill at any point."""
    for e in entries:
        target, staged, old = Path(e["target"]), Path(e["staged"]), Path(e["old"])
        if not os.path.lexists(staged):
            continue                                  # done already
        if e["kind"] == "dir" and os.path.lexists(target):
            if os.path.lexists(old):
                shutil.rmtree(old, ignore_errors=True)
            os.rename(target, old)
        os.replace(staged, target)
    for d in {Path(e["target"]).parent for e in entries}:
        _fsync_dir(d)
    journal.unlink(missing_ok=True)
    _fsync_dir(journal.parent)
    for e in entries:
        if e["kind"] == "dir" and os.path.lexists(e["old"]):
            shutil.rmtree(e["old"], ignore_errors=True)


def _discard(journal: Path, entries: list[dict]) -> None:
    """Undo a commit that did not reach its commit point: remove the journal first, then the temporaries."""
    journal.unlink(missing_ok=True)
    journal.with_name(journal.name + ".tmp").unlink(missing_ok=True)
    for e in entries:
        _remove(Path(e["staged"]))


def _recover_locked(dirs: list[Path], targets: list[Path]) -> None:
    for d in dirs:
        for name in sorted(os.listdir(d)):
            m = _JOURNAL.match(name)
            if not m:
                continue
            if m.group(2):                            # a journal never renamed into place: not committed
                (d / name).unlink(missing_ok=True)
                continue
            try:
                entries = json.loads((d / name).read_text())["entries"]
            except (OSError, ValueError, KeyError, TypeError):
                continue                              # not ours after all: leave it
            _apply(d / name, entries)
    for t in targets:
        if t.parent.is_dir():
            for name in os.listdir(t.parent):
                if _is_temp_of(name, t):
                    _remove(t.parent / name)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


def _write_synced(path: Path, data: bytes, mode: int = 0o600) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.EBADF):
            raise
    finally:
        os.close(fd)


class _locked:
    """``flock`` on each directory, in a fixed order (no deadlock between two gcal runs)."""

    def __init__(self, dirs):
        self._dirs, self._fds = list(dirs), []

    def __enter__(self):
        try:
            for d in self._dirs:
                fd = os.open(d, os.O_RDONLY)
                self._fds.append(fd)
                fcntl.flock(fd, fcntl.LOCK_EX)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc):
        for fd in reversed(self._fds):
            os.close(fd)
        self._fds = []


class _signals_held:
    """Hold SIGINT and SIGTERM for the few renames of a commit; they are delivered right after."""

    _SIGNALS = {signal.SIGINT, signal.SIGTERM}

    def __enter__(self):
        self._old = signal.pthread_sigmask(signal.SIG_BLOCK, self._SIGNALS)

    def __exit__(self, *exc):
        signal.pthread_sigmask(signal.SIG_SETMASK, self._old)
