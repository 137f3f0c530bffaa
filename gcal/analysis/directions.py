"""The physical combinations a delta's measurements do not see (docs/model.md, "What a delta's measurements identify").

identify's QR names which columns are dropped; this module says what the
dropped space *is*. The weak space is spanned by the right singular vectors
of the observation matrix ``W`` (columns of unit norm) with the ``P − rank``
smallest singular values, as many as identify drops. Each candidate of a
dictionary built from the robot's nominal geometry (a rod moved as a whole,
a carriage joint traded along its rail against the offset, the effector
turned about the tool point, …) is a set of parameter directions; it is
*invisible* when its directions lie in the weak space, that is when the
largest sine of the principal angles between them and the weak space
(``residual``) is at most :data:`NAME_TOLERANCE`. What the invisible
candidates do not span is reported as ``unnamed_dimension``.

Only robots whose legs come two per actuator (the deltas) are named: for
the other architectures the non-identifiable sets are the paper's.
"""
from dataclasses import dataclass

import numpy as np

from gcal.estimation.identifiability import ZERO_COLUMN
from gcal.factors.registry import nominal_values

# A candidate is invisible when the largest sine of its principal angles to the weak space is at most this. On
# an exact delta the invisible ones come out at rounding (1e-12 and below) and the visible ones above 1e-3.
NAME_TOLERANCE = 1e-6
CARRIAGES = "abc"


@dataclass(frozen=True)
class Direction:
    """One named physical combination."""

    name: str           # what moves, in words
    dimension: int      # number of independent parameter directions it stands for
    residual: float     # largest sine of the principal angles between them and the weak space

    def to_json(self) -> dict:
        return {"name": self.name, "dimension": self.dimension, "residual": self.residual}


@dataclass(frozen=True)
class NamedDirections:
    """The weak space of a delta's identify, in physical terms."""

    weak_dimension: int               # P − rank: directions identify does not count
    invisible: tuple[Direction, ...]  # candidates within NAME_TOLERANCE of the weak space
    named_dimension: int              # dimension of the part of the weak space they span
    tolerance: float                  # NAME_TOLERANCE

    @property
    def unnamed_dimension(self) -> int:
        return self.weak_dimension - self.named_dimension

    def to_json(self) -> dict:
        return {"invisible": [d.to_json() for d in self.invisible], "named_dimension": self.named_dimension,
                "unnamed_dimension": self.unnamed_dimension, "name_tolerance": self.tolerance}


def _rod(i: int) -> str:
    """Leg ``i`` (1-based) of a delta: rod ``j`` of carriage ``c`` is leg ``2c + j``."""
    return f"rod {CARRIAGES[(i - 1) // 2]}{(i - 1) % 2 + 1}"


def _cross(axis: int, p) -> np.ndarray:
    return np.cross(np.eye(3)[axis], p)


def candidates(values: dict, n_legs: int, order=()) -> list[tuple[str, list[dict]]]:
    """The dictionary: ``[(name, [ {parameter: coefficient}, … ]), …]`` from the nominal ``values`` by name.

    A candidate whose parameters are not all in ``values`` is left out (a
    rotary delta has no rails); the probe and the bed count only when in ``order`` (the analysed parameters).
    """
    legs = range(1, n_legs + 1)
    order = set(order) or set(values)
    A = {i: np.array([values[f"{c}A{i}"] for c in "xyz"]) for i in legs}
    B = {i: np.array([values[f"{c}B{i}"] for c in "xyz"]) for i in legs}
    joint = "carriage joint" if "tx1" in values else "crank joint"      # a linear delta has rails
    out = [(f"{_rod(i)} moved as a whole ({joint} and effector joint together)",
            [{f"{c}A{i}": 1.0, f"{c}B{i}": 1.0} for c in "xyz"]) for i in legs]
    if all(f"tx{i}" in values and f"qoff{i}" in values for i in legs):
        for i in legs:      # A(q) = A0 + (q + offset)·u: A0 along u against the offset leaves A(q) alone
            u = np.array([values[f"tx{i}"], values[f"ty{i}"], -1.0])
            u /= np.linalg.norm(u)
            out.append((f"{_rod(i)}: carriage joint along its rail against qoff{i}",
                        [{f"xA{i}": u[0], f"yA{i}": u[1], f"zA{i}": u[2], f"qoff{i}": -1.0}]))
    probe = np.array([values.get(f"probe_o{c}", 0.0) for c in "xyz"])
    turn = []
    for axis in range(3):   # the effector's joints (and probe) turned one way, its pose the other: the tool stays
        d = {f"{c}B{i}": v for i in legs for c, v in zip("xyz", _cross(axis, B[i]))}
        if "probe_ox" in order:
            d |= {f"probe_o{c}": v for c, v in zip("xyz", _cross(axis, probe))}
        turn.append(d)
    joints = "its joints and the probe offset" if "probe_ox" in order else "its joints"
    out.append((f"effector turned about the tool point ({joints} turned, its pose turned back)", turn))
    if "bed_z" in order:
        out += _bed_candidates(values, legs, A)
    return out


