"""The paths a command is given: input files read safely, output locations checked before the work.

An input is read only if it is a regular file of bounded size (a FIFO or
``/dev/zero`` would block or never end). An output location is checked for
what would make its commit fail later: a directory where a file is wanted,
a system file system, a name or path too long for the file system, a
directory that cannot be written. Every failure is one
:class:`gcal.errors.GcalInputError` naming the option and the path.
:mod:`gcal.io.files` writes the outputs.
"""
import os
import re
import secrets
import stat
from pathlib import Path

from gcal.errors import GcalInputError

_PSEUDO_FILESYSTEMS = ("/proc", "/sys", "/dev")

# The hidden names a commit writes beside its targets: ``.gcal-TOKEN.KIND``, the same short length whatever
# the target's name, so any name the file system takes can be an output. KIND is ``new`` (a staged output),
# ``old`` (a replaced directory), ``probe`` (the writability test), ``journal`` and ``journal.tmp`` (a
# commit's journal, and the journal before its commit point), ``ref`` (the pointer to a journal in another
# directory). Earlier gcal versions named temporaries after their target (``.NAME.gcal-TOKEN.new``).
HIDDEN_KINDS = ("new", "old", "probe", "journal", "journal.tmp", "ref")
HIDDEN_NAME = re.compile(r"^\.(?:.+\.)?gcal-([0-9a-f]{8})\.(new|old|probe|journal|journal\.tmp|ref)$")
HIDDEN_NAME_BYTES = len(".gcal-") + 8 + len(".journal.tmp")      # the longest hidden name


def hidden_name(directory: Path, token: str, kind: str) -> Path:
    """``directory/.gcal-TOKEN.KIND``: a hidden name of a commit (``kind`` one of :data:`HIDDEN_KINDS`)."""
    if kind not in HIDDEN_KINDS or not re.fullmatch(r"[0-9a-f]{8}", token):
        raise ValueError(f"hidden_name: kind must be one of {HIDDEN_KINDS} and token 8 hex digits, "
                         f"got {kind!r}, {token!r}")
    return Path(directory) / f".gcal-{token}.{kind}"


def new_token() -> str:
    """Eight random hex digits, for :func:`hidden_name`."""
    return secrets.token_hex(4)


# --- inputs -------------------------------------------------------------------------------------------

def read_input(path, where: str, max_bytes: int) -> bytes:
    """The bytes of an input file; :class:`GcalInputError` (prefixed ``where``) for anything but a readable
    regular file of at most ``max_bytes`` (a FIFO or ``/dev/zero`` would block or never end)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise GcalInputError(f"{where}: no such file") from None
    except OSError as exc:
        raise GcalInputError(f"{where}: cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise GcalInputError(f"{where}: is a directory")
    if not stat.S_ISREG(st.st_mode):
        raise GcalInputError(f"{where}: is not a regular file")
    if st.st_size > max_bytes:
        raise GcalInputError(f"{where}: {st.st_size} bytes, more than the {max_bytes} this file may have")
    try:
        with open(path, "rb") as f:
            return f.read(max_bytes + 1)
    except OSError as exc:
        raise GcalInputError(f"{where}: cannot be read ({exc.strerror})") from None


# --- checks of one location ----------------------------------------------------------------------

def resolve_output(flag: str, path) -> Path:
    """``path`` made absolute with symlinks resolved; GcalInputError naming ``flag`` for an unusable string."""
    text = os.fspath(path)
    if text.strip() == "":
        raise GcalInputError(f"{flag}: the path is empty")
    if "\0" in text:
        raise GcalInputError(f"{flag} {show(text)!r}: the path contains a NUL character")
    try:
        os.fsencode(text)
    except UnicodeError:
        raise GcalInputError(f"{flag} {show(text)!r}: the path cannot be encoded for this file system") from None
    resolved = Path(os.path.realpath(os.path.abspath(text)))
    limit = os.pathconf("/", "PC_PATH_MAX")
    if max(len(os.fsencode(str(resolved))), len(os.fsencode(str(resolved.parent))) + 1 + HIDDEN_NAME_BYTES) >= limit:
        raise GcalInputError(f"{flag} {show(text)}: the path is too long")
    return resolved


def show(path) -> str:
    """A path as the user gave it, cut short for a one-line message."""
    text = os.fspath(path)
    return text if len(text) <= 80 else text[:60] + "…" + text[-15:]


def _existing_ancestor(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        p = p.parent
    return p


def _name_max(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except OSError:
        return 255


def check_location(flag: str, text, resolved: Path, kind: str) -> None:
    """``resolved`` can be written as a ``kind`` ("file"/"dir"): raises GcalInputError naming ``flag``."""
    shown = show(text)
    if resolved == Path(resolved.anchor) or resolved.name in ("", ".", ".."):
        raise GcalInputError(f"{flag} {shown}: not a usable {kind} name")
    for top in _PSEUDO_FILESYSTEMS:
        if resolved == Path(top) or Path(top) in resolved.parents:
            raise GcalInputError(f"{flag} {shown}: {top} is a system file system, not a place for results")
    if os.path.lexists(resolved):
        st = os.stat(resolved)
        if kind == "file" and stat.S_ISDIR(st.st_mode):
            raise GcalInputError(f"{flag} {shown}: is a directory; give a file name")
        if kind == "file" and not stat.S_ISREG(st.st_mode):
            raise GcalInputError(f"{flag} {shown}: exists and is not a regular file")
        if kind == "dir" and not stat.S_ISDIR(st.st_mode):
            raise GcalInputError(f"{flag} {shown}: exists and is not a directory")
        if kind == "dir" and os.path.ismount(resolved):
            raise GcalInputError(f"{flag} {shown}: is a mount point; give a directory inside it")
    ancestor = _existing_ancestor(resolved.parent)
    if not ancestor.is_dir():
        raise GcalInputError(f"{flag} {shown}: {ancestor} is not a directory")
    missing = [p for p in [resolved.parent, *resolved.parent.parents] if not os.path.lexists(p)]
    limit = _name_max(ancestor)
    for part in [resolved, *missing]:
        if len(os.fsencode(part.name)) > limit:
            raise GcalInputError(f"{flag} {shown}: the name {part.name[:40]}… is too long for this file system "
                                 f"(at most {limit} bytes)")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise GcalInputError(f"{flag} {shown}: directory {ancestor} is not writable")
    if ancestor == resolved.parent:
        _probe(flag, shown, resolved)


def _probe(flag: str, shown: str, target: Path) -> None:
    """Create and remove a hidden file beside ``target``: the one sure test that it can be written there."""
    probe = hidden_name(target.parent, new_token(), "probe")
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise GcalInputError(f"{flag} {shown}: cannot write in {target.parent} ({exc.strerror})") from None
    os.close(fd)
    probe.unlink(missing_ok=True)


def same_file(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def inside(path: Path, directory: Path) -> bool:
    return directory in path.parents
