"""A measurement campaign: one row per configuration (docs/files.md), and its CSV file.

Every configuration has its leg readings (one per leg); the other columns say what
else was measured there, so one campaign may mix measurement types.
Missing measurements are NaN in the arrays (an empty cell in the CSV).
"""
import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcal.errors import GcalInputError
from gcal.io_util import atomic_write_text, read_input
from gcal.parameters import N_LEGS

POSITION_COLUMNS = ("px", "py", "pz")
ORIENTATION_COLUMNS = ("qw", "qx", "qy", "qz")
ALPHA_COLUMNS = ("alpha1", "alpha2")
LOCK_COLUMNS = ("lock", "lock_set")


def q_columns(n_legs: int = N_LEGS) -> tuple[str, ...]:
    """``q1 … qn``: the leg reading columns of a robot with ``n_legs`` legs."""
    return tuple(f"q{i}" for i in range(1, n_legs + 1))


def encoder_columns(n_legs: int = N_LEGS) -> tuple[str, ...]:
    """``theta1_1 theta2_1 … theta2_n``, in the order of :attr:`Campaign.encoders` flattened."""
    return tuple(encoder_column(i, j) for i in range(1, n_legs + 1) for j in (1, 2))


def encoder_column(leg: int, angle: int) -> str:
    return f"theta{angle}_{leg}"


def parse_lock_label(label: str, n_legs: int = N_LEGS) -> tuple[str, int]:
    """``"U3"`` → ``("U", 3)``. Raises :class:`GcalInputError` for a label naming no joint of ``n_legs`` legs."""
    text = label.strip()
    if re.fullmatch(r"[USus][0-9]{1,3}", text) and 1 <= int(text[1:]) <= n_legs:
        return text[0].upper(), int(text[1:])
    shown = label if len(label) <= 40 else label[:37] + "..."
    raise GcalInputError(f"lock label {shown!r} names no joint; expected U1…U{n_legs} or S1…S{n_legs}")


@dataclass(frozen=True)
class Campaign:
    """Measurements of ``n`` configurations of a robot with ``L`` legs. Metres and radians; NaN = not measured."""

    q: np.ndarray                 # (n, L) prismatic readings q_i
    position: np.ndarray          # (n, 3) measured F_E origin in F_-1
    orientation: np.ndarray       # (n, 4) measured F_E orientation, quaternion (w, x, y, z)
    alpha: np.ndarray             # (n, 2) inclinometer angles
    encoders: np.ndarray          # (n, L, 2) U-joint angles θ1, θ2 of each leg
    lock: tuple[str, ...]         # (n,) "U3"/"S5" for rows of a lock set, "" otherwise
    lock_set: np.ndarray          # (n,) lock set id, -1 outside lock sets
    extra: dict = field(default_factory=dict)   # other CSV columns, carried along: name -> list of str

    def __post_init__(self):
        n = np.asarray(self.q).shape[0]
        legs = np.shape(self.q)[1] if np.ndim(self.q) == 2 else N_LEGS
        for attr, shape in (("q", (n, legs)), ("position", (n, 3)), ("orientation", (n, 4)),
                            ("alpha", (n, 2)), ("encoders", (n, legs, 2))):
            value = np.array(getattr(self, attr), dtype=float)
            if value.shape != shape:
                raise GcalInputError(f"campaign {attr!r} must have shape {shape}, got {value.shape}")
            object.__setattr__(self, attr, value)
        object.__setattr__(self, "lock_set", np.array(self.lock_set, dtype=int).reshape(n))
        object.__setattr__(self, "lock", tuple(self.lock))
        if len(self.lock) != n:
            raise GcalInputError(f"campaign 'lock' must have {n} entries, got {len(self.lock)}")

    @classmethod
    def empty(cls, q: np.ndarray) -> "Campaign":
        """Leg readings ``q`` ``(n, L)`` only; add measurements with :func:`dataclasses.replace`."""
        n, legs = np.shape(q)
        return cls(q=q, position=np.full((n, 3), np.nan), orientation=np.full((n, 4), np.nan),
                   alpha=np.full((n, 2), np.nan), encoders=np.full((n, legs, 2), np.nan),
                   lock=("",) * n, lock_set=np.full(n, -1))

    @classmethod
    def concatenate(cls, parts) -> "Campaign":
        """The rows of several campaigns, in order (lock set ids are kept as they are)."""
        parts = list(parts)

        def stack(attr):
            return np.concatenate([getattr(p, attr) for p in parts])
        names = [k for k in parts[0].extra if all(k in p.extra for p in parts)]
        return cls(q=stack("q"), position=stack("position"), orientation=stack("orientation"), alpha=stack("alpha"),
                   encoders=stack("encoders"), lock=sum((p.lock for p in parts), ()), lock_set=stack("lock_set"),
                   extra={k: sum((list(p.extra[k]) for p in parts), []) for k in names})

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @property
    def n_legs(self) -> int:
        """Legs of the robot measured: one reading per leg on every row."""
        return self.q.shape[1]

    @property
    def has_position(self) -> np.ndarray:
        """(n,) rows with a measured position (with or without orientation)."""
        return np.all(np.isfinite(self.position), axis=1)

    @property
    def has_pose(self) -> np.ndarray:
        """(n,) rows with a full measured pose (position and orientation)."""
        return self.has_position & np.all(np.isfinite(self.orientation), axis=1)

    @property
    def has_alpha(self) -> np.ndarray:
        return np.all(np.isfinite(self.alpha), axis=1)

    @property
    def encoder_mask(self) -> np.ndarray:
        """(n, L, 2) which encoder angles were measured."""
        return np.isfinite(self.encoders)

    def lock_sets(self) -> dict[int, tuple[str, int, np.ndarray]]:
        """``{set id: (joint kind "U"/"S", leg 1-based, row indices)}``."""
        return lock_sets_of(self.lock, self.lock_set, self.n_legs)

    def subset(self, rows) -> "Campaign":
        rows = np.asarray(rows)
        return Campaign(q=self.q[rows], position=self.position[rows], orientation=self.orientation[rows],
                        alpha=self.alpha[rows], encoders=self.encoders[rows],
                        lock=tuple(self.lock[i] for i in rows), lock_set=self.lock_set[rows],
                        extra={k: [v[i] for i in rows] for k, v in self.extra.items()})

    def measurement_counts(self) -> dict[str, int]:
        """Number of scalar equations per measurement type (besides the leg readings)."""
        pose = self.has_pose
        counts = {"q": self.q.size, "position": 3 * int(self.has_position.sum()),
                  "orientation": 3 * int(pose.sum()), "angle": 2 * int(self.has_alpha.sum()),
                  "encoder": int(self.encoder_mask.sum())}
        for kind, _, rows in self.lock_sets().values():
            counts["lock"] = counts.get("lock", 0) + (2 if kind == "U" else 3) * (len(rows) - 1)
        return counts


