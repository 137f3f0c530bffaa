"""Free text from input files (a robot's name, a campaign's extra columns): printable, or refused.

Text that gcal writes into a controller file, a report or a terminal must
not carry a line break or another control character: in a LinuxCNC HAL file
a newline in a comment starts a live line. :func:`check_printable` refuses
such text where it is read (exit status 2, naming where it came from);
:func:`one_line` escapes it where it is written, for text that did not come
through a reader (a file name, a name set from Python).
"""
import unicodedata

from gcal.errors import GcalInputError

# Cc: C0 and C1 controls (NUL, TAB, LF, CR, ESC, DEL, NEL, …); Zl, Zp: the Unicode line and paragraph separators;
# Cs: lone surrogates, which cannot be encoded as UTF-8 at all.
_REFUSED = ("Cc", "Zl", "Zp", "Cs")
_NAMES = {"\n": "a line feed", "\r": "a carriage return", "\0": "a NUL", "\t": "a tab", "\x1b": "an escape"}


def first_control(text: str) -> int | None:
    """The index of the first control character (line break, NUL, tab, escape, …) of ``text``, or None."""
    for i, ch in enumerate(text):
        if unicodedata.category(ch) in _REFUSED:
            return i
    return None


def check_printable(text: str, where: str) -> str:
    """``text`` unchanged; GcalInputError naming ``where`` if it holds a control character."""
    i = first_control(text)
    if i is not None:
        ch = text[i]
        raise GcalInputError(f"{where}: contains {_NAMES.get(ch, 'a control character')} (U+{ord(ch):04X}) at "
                             f"character {i + 1}; names and free text must be printable, on one line")
    return text


def one_line(text: str) -> str:
    """``text`` with every control character written as an escape (``\\n``, ``\\x00``, ``\\u2028``): one line."""
    if first_control(text) is None:
        return text
    return "".join(ch.encode("unicode_escape").decode("ascii") if unicodedata.category(ch) in _REFUSED else ch
                   for ch in text)
