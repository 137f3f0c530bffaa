"""The journal of a commit, and the recovery that every gcal command runs before it reads anything.

A commit (:meth:`gcal.io.files.OutputUnit.commit`) writes into one or more
directories. Its journal ``.gcal-TOKEN.journal`` lies in the first of them
(in path order) and is JSON::

    {"format": "gcal-journal", "format_version": 2,
     "dirs": [".", "../b"],
     "entries": [{"kind": "file", "target": "result.json",
                  "staged": ".gcal-1a2b3c4d.new", "old": ".gcal-5e6f7a8b.old"},
                 {"kind": "file", "target": "../b/robot.toml", ...}]}

Every path is relative to the journal's own directory, so moving the
directories together (``mv run run2``) keeps it valid; ``dirs`` lists every
directory the commit writes into. Each of the other directories holds a
reference ``.gcal-TOKEN.ref`` (``{"format": "gcal-journal-ref", "journal":
"../a/.gcal-TOKEN.journal"}``), so that a command that touches only that
directory finds the journal.

Order of a commit: stage every output under a hidden name; write the
journal as ``.gcal-TOKEN.journal.tmp``; write the references; rename the
journal into place (the commit point); rename the staged outputs onto their
targets (:func:`finish`); remove the references, then the journal, then the
replaced directories.

:func:`recover` finishes what a killed commit left in the given
directories: a journal is rolled forward (renaming is idempotent); a
reference whose journal is gone while the journal's directory is there
belongs to a commit that never reached its commit point, and is removed with
the staged files; hidden temporaries that no journal claims are removed. A
journal or reference that cannot be resolved (unreadable, or naming a
directory that no longer exists) is refused with one
:class:`gcal.errors.GcalInputError` naming it.
"""
import errno
import fcntl
import json
import os
import shutil
import time
from pathlib import Path

from gcal.errors import GcalInputError
from gcal.io.paths import HIDDEN_NAME, hidden_name

FORMAT, FORMAT_VERSION, REF_FORMAT = "gcal-journal", 2, "gcal-journal-ref"
_TEMPORARY_KINDS = ("new", "old", "probe", "journal.tmp")
_MAX_JOURNAL_BYTES = 1_000_000


# --- writing --------------------------------------------------------------------------------------

def journal_bytes(journal: Path, entries: list[dict], dirs: list[Path]) -> bytes:
    """The journal ``journal`` of ``entries`` (absolute ``target``, ``staged``, ``old`` and ``kind``)."""
    here = journal.parent
    rel = lambda p: os.path.relpath(p, here)                                    # noqa: E731
    return json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, "dirs": [rel(d) for d in dirs],
                       "entries": [{"kind": e["kind"], "target": rel(e["target"]), "staged": rel(e["staged"]),
                                    "old": rel(e["old"])} for e in entries]}).encode()


def ref_bytes(ref: Path, journal: Path) -> bytes:
    return json.dumps({"format": REF_FORMAT, "journal": os.path.relpath(journal, ref.parent)}).encode()


