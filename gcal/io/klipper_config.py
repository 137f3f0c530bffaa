"""Klipper's printer.cfg as Klipper reads it: sections, options, includes and the SAVE_CONFIG block (docs/klipper.md).

The rules followed (from Klipper's configuration loader and its docs):

- ``[section]`` headers, then ``key: value`` or ``key = value`` (the first
  ``:`` or ``=`` splits); keys are case-insensitive; an indented line
  continues the value above it. Everything from a ``#`` to the end of a line
  is a comment, and so is a line starting with ``;`` or a `` ;`` after a value.
- A section or option given twice merges: the later value wins.
- ``[include FILE]`` reads FILE (relative to the including file, glob
  patterns allowed, matches in sorted order) in its place; a missing file
  that is not a pattern, or a file including itself, is an error.
- The SAVE_CONFIG block starts at Klipper's three-line header; each of its
  lines must start with ``#*# ``. An option set both in the main part (or an
  included file) and in the block takes the main part's value; gcal warns
  about each such conflict. A block Klipper would find corrupted (text after
  it, or ``#*# `` lines above it) is an error here: Klipper would silently
  ignore the saved calibration and probe data.
"""
import glob
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from gcal.errors import GcalInputError
from gcal.io.paths import read_input

AUTOSAVE_HEADER = ("\n#*# <---------------------- SAVE_CONFIG ---------------------->\n"
                   "#*# DO NOT EDIT THIS BLOCK OR BELOW. The contents are auto-generated.\n#*#\n")
MAX_CONFIG_BYTES = 5_000_000       # a large printer.cfg with macros is ~100 kB
MAX_INCLUDE_DEPTH = 20
_SECTION = re.compile(r"^\[(?P<name>[^\]]+)\]\s*$")
_OPTION = re.compile(r"^(?P<key>[^:=\s][^:=]*?)\s*[:=]\s*(?P<value>.*)$")
_INLINE_SEMICOLON = re.compile(r"\s;.*$")


@dataclass(frozen=True)
class Setting:
    """One option's value and where it was read."""

    value: str
    file: str              # the file as shown to the user
    line: int              # 1-based line in that file
    saved: bool = False    # read from the SAVE_CONFIG block

    @property
    def where(self) -> str:
        return f"{self.file} line {self.line}" + (" (SAVE_CONFIG block)" if self.saved else "")


@dataclass
class PrinterConfigFile:
    """The options Klipper would see: ``sections[name][key]`` is a :class:`Setting`."""

    path: str
    sections: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    def has(self, section: str, key: str | None = None) -> bool:
        return section in self.sections and (key is None or key in self.sections[section])

    def get(self, section: str, key: str) -> Setting | None:
        return self.sections.get(section, {}).get(key)


def read_printer_config(path) -> PrinterConfigFile:
    """Read ``path`` (and its includes) as Klipper does. :class:`GcalInputError` naming file and line if it cannot."""
    shown = os.fspath(path)
    text = _read_text(path, shown)
    regular, autosave, autosave_line = _split_autosave(text, shown)
    config = PrinterConfigFile(shown)
    _parse(regular, shown, Path(path), config.sections, visited=set(), depth=0)
    saved: dict = {}
    _parse(autosave, shown, None, saved, visited=set(), depth=0, first_line=autosave_line, saved=True)
    for section, options in saved.items():
        target = config.sections.setdefault(section, {})
        for key, setting in options.items():
            if key in target:
                config.warnings.append(f"{shown}: [{section}] {key} is set both at {target[key].where} and in "
                                       f"the SAVE_CONFIG block (line {setting.line}); Klipper uses the first, "
                                       f"{target[key].value!r}, not the saved {setting.value!r}")
            else:
                target[key] = setting
    return config


def _read_text(path, shown: str) -> str:
    data = read_input(path, shown, MAX_CONFIG_BYTES)
    try:
        return data.decode("utf-8").replace("\r\n", "\n")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise GcalInputError(f"{shown} line {line}: not UTF-8 text") from None