def lock_sets_of(lock, lock_set, n_legs: int) -> dict[int, tuple[str, int, np.ndarray]]:
    """``{set id: (joint kind "U"/"S", leg 1-based, row indices)}`` of the labels ``lock`` and ids ``lock_set``."""
    sets = {}
    for s in np.unique(lock_set[lock_set >= 0]):
        rows = np.flatnonzero(lock_set == s)
        kind, leg = parse_lock_label(lock[rows[0]], n_legs)
        sets[int(s)] = (kind, leg, rows)
    return sets


def validate_locks(campaign: Campaign, where: str) -> None:
    """Lock columns given together, labels naming joints, one joint and at least two rows per set."""
    for i, (label, s) in enumerate(zip(campaign.lock, campaign.lock_set)):
        if (label == "") != (s < 0):
            raise GcalInputError(f"{where} row {i + 1}: 'lock' and 'lock_set' must be given together")
        if label:
            parse_lock_label(label, campaign.n_legs)
    for s in np.unique(campaign.lock_set[campaign.lock_set >= 0]):
        rows = np.flatnonzero(campaign.lock_set == s)
        labels = {campaign.lock[r].upper() for r in rows}
        if len(labels) > 1:
            raise GcalInputError(f"{where}: lock set {s} mixes joints {', '.join(sorted(labels))}")
        if len(rows) < 2:
            raise GcalInputError(f"{where}: lock set {s} ({campaign.lock[rows[0]]}) has one row; "
                                 "a lock set needs at least two configurations")


MAX_CONFIGURATIONS = 1_000_000   # rows of a campaign file (and --configs): about 1 GB of arrays at most
MAX_FILE_BYTES = 2**30            # 1 GiB: a million configurations with every column take about 300 MB
MAX_LENGTH = 1e4                 # m: |q|, |p| beyond 10 km no robot or instrument produces (a typo or garbage)
MAX_LOCK_SET = 2**31 - 1
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_NOT_FINITE = re.compile(r"[+-]?(nan|inf|infinity)", re.IGNORECASE)
_LOOKS_KNOWN = re.compile(r"(q\d+|theta\d+_\d+|alpha\d+|p[xyz]|q[wxyz]|lock|lock_set)", re.IGNORECASE)
# Bounds of each angle column (rad): inclinometer angles are asin() of a unit vector component, encoder
# angles θ1 = atan2(·) and θ2 = asin(·).
def _angle_bounds(n_legs: int) -> dict[str, float]:
    return {**{c: math.pi / 2 for c in ALPHA_COLUMNS},
            **{encoder_column(i, 1): math.pi for i in range(1, n_legs + 1)},
            **{encoder_column(i, 2): math.pi / 2 for i in range(1, n_legs + 1)}}