def write_synced(path: Path, data: bytes, mode: int = 0o600) -> None:
    """Create ``path`` (never an existing file) holding ``data``, flushed to the disk."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(d: Path) -> None:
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


# --- applying and undoing ------------------------------------------------------------------------------

def finish(journal: Path, entries: list[dict], refs: list[Path], delay: float = 0.0) -> None:
    """After the commit point: rename every staged output onto its target, then remove the journal's traces.

    Safe to repeat after a kill at any point. ``delay``: seconds to sleep
    between renames (a test hook, see :mod:`gcal.io.files`).
    """
    for e in entries:
        target, staged, old = Path(e["target"]), Path(e["staged"]), Path(e["old"])
        if not os.path.lexists(staged):
            continue                                  # done already
        if e["kind"] == "dir" and os.path.lexists(target):
            if os.path.lexists(old):
                shutil.rmtree(old, ignore_errors=True)
            os.rename(target, old)
            time.sleep(delay)
        os.replace(staged, target)
        time.sleep(delay)
    for d in sorted({Path(e["target"]).parent for e in entries}):
        fsync_dir(d)
    for ref in refs:
        ref.unlink(missing_ok=True)
        fsync_dir(ref.parent)
    journal.unlink(missing_ok=True)
    fsync_dir(journal.parent)
    for e in entries:
        if e["kind"] == "dir" and os.path.lexists(e["old"]):
            shutil.rmtree(e["old"], ignore_errors=True)


def discard(journal_tmp: Path, refs: list[Path], entries: list[dict]) -> None:
    """Undo a commit that did not reach its commit point: the journal first, then the references and temporaries."""
    journal_tmp.unlink(missing_ok=True)
    for ref in refs:
        ref.unlink(missing_ok=True)
    for e in entries:
        remove(Path(e["staged"]))


def remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


# --- recovery ----------------------------------------------------------------------------------------

def recover(dirs) -> None:
    """Finish or undo every killed commit that touches ``dirs``, and remove their stale temporaries.

    The directories of the journals found there are locked and recovered
    too (a commit split over two directories is finished as a whole).
    Directories that do not exist or cannot be opened are skipped. Raises
    :class:`GcalInputError` naming a journal that cannot be resolved.
    """
    wanted = {Path(os.path.realpath(d)) for d in dirs}
    for _ in range(5):                # a journal found under the locks may need more directories: lock again
        wanted |= _directories_needed(wanted)
        with DirectoryLocks(sorted(wanted, key=str), strict=False) as locks:
            more = _directories_needed(set(locks.dirs)) - wanted
            if not more:
                recover_locked(locks.dirs)
                return
        wanted |= more
    raise GcalInputError(f"the unfinished gcal commits in {', '.join(map(str, sorted(wanted)))} name ever more "
                         "directories; remove their .gcal-*.journal files by hand")


def recover_locked(dirs: list[Path]) -> None:
    """:func:`recover` for ``dirs``, all locked by this process (journals needing others: see :func:`recover`)."""
    found = {kind: [d / n for d in dirs for n in _hidden(d) if HIDDEN_NAME.match(n).group(2) == kind]
             for kind in ("journal", "ref")}
    for journal in found["journal"]:
        _roll_forward(journal)
    for ref in found["ref"]:
        if ref.exists():
            _resolve_ref(ref)
    for d in dirs:
        for name in _hidden(d):
            if HIDDEN_NAME.match(name).group(2) in _TEMPORARY_KINDS:
                try:
                    remove(d / name)
                except OSError:           # a directory we may read but not write: the temporary stays, hidden
                    pass


def _hidden(d: Path) -> list[str]:
    try:
        return sorted(n for n in os.listdir(d) if HIDDEN_NAME.match(n))
    except OSError:
        return []


def _read(path: Path, fmt: str) -> dict:
    try:
        with open(path, "rb") as f:
            data = json.loads(f.read(_MAX_JOURNAL_BYTES + 1))
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        if fmt == REF_FORMAT and (data.get("format") != REF_FORMAT or not isinstance(data.get("journal"), str)):
            raise ValueError("not a gcal journal reference")
        if fmt == FORMAT:
            entries = data["entries"]
            if not all(isinstance(e, dict) and e.get("kind") in ("file", "dir")
                       and all(isinstance(e.get(k), str) for k in ("target", "staged", "old")) for e in entries):
                raise ValueError("an entry lacks kind, target, staged or old")
        return data
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise GcalInputError(f"{path}: the journal of an unfinished gcal commit cannot be read "
                             f"({getattr(exc, 'strerror', None) or exc}); remove it by hand to keep the files "
                             "as they are") from None


def _entries(journal: Path, data: dict) -> list[dict]:
    here = journal.parent
    entries = [{k: e[k] if k == "kind" else here / e[k] for k in ("kind", "target", "staged", "old")}
               for e in data["entries"]]
    if data.get("format") != FORMAT and entries and all(e["target"].parent != here for e in entries):
        # A journal of an earlier gcal (absolute paths) that is no longer beside any of its targets: moved.
        raise GcalInputError(f"{journal}: the journal of an unfinished gcal commit names files in "
                             f"{entries[0]['target'].parent}, not in its own directory (was it moved?); move it "
                             "back, or remove it by hand to keep the files as they are")
    for e in entries:
        if not e["target"].parent.is_dir():
            raise GcalInputError(f"{journal}: the journal of an unfinished gcal commit writes into "
                                 f"{e['target'].parent}, which does not exist (was a directory moved?); move it "
                                 "back, or remove the journal by hand to keep the files as they are")
    return entries


def _refs_of(journal: Path, data: dict) -> list[Path]:
    token = HIDDEN_NAME.match(journal.name).group(1)
    dirs = [journal.parent / d for d in data.get("dirs", []) if isinstance(d, str)]
    return [hidden_name(d, token, "ref") for d in dirs if d.resolve() != journal.parent.resolve()]


def _roll_forward(journal: Path) -> None:
    data = _read(journal, FORMAT)
    try:
        finish(journal, _entries(journal, data), _refs_of(journal, data))
    except OSError as exc:
        raise GcalInputError(f"{journal}: the unfinished gcal commit cannot be finished ({exc.strerror or exc}"
                             f"{': ' + str(exc.filename) if exc.filename else ''})") from None


def _resolve_ref(ref: Path) -> None:
    journal = ref.parent / _read(ref, REF_FORMAT)["journal"]
    if journal.exists():
        _roll_forward(journal)
    elif not journal.parent.is_dir():
        raise GcalInputError(f"{ref}: part of an unfinished gcal commit whose journal {journal} is missing (was a "
                             f"directory moved?); move it back, or remove {ref.name} by hand to keep the old files")
    ref.unlink(missing_ok=True)        # its commit never reached the commit point (or was finished from there)


def _directories_needed(dirs: set[Path]) -> set[Path]:
    """The directories that the journals and references in ``dirs`` also write into (unreadable ones: none)."""
    needed = set()
    for d in dirs:
        for name in _hidden(d):
            kind = HIDDEN_NAME.match(name).group(2)
            try:
                if kind == "ref":
                    journal = d / _read(d / name, REF_FORMAT)["journal"]
                    needed.add(journal.parent)
                    data = _read(journal, FORMAT) if journal.exists() else {}
                    base = journal.parent
                elif kind == "journal":
                    data, base = _read(d / name, FORMAT), d
                else:
                    continue
            except GcalInputError:
                continue                    # refused, with its name, when recovered under the locks
            needed |= {base / x for x in data.get("dirs", []) if isinstance(x, str)}
            needed |= {(base / e["target"]).parent for e in data.get("entries", []) if isinstance(e, dict)
                       and isinstance(e.get("target"), str)}
    return {Path(os.path.realpath(p)) for p in needed if p.is_dir()}


class DirectoryLocks:
    """``flock`` on each directory, in the given (sorted) order, so two gcal runs never deadlock.

    ``strict=False``: a directory that cannot be opened is left out
    (:attr:`dirs` lists those locked).
    """

    def __init__(self, dirs, strict: bool = True):
        self._wanted, self._strict, self._fds, self.dirs = list(dirs), strict, [], []

    def __enter__(self):
        try:
            for d in self._wanted:
                try:
                    fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
                except OSError:
                    if self._strict:
                        raise
                    continue
                self._fds.append(fd)
                fcntl.flock(fd, fcntl.LOCK_EX)
                self.dirs.append(Path(d))
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc):
        for fd in reversed(self._fds):
            os.close(fd)
        self._fds = []