def _split_autosave(text: str, shown: str) -> tuple[str, str, int]:
    """The main part, the SAVE_CONFIG block with its ``#*# `` prefixes removed, and the block's first line."""
    pos = text.find(AUTOSAVE_HEADER)
    if pos < 0:
        stray = text.find("\n#*# ")
        if stray >= 0:
            raise GcalInputError(f"{shown} line {text[:stray + 1].count(chr(10)) + 1}: a '#*# ' line without "
                                 "Klipper's SAVE_CONFIG header above it; Klipper would ignore the saved block")
        return text, "", 0
    regular, block = text[:pos], text[pos + len(AUTOSAVE_HEADER):]
    first_line = regular.count("\n") + 1 + AUTOSAVE_HEADER.count("\n")
    stray = regular.find("\n#*# ")
    if stray >= 0 or AUTOSAVE_HEADER in block:
        where = (regular[:stray + 1].count("\n") + 1) if stray >= 0 else first_line + block[:block.find(
            AUTOSAVE_HEADER)].count("\n") + 1
        raise GcalInputError(f"{shown} line {where}: the SAVE_CONFIG block is corrupted (a second header, or "
                             "'#*# ' lines above it); Klipper would ignore the saved values and probe data")
    out = []
    for n, line in enumerate(block.rstrip().split("\n")):
        if line.strip() == "" and not any(out):          # blank lines right after the header
            out.append("")
            continue
        if not line.startswith("#*#") or (len(line) >= 4 and not line.startswith("#*# ")):
            raise GcalInputError(f"{shown} line {first_line + n}: text after the SAVE_CONFIG header that is not "
                                 "a '#*# ' line; Klipper would ignore the saved values and probe data")
        out.append(line[4:])
    return regular, "\n".join(out), first_line


def _parse(text, shown, path, sections, visited, depth, first_line=1, saved=False) -> None:
    """Add the options of ``text`` (read from ``path``; None for the SAVE_CONFIG block) to ``sections``."""
    if path is not None:
        real = os.path.realpath(path)
        if real in visited:
            raise GcalInputError(f"{shown}: includes itself (through [include])")
        visited = visited | {real}
    section, last = None, None
    for n, raw in enumerate(text.split("\n")):
        lineno = first_line + n
        line = raw.split("#", 1)[0]
        if line.strip() == "" or line.lstrip().startswith(";"):
            continue
        line = _INLINE_SEMICOLON.sub("", line.rstrip())
        if line[0].isspace():
            if last is None:
                raise GcalInputError(f"{shown} line {lineno}: an indented line that continues no option")
            old = sections[section][last]
            sections[section][last] = Setting(old.value + "\n" + line.strip(), old.file, old.line, saved)
            continue
        m = _SECTION.match(line)
        if m:
            name = m.group("name").strip()
            last = None
            if name.startswith("include ") and path is not None:
                _include(name[len("include "):].strip(), shown, path, lineno, sections, visited, depth)
                section = None
                continue
            section = name
            sections.setdefault(section, {})
            continue
        m = _OPTION.match(line)
        if m is None:
            raise GcalInputError(f"{shown} line {lineno}: expected [section] or 'key: value', got {line.strip()[:60]!r}")
        if section is None:
            raise GcalInputError(f"{shown} line {lineno}: option {m.group('key').strip()[:40]!r} before any [section]")
        last = m.group("key").strip().lower()
        sections[section][last] = Setting(m.group("value").strip(), shown, lineno, saved)


def _include(spec, shown, path, lineno, sections, visited, depth) -> None:
    if depth >= MAX_INCLUDE_DEPTH:
        raise GcalInputError(f"{shown} line {lineno}: [include {spec}] nests more than {MAX_INCLUDE_DEPTH} deep")
    pattern = os.path.join(os.path.dirname(os.fspath(path)), spec)
    names = sorted(glob.glob(pattern))
    if not names and not glob.has_magic(pattern):
        raise GcalInputError(f"{shown} line {lineno}: [include {spec}]: no such file {pattern}")
    for name in names:
        _parse(_read_text(name, name), name, Path(name), sections, visited, depth + 1)
