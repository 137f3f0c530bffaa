"""Per-measurement standard deviations of a campaign: its optional ``sigma_*`` columns (docs/files.md).

Every residual row of a measurement type has one σ column, named by
:meth:`gcal.factors.measurement.Measurement.sigma_columns`: ``sigma_`` and
the reading's column (``sigma_q3``, ``sigma_px``, ``sigma_alpha1``,
``sigma_theta2_4``, ``sigma_ballbar``), and for an orientation one
``sigma_orientation`` (rad, about each axis). A filled cell weights that
reading by its own σ; an empty cell, or an absent column, leaves it the
``--noise`` value of its type.
"""
import numpy as np

from gcal.io.csv_table import numbers
from gcal.errors import GcalInputError
from gcal.factors.registry import by_column_rank
from gcal.io.noise import MAX_SIGMA, MIN_SIGMA

# A σ column that does not repeat a reading's name: the reading whose cell must be filled beside it.
_READING_OF = {"sigma_orientation": "qw"}


def sigma_columns(n_legs: int) -> dict[str, str]:
    """``{σ column: the reading column it belongs to}`` for a robot with ``n_legs`` legs, in CSV column order."""
    out = {}
    for m in by_column_rank():
        for name in m.sigma_columns(n_legs):
            out.setdefault(name, _READING_OF.get(name, name[len("sigma_"):]))
    return out


def check_sigma_arrays(sigmas, n: int) -> dict:
    """``{name: (n,) float array}`` from a mapping of σ columns; raises :class:`GcalInputError` on a bad shape."""
    out = {}
    for name, value in dict(sigmas or {}).items():
        value = np.array(value, dtype=float).reshape(-1)
        if value.shape != (n,):
            raise GcalInputError(f"campaign σ column {name!r} must have {n} entries, got {value.shape[0]}")
        out[name] = value
    return out


def read_sigmas(table, where: str, n_legs: int, beside_readings: bool = True) -> dict:
    """The σ columns of ``table`` (a :class:`gcal.io.csv_table.Table`), ``{name: (n,) m or rad}`` (NaN: empty).

    Each cell must lie in [:data:`gcal.io.noise.MIN_SIGMA`, :data:`gcal.io.noise.MAX_SIGMA`] and, with
    ``beside_readings`` (a campaign), sit beside a filled reading: a σ of something not measured on
    that row is refused, naming the row and column. A candidates file gives σ without readings.
    """
    known = sigma_columns(n_legs)
    names = [h for h in table.header if h in known]
    if not names:
        return {}
    values = numbers(table, names, where, lambda c: MAX_SIGMA, lambda c: "m or rad")
    out = {}
    for j, name in enumerate(names):
        given = np.isfinite(values[:, j])
        reading = known[name]
        if beside_readings:
            empty = given & (_empty(table, reading) if reading in table.header else True)
            if empty.any():
                raise GcalInputError(f"{where} row {int(np.flatnonzero(empty)[0]) + 1} column {name!r}: a σ for "
                                     f"{reading!r}, which is empty on that row")
        small = given & ~(values[:, j] >= MIN_SIGMA)
        if small.any():
            k = int(np.flatnonzero(small)[0])
            raise GcalInputError(f"{where} row {k + 1} column {name!r}: a standard deviation must be at least "
                                 f"{MIN_SIGMA:g}, got {values[k, j]!r}")
        out[name] = values[:, j]
    return out


def _empty(table, name: str) -> np.ndarray:
    """``(table.n,)`` which cells of column ``name`` are empty (white space trimmed)."""
    import pyarrow.compute as pc
    return pc.equal(table.column(name), "").to_numpy(zero_copy_only=False).astype(bool)


def rms_position_sigma(campaign, default: float) -> float:
    """RMS σ of the measured coordinates ``px py pz`` (m): their σ columns, ``default`` where none is given."""
    rows = np.all(np.isfinite(campaign.position), axis=1)
    if not rows.any():
        return default
    s = np.full((int(rows.sum()), 3), default)
    for j, name in enumerate(("sigma_px", "sigma_py", "sigma_pz")):
        if name in campaign.sigmas:
            given = campaign.sigmas[name][rows]
            s[:, j] = np.where(np.isfinite(given), given, default)
    return float(np.sqrt(np.mean(s**2)))


def is_sigma_column(name: str) -> bool:
    """True for a name that claims to be a σ column (``sigma_…``, any case)."""
    return name.lower().startswith("sigma_")