def _bed_candidates(values: dict, legs, A) -> list[tuple[str, list[dict]]]:
    """What a height above the bed (z = bed_z + bed_tx·x + bed_ty·y) cannot tell from the robot."""
    out = [("probe offset across a level effector (probe_ox, probe_oy)", [{"probe_ox": 1.0}, {"probe_oy": 1.0}]),
           ("bed height against the probe's z offset", [{"bed_z": 1.0, "probe_oz": 1.0}]),
           ("bed height against the carriage offsets (every carriage lower, the bed with it)",
            [{"bed_z": -1.0} | {f"qoff{i}": 1.0 for i in legs if f"qoff{i}" in values}]),
           ("robot moved across the bed (x, y)", [{f"xA{i}": 1.0 for i in legs}, {f"yA{i}": 1.0 for i in legs}])]
    turned = []
    for axis in range(3):   # the base's points and rails turned with the bed plane: every height stays
        d = {f"{c}A{i}": v for i in legs for c, v in zip("xyz", _cross(axis, A[i]))}
        for i in (legs if "tx1" in values else ()):
            du = _cross(axis, np.array([values[f"tx{i}"], values[f"ty{i}"], -1.0]))
            d |= {f"tx{i}": du[0], f"ty{i}": du[1]}
        if axis < 2:        # the plane turned about the x (y) axis through the origin
            d |= {"bed_ty": 1.0} if axis == 0 else {"bed_tx": -1.0}
        turned.append(d)
    out.append(("robot turned with the bed (about x, y and the bed normal)", turned))
    return out


def direction_matrix(vectors: list[dict], names) -> np.ndarray:
    """A candidate's ``{parameter: coefficient}`` directions as columns ``(len(names), len(vectors))``."""
    names = list(names)
    X = np.zeros((len(names), len(vectors)))
    for k, v in enumerate(vectors):
        for p, c in v.items():
            X[names.index(p), k] = c
    return X


def nominal_by_name(robot) -> dict:
    """``{name: nominal value}`` of the robot's geometry and of every measurement type's unknowns."""
    layout = robot.layout()
    return nominal_values(robot) | dict(zip(layout.names, robot.vector(layout)))


def name_directions(ident, robot) -> NamedDirections | None:
    """The weak space of ``ident`` (an :class:`~gcal.estimation.identifiability.Identifiability`) named
    against :func:`candidates` of ``robot``'s nominal geometry; None unless the robot is a delta."""
    if robot.leg_type.rods_per_actuator != 2:
        return None
    order = list(ident.priority_order)
    norms = np.linalg.norm(ident.W, axis=0)
    scale = np.where(norms > ZERO_COLUMN * norms.max(), norms, 0.0)
    Wn = ident.W / np.where(scale > 0, scale, 1.0) * (scale > 0)
    weak = len(order) - ident.rank
    _, _, Vt = np.linalg.svd(Wn)
    N = Vt[len(order) - weak:].T                                   # (P, weak): the weak space, scaled coordinates
    unit = np.where(scale > 0, scale, norms.max())                 # a rounding column keeps its own axis
    values = nominal_by_name(robot)
    found, named = [], []
    for name, vectors in candidates(values, robot.n_legs, order):
        if any(p not in order for v in vectors for p in v):
            continue
        Q = np.linalg.qr(unit[:, None] * direction_matrix(vectors, order))[0]
        residual = float(np.linalg.norm(Q - N @ (N.T @ Q), 2)) if weak else 1.0
        if residual <= NAME_TOLERANCE:
            found.append(Direction(name, len(vectors), residual))
            named.append(N.T @ Q)
    s = np.linalg.svd(np.hstack(named), compute_uv=False) if named else np.zeros(0)
    return NamedDirections(weak, tuple(found), int(np.sum(s > NAME_TOLERANCE ** 0.5)), NAME_TOLERANCE)