def read_campaign(path: str | Path, n_legs: int = N_LEGS) -> Campaign:
    """Read a campaign CSV (columns in docs/files.md) of a robot with ``n_legs`` legs.

    Bad files raise one :class:`GcalInputError`. The message names the file,
    the row (1 = first configuration, after the header), the column and the
    value. A UTF-8 byte-order mark is accepted.
    """
    q_cols, encoder_cols, angle_bounds = q_columns(n_legs), encoder_columns(n_legs), _angle_bounds(n_legs)
    path = Path(path)
    where = f"campaign file {path}"
    raw = read_input(path, where, MAX_FILE_BYTES)
    if b"\0" in raw:
        raise GcalInputError(f"{where}: not a text file (it holds NUL bytes)")
    try:
        text = raw.decode("utf-8-sig")   # tolerate a spreadsheet's byte-order mark
    except UnicodeDecodeError as exc:
        raise GcalInputError(f"{where}: not a UTF-8 text file (byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(reader)]
        rows = []
        for r in reader:
            if any(cell.strip() for cell in r):
                rows.append(r)
                if len(rows) > MAX_CONFIGURATIONS:
                    raise GcalInputError(f"{where}: more than {MAX_CONFIGURATIONS} configurations")
    except StopIteration:
        raise GcalInputError(f"{where}: empty file") from None
    except csv.Error as exc:
        raise GcalInputError(f"{where} line {reader.line_num}: not valid CSV ({exc})") from None
    missing = [c for c in q_cols if c not in header]
    if missing:
        raise GcalInputError(f"{where}: missing column {', '.join(repr(c) for c in missing)} "
                             f"(leg readings q1…q{n_legs} are required)")
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise GcalInputError(f"{where}: duplicate column {', '.join(repr(c) for c in dupes)}")
    known = set(q_cols + POSITION_COLUMNS + ORIENTATION_COLUMNS + ALPHA_COLUMNS + LOCK_COLUMNS + encoder_cols)
    for j, h in enumerate(header):
        if h == "":
            raise GcalInputError(f"{where}: column {j + 1} has an empty header")
        if h not in known and _LOOKS_KNOWN.fullmatch(h):
            raise GcalInputError(f"{where}: column {h!r} names no measurement of this robot (legs 1…{n_legs}: "
                                 f"q1…q{n_legs}, theta1_<i>/theta2_<i>, alpha1/alpha2, px py pz, qw qx qy qz; "
                                 "names are exact and lower case)")
    if not rows:
        raise GcalInputError(f"{where}: no configurations")
    col = {h: j for j, h in enumerate(header)}
    n = len(rows)
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise GcalInputError(f"{where} row {i + 1}: {len(r)} cells, header has {len(header)}")

    def numbers(names, required=False):
        out = np.full((n, len(names)), np.nan)
        for j, name in enumerate(names):
            if name not in col:
                continue
            bound = angle_bounds.get(name, MAX_LENGTH)
            unit = "rad" if name in angle_bounds else "m"
            for i, r in enumerate(rows):
                cell = r[col[name]].strip()
                if cell == "":
                    if required:
                        raise GcalInputError(f"{where} row {i + 1}: empty {name!r}; leg readings are required on every row")
                    continue
                if _NOT_FINITE.fullmatch(cell):
                    raise GcalInputError(f"{where} row {i + 1}: {name!r} is {cell!r}; measurements must be finite "
                                         "(leave the cell empty for 'not measured')")
                if not _NUMBER.fullmatch(cell):
                    raise GcalInputError(f"{where} row {i + 1}: {name!r} is not a number: {_cell(cell)}")
                value = float(cell)
                if not abs(value) <= bound:
                    raise GcalInputError(f"{where} row {i + 1}: {name!r} is {_cell(cell)} {unit}; no robot gives "
                                         f"that (expected within ±{bound:.4g} {unit})")
                out[i, j] = value
        return out

    def all_or_none(values, names):
        part = np.isfinite(values).any(axis=1) & ~np.isfinite(values).all(axis=1)
        if part.any():
            i = int(np.flatnonzero(part)[0])
            raise GcalInputError(f"{where} row {i + 1}: {', '.join(names)} must be given together")

    q = numbers(q_cols, required=True)
    position = numbers(POSITION_COLUMNS)
    orientation = numbers(ORIENTATION_COLUMNS)
    alpha = numbers(ALPHA_COLUMNS)
    for values, names in ((position, POSITION_COLUMNS), (orientation, ORIENTATION_COLUMNS), (alpha, ALPHA_COLUMNS)):
        all_or_none(values, names)
    lonely = np.isfinite(orientation).all(axis=1) & ~np.isfinite(position).all(axis=1)
    if lonely.any():
        raise GcalInputError(f"{where} row {int(np.flatnonzero(lonely)[0]) + 1}: an orientation needs px, py, pz too")
    norms = np.linalg.norm(orientation, axis=1)
    bad = np.isfinite(norms) & (np.abs(norms - 1.0) > 1e-6)
    if bad.any():
        raise GcalInputError(f"{where} row {int(np.flatnonzero(bad)[0]) + 1}: quaternion qw, qx, qy, qz is not unit "
                             f"(norm {norms[bad][0]:.6g})")
    encoders = numbers(encoder_cols).reshape(n, n_legs, 2)
    lock = tuple(r[col["lock"]].strip() if "lock" in col else "" for r in rows)
    lock_set = np.full(n, -1)
    if ("lock" in col) != ("lock_set" in col):
        raise GcalInputError(f"{where}: columns 'lock' and 'lock_set' must be given together")
    if "lock_set" in col:
        for i, r in enumerate(rows):
            cell = r[col["lock_set"]].strip()
            if cell == "":
                continue
            if not re.fullmatch(r"[0-9]{1,10}", cell) or int(cell) > MAX_LOCK_SET:
                raise GcalInputError(f"{where} row {i + 1}: 'lock_set' must be an integer in 0…{MAX_LOCK_SET}, "
                                     f"got {_cell(cell)}")
            lock_set[i] = int(cell)
        for i, label in enumerate(lock):
            if label:
                try:
                    parse_lock_label(label, n_legs)
                except GcalInputError as exc:
                    raise GcalInputError(f"{where} row {i + 1}: {exc}") from None
    extra = {h: [r[col[h]] for r in rows] for h in header if h not in known}
    campaign = Campaign(q=q, position=position, orientation=orientation, alpha=alpha, encoders=encoders,
                        lock=lock, lock_set=lock_set, extra=extra)
    validate_locks(campaign, where)
    return campaign


def _cell(cell: str) -> str:
    """A cell for a message: quoted, and cut short if long."""
    return repr(cell) if len(cell) <= 40 else repr(cell[:37] + "...") + f" ({len(cell)} characters)"


def campaign_csv(campaign: Campaign) -> str:
    """The campaign as CSV text; only the columns it uses are written."""
    q_cols = q_columns(campaign.n_legs)
    columns = list(campaign.extra) + list(q_cols)
    if campaign.has_position.any():
        columns += POSITION_COLUMNS
    if campaign.has_pose.any():
        columns += ORIENTATION_COLUMNS
    if campaign.has_alpha.any():
        columns += ALPHA_COLUMNS
    if (campaign.lock_set >= 0).any():
        columns += LOCK_COLUMNS
    enc_used = campaign.encoder_mask.any(axis=0)
    columns += [encoder_column(i + 1, j + 1) for i in range(campaign.n_legs) for j in range(2) if enc_used[i, j]]

    def fmt(x):
        return "" if not np.isfinite(x) else repr(float(x))

    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    for k in range(campaign.n):
        row = []
        for c in columns:
            if c in campaign.extra:
                row.append(campaign.extra[c][k])
            elif c in q_cols:
                row.append(fmt(campaign.q[k, q_cols.index(c)]))
            elif c in POSITION_COLUMNS:
                row.append(fmt(campaign.position[k, POSITION_COLUMNS.index(c)]))
            elif c in ORIENTATION_COLUMNS:
                row.append(fmt(campaign.orientation[k, ORIENTATION_COLUMNS.index(c)]))
            elif c in ALPHA_COLUMNS:
                row.append(fmt(campaign.alpha[k, ALPHA_COLUMNS.index(c)]))
            elif c == "lock":
                row.append(campaign.lock[k])
            elif c == "lock_set":
                row.append("" if campaign.lock_set[k] < 0 else str(campaign.lock_set[k]))
            else:
                j, i = int(c[5]), int(c[7:])   # theta<j>_<i>
                row.append(fmt(campaign.encoders[k, i - 1, j - 1]))
        writer.writerow(row)
    return out.getvalue()


def write_campaign(campaign: Campaign, path: str | Path) -> None:
    atomic_write_text(path, campaign_csv(campaign), flag="campaign file")
