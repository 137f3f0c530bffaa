"""Checked values of a TOML file: a finite number, a list of numbers, a matrix of them.

The robot file's reader (:mod:`gcal.io.robot_file`) and the measurement
types that read their own keys of it (:mod:`gcal.factors`) refuse a value
with one :class:`GcalInputError` naming the key, row, column and value.
"""
import math

import numpy as np

from gcal.errors import GcalInputError


def short(value) -> str:
    """``repr(value)``, cut to 60 characters for an error message."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def number(value, key: str, where: str = "") -> float:
    """One finite TOML number (an integer or a float; not a string, not a boolean)."""
    at = f" {where}" if where else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GcalInputError(f"{key!r}{at} must be a number, got {short(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise GcalInputError(f"{key!r}{at} is too large: {short(value)}") from None
    if not math.isfinite(x):
        raise GcalInputError(f"{key!r} contains a non-finite value:{at} is {short(value)}")
    return x


def vector(value, key: str, n: int, hint: str = "") -> np.ndarray:
    """A list of ``n`` numbers; ``hint`` says why ``n`` (e.g. one per leg)."""
    if not isinstance(value, list) or len(value) != n:
        raise GcalInputError(f"{key!r} must be a list of {n} numbers{hint}, got {short(value)}")
    return np.array([number(x, key, f"entry {j + 1}") for j, x in enumerate(value)])


def matrix(value, key: str, rows: int, columns, hint: str = "") -> np.ndarray:
    """A list of ``rows`` lists of ``len(columns)`` numbers; ``columns`` names them in messages."""
    if not isinstance(value, list) or len(value) != rows:
        raise GcalInputError(f"{key!r} must be a list of {rows} rows of {len(columns)} numbers{hint}, "
                             f"got {short(value)}")
    out = np.empty((rows, len(columns)))
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != len(columns):
            raise GcalInputError(f"{key!r} row {i + 1} must be {len(columns)} numbers, got {short(row)}")
        for j, x in enumerate(row):
            out[i, j] = number(x, key, f"row {i + 1}, column {j + 1} ({columns[j]})")
    return out


def rows_text(a) -> str:
    """A matrix as a TOML array of arrays, each float written exactly (``repr``)."""
    return "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in a) + "]"


def list_text(a) -> str:
    """A vector as a TOML array, each float written exactly (``repr``)."""
    return "[" + ", ".join(repr(float(x)) for x in a) + "]"
