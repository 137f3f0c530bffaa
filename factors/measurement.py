"""What a measurement type declares: :class:`Measurement`, the base of every entry of the registry.

A measurement type is one module of ``gcal.factors``: its prediction and
residual functions with analytic Jacobians, its ``gtsam.CustomFactor``, and
one :class:`Measurement` instance that tells the rest of gcal everything it
needs (CSV columns and their bounds, rows, noise keys, method ids, labels,
simulation). :mod:`gcal.factors.registry` lists them.

The methods take the calibration problem and state by duck typing (this
layer may not import :mod:`gcal.estimation.graph`): ``problem`` has ``campaign``,
``layout``, ``noise``, ``robot``, ``frame_origin`` and ``lock_sets``;
``state`` has ``world_R_ee (n, 3, 3)``, ``world_t_ee (n, 3)``, ``g (P,)``,
``lock_theta`` and ``lock_R``.
"""
from abc import ABC, abstractmethod
from dataclasses import dataclass

import gtsam
import numpy as np


@dataclass(frozen=True)
class NoiseKey:
    """One key of ``--noise``: a standard deviation shared by the rows that name it."""

    name: str        # e.g. "position"
    default: float   # σ, in ``unit``
    unit: str        # "m" or "rad"
    meaning: str     # one line for docs and help


@dataclass(frozen=True)
class Parameter:
    """An extra unknown of the geometry that a measurement type brings (e.g. a ball bar's pivot)."""

    name: str        # as in the parameter layout, e.g. "bar_xA"
    unit: str        # "m" or "rad"
    meaning: str


@dataclass
class Block:
    """Residuals of one measurement type at the configurations ``rows``.

    The geometry Jacobian is kept dense, ``geom (n_b, m, P)``, or compact: with
    ``geom_cols (m, k)`` the geometry column of each of a row's ``k`` non-zeros,
    ``geom (n_b, m, k)`` holds their values (a leg's row touches its own 7 or so
    of ``P`` columns). The methods below read either form; :attr:`H_geom` is the
    dense array, built on demand, for the consumers that are not in the LM loop.
    """

    kind: str                  # the measurement type's name (:attr:`Measurement.name`)
    rows: np.ndarray           # (n_b,) configuration indices
    error: np.ndarray          # (n_b, m) unwhitened error
    H_pose: np.ndarray         # (n_b, m, 6)
    geom: np.ndarray           # (n_b, m, P) dense, or (n_b, m, k) the values at geom_cols
    sigma: float               # noise standard deviation of every row (NaN when the rows differ, see row_sigmas)
    lock: int = -1             # lock set id (kind "lock"), else -1
    H_lock: np.ndarray | None = None   # (n_b, m, d) for kind "lock"
    geometry: bool = True      # False: the geometry Jacobian is zero (a measurement of the pose alone)
    sigmas: np.ndarray | None = None   # (n_b, m) σ of each residual from the campaign's σ columns; None: all from noise
    geom_cols: np.ndarray | None = None   # (m, k) int: the geometry columns of geom; None: geom is dense
    n_geom: int = 0            # P, when compact
    partner: np.ndarray | None = None     # (n_b,) a second configuration of each row (kind "distance"), else None
    H_partner: np.ndarray | None = None   # (n_b, m, 6) the Jacobian by the partner's pose

    @property
    def compact(self) -> bool:
        return self.geom_cols is not None

    @property
    def H_geom(self) -> np.ndarray:
        """The dense geometry Jacobian ``(n_b, m, P)``; when compact, a new read-only array (write into :attr:`geom`)."""
        if not self.compact:
            return self.geom
        dense = self.geom_free(np.arange(self.n_geom))
        dense.flags.writeable = False
        return dense

    def _slots(self, free):
        """``(row, slot, place)`` of the non-zeros whose column is in ``free``, ``place`` its index there."""
        at = np.full(self.n_geom, -1)
        at[np.asarray(free, dtype=int)] = np.arange(len(free))
        place = at[self.geom_cols]
        row, slot = np.nonzero(place >= 0)
        return row, slot, place[row, slot]

    def geom_free(self, free, rows=None) -> np.ndarray:
        """The geometry Jacobian ``(n_b, m, len(free))`` at the columns ``free`` (of the block's ``rows`` index)."""
        values = self.geom if rows is None else self.geom[rows]
        if not self.compact:
            return values[..., free]
        out = np.zeros(values.shape[:2] + (len(free),))
        row, slot, place = self._slots(free)
        if np.unique(row * len(free) + place).size == row.size:     # a column at most once per row
            out[:, row, place] = values[:, row, slot]
        else:                                                        # repeated columns add up
            np.add.at(out, (slice(None), row, place), values[:, row, slot])
        return out

    def whiten_geom_into(self, out, scale, rows, free, runs) -> None:
        """``geom[rows]`` at the columns ``free`` times ``scale (n, m, 1)`` into ``out (n, m, len(free))``.

        ``runs``: ``free`` as runs of consecutive columns ``(first, stop, at)`` (the dense form copies by run).
        """
        values = self.geom[rows]
        if not self.compact:
            for first, stop, at in runs:
                np.multiply(values[..., first:stop], scale, out=out[..., at:at + stop - first])
            return
        # Each leg's values times a 0/1 matrix that places them: one BLAS product per row of the block
        # (a gather and a scatter by index cost ten times more); with one 1 per product it is exact.
        row, slot, place = self._slots(free)
        spread = np.zeros(self.geom_cols.shape + (len(free),))
        spread[row, slot, place] = 1.0
        placed = np.matmul(np.swapaxes(values * scale, 0, 1), spread)
        out[:] = np.swapaxes(placed, 0, 1)

    def geom_finite(self) -> bool:
        return bool(np.isfinite(self.geom).all())

    def geom_gradient(self, r, s):
        """``(Jᵀr, Σ J²)`` per geometry column ``(P,)`` of the whitened rows: ``r`` whitened errors, ``s`` the scale."""
        if not self.compact:
            H = self.geom.reshape(-1, self.geom.shape[-1])
            return H.T @ (r * s).ravel(), (H * H).T @ (s * s).ravel()
        cols = np.broadcast_to(self.geom_cols, self.geom.shape).ravel()
        g = np.bincount(cols, (self.geom * (r * s)[..., None]).ravel(), self.n_geom)
        c = np.bincount(cols, (self.geom**2 * (s * s)[..., None]).ravel(), self.n_geom)
        return g, c


@dataclass(frozen=True)
class Measurement(ABC):
    """Everything about one measurement type. Subclasses fill in the behaviour.

    Campaign storage: the values of :attr:`columns` are the ``(n, k)`` array
    ``campaign.measurements[field]`` (NaN = not measured); a type without a
    field of its own (``field=None``) reads other columns.
    """

    name: str                        # residual type, Block.kind and key of the residual summary, e.g. "position"
    field: str | None                # key of Campaign.measurements holding its columns, e.g. "position"
    columns: tuple[str, ...]         # CSV columns (six-leg robot; see csv_columns), e.g. ("px", "py", "pz")
    units: str                       # unit of the columns: "m" or "rad"
    bound: float                     # |value| a CSV cell may have, in ``units`` (larger: refused as garbage)
    noise: tuple[NoiseKey, ...]      # the --noise keys this type introduces
    methods: tuple[tuple[str, str], ...]   # method ids it serves with their paper section, e.g. (("position", "4.2"),)
    label: str                       # what plots and reports call its residuals, e.g. "inclinometer angles"
    display_units: str               # e.g. "µm"
    display_scale: float             # value in display units = scale × value in ``units``
    column_rank: int                 # place of its columns in a written CSV, and the order simulation draws noise
    parameters: tuple[Parameter, ...] = ()   # extra unknowns of the geometry it always brings (in priority order)
    robot_table: str | None = None   # robot-file table holding the nominal values of its unknowns
    robot_keys: tuple[str, ...] = ()   # top-level robot-file keys holding them instead (e.g. "gamma")
    over_two_poses: bool = False     # a row ties two configurations (Block.partner): a distance

    # --- campaign --------------------------------------------------------------------------------

    def csv_columns(self, n_legs: int) -> tuple[str, ...]:
        """The CSV columns of a robot with ``n_legs`` legs (most types: :attr:`columns`)."""
        return self.columns

    def column_bound(self, column: str) -> float:
        """``|value|`` allowed in ``column``, in :attr:`units`."""
        return self.bound

    def check_values(self, values: np.ndarray, where: str) -> None:
        """Refuse (GcalInputError naming ``where``, the row and column) values this type cannot have; most: none."""

    def check_given(self, values: np.ndarray, given: tuple[str, ...], where: str) -> None:
        """Refuse a file whose columns ``given`` (of :meth:`csv_columns`) with ``values`` make no campaign; most: any."""

    def row_mask(self, campaign) -> np.ndarray:
        """``(n,)`` bool: the configurations that carry this measurement."""
        return np.all(np.isfinite(campaign.measurements[self.field]), axis=1)

    def subset(self, values: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Its ``values`` at the configurations ``rows`` of a campaign (most types: those rows)."""
        return values[rows]

    def present(self, campaign) -> bool:
        """True when any configuration of ``campaign`` carries it."""
        return bool(self.row_mask(campaign).any())

    def equations(self, campaign) -> np.ndarray:
        """``(n,)`` scalar equations this type adds at each configuration."""
        return self.row_mask(campaign) * len(self.columns)

    def equations_per_configuration(self, spec) -> float:
        """Scalar equations one configuration measured by method ``spec`` adds (legs exact, the paper's way)."""
        return len(self.columns)

    def counts(self, campaign) -> dict[str, int]:
        """``{residual summary name: scalar equations}`` of the whole campaign."""
        return {self.name: int(self.equations(campaign).sum())}

    def column_groups(self, n_legs: int) -> tuple[tuple[str, ...], ...]:
        """The columns a row gives together or leaves empty together (most types: all of them)."""
        return (self.csv_columns(n_legs),)

    def column_hint(self, n_legs: int) -> str:
        """Its columns, as an error message lists them."""
        return " ".join(self.csv_columns(n_legs))

    def describe(self, campaign) -> str | None:
        """The method the campaign's columns of this type say, e.g. ``"position"``; None when absent."""
        return self.methods[0][0] if self.methods and self.present(campaign) else None

    def noise_key(self) -> str | None:
        """The one ``--noise`` key of all its rows (None when its rows use several)."""
        return self.noise[0].name if self.noise else None

    def row_sigmas(self, noise, m: int) -> np.ndarray:
        """``(m,)`` standard deviation of each residual row."""
        return np.full(m, getattr(noise, self.noise_key()))

    def sigma_columns(self, n_legs: int) -> tuple[str, ...]:
        """The campaign's σ column of each residual row (most types: ``sigma_`` and the value's column)."""
        return tuple("sigma_" + c for c in self.csv_columns(n_legs))

    def block_sigmas(self, problem, rows: np.ndarray, columns=None) -> np.ndarray | None:
        """``(n_b, m)`` σ of the residuals at ``rows``: the campaign's σ columns where given, else the noise's.

        ``columns``: the σ column of each residual row (default :meth:`sigma_columns`).
        None when the campaign gives none of them: every row then has :meth:`row_sigmas`.
        """
        c = problem.campaign
        names = self.sigma_columns(c.n_legs) if columns is None else tuple(columns)
        if not any(name in c.sigmas for name in names):
            return None
        out = np.tile(self.row_sigmas(problem.noise, len(names)), (len(rows), 1))
        for j, name in enumerate(names):
            if name in c.sigmas:
                given = c.sigmas[name][rows]
                out[:, j] = np.where(np.isfinite(given), given, out[:, j])
        return out

    def factor_sigmas(self, problem, rows: np.ndarray, columns=None) -> np.ndarray:
        """``(n_b, m)`` σ of the factors at ``rows``, as :meth:`block_sigmas` but never None."""
        c = problem.campaign
        m = len(self.sigma_columns(c.n_legs) if columns is None else columns)
        given = self.block_sigmas(problem, rows, columns)
        return np.tile(self.row_sigmas(problem.noise, m), (len(rows), 1)) if given is None else given

    def summary(self, block: Block):
        """``[(name, (n_b, m') error)]`` for the residual RMS summary: by default the whole block."""
        return [(self.name, block.error)]

    def displays(self) -> list[tuple[str, str, str, float]]:
        """``[(summary name, label, display units, scale)]`` of the names :meth:`summary` gives that are its own."""
        return [(self.name, self.label, self.display_units, self.display_scale)]

    # --- parameters --------------------------------------------------------------------------------

    def layout_names(self) -> tuple[str, ...]:
        """Names of :attr:`parameters`, as added to the parameter layout."""
        return tuple(p.name for p in self.parameters)

    def spec_names(self, spec) -> tuple[str, ...]:
        """The unknowns a layout for the method ``spec`` (a :class:`gcal.io.methods.MethodSpec`) holds for it.

        Most types: :attr:`parameters`. A type with unknowns estimated only on
        request (the encoders' zero offsets) reads the request from ``spec``.
        """
        return self.layout_names()

    def campaign_names(self, campaign, optional: bool = False) -> tuple[str, ...]:
        """The unknowns a calibration of ``campaign`` estimates for this type (none when it is absent).

        ``optional``: also those estimated only on request (``--encoder-offsets``).
        """
        return self.layout_names() if self.present(campaign) else ()

    def nominal_parameters(self, base: np.ndarray, platform: np.ndarray) -> dict:
        """``{name: value}`` of every unknown it can bring, when the robot file does not give them."""
        return {}

    def values(self, robot) -> dict:
        """``{name: value}`` of its unknowns for ``robot``: the robot's own (``robot.measured``), else nominal."""
        nominal = self.nominal_parameters(robot.base, robot.platform)
        return nominal | {k: v for k, v in robot.measured.items() if k in nominal}

    def read_robot_keys(self, data: dict, n_legs: int) -> dict:
        """``{name: value}`` from the robot file's top-level :attr:`robot_keys` that ``data`` has; GcalInputError."""
        return {}

    def robot_keys_toml(self, values: dict, n_legs: int) -> list[str]:
        """``key = value`` lines of :attr:`robot_keys` for ``values``: only those that differ from nominal."""
        return []

    def read_robot_table(self, table, where: str) -> dict:
        """``{name: value}`` from the robot file's :attr:`robot_table`; raises ``GcalInputError``."""
        return {}

    def robot_table_toml(self, values: dict) -> str:
        """The TOML table of :attr:`robot_table` for ``values`` (``{name: value}``)."""
        return ""

    # --- estimation ----------------------------------------------------------------------------------

    def blocks(self, problem, state) -> list[Block]:
        """Batched residuals and Jacobians of every configuration that carries it: one :class:`Block`.

        Types whose rows differ in shape (encoder angles, lock sets) return several.
        """
        rows = np.flatnonzero(self.row_mask(problem.campaign))
        if not rows.size:
            return []
        key = self.noise_key()
        sigma = getattr(problem.noise, key) if key else np.nan
        return [Block(self.name, rows, *self.residual(problem, state, rows), sigma,
                      geometry=self.touches_geometry(problem.layout), sigmas=self.block_sigmas(problem, rows))]

    def errors(self, problem, state) -> list[np.ndarray]:
        """The ``error`` of each of :meth:`blocks`, in the same order, without their Jacobians.

        For evaluations that need the cost only. A type whose Jacobians cost
        much more than its errors (the leg readings and the encoder angles: a
        dense row of ``H_geom`` each) computes them alone; the others take them
        from :meth:`blocks`.
        """
        return [b.error for b in self.blocks(problem, state)]

    def residual(self, problem, state, rows: np.ndarray):
        """``(error (n_b, m), H_pose (n_b, m, 6), H_geom (n_b, m, P))`` at the configurations ``rows``.

        Used by the default :meth:`blocks`; a type that overrides :meth:`blocks` (its rows differ in shape)
        need not define it.
        """
        raise TypeError(f"measurement type {self.name!r} makes its blocks itself (Measurement.blocks), "
                        "not from one residual")

    def touches_geometry(self, layout) -> bool:
        """False when ``H_geom`` is zero for this layout (the whitening then skips it)."""
        return True

    @abstractmethod
    def factors(self, problem) -> list:
        """The reference ``gtsam.CustomFactor`` s, one per configuration (or lock set row)."""

    # --- simulation ------------------------------------------------------------------------------------

    def fills(self, spec) -> bool:
        """True when method ``spec`` (a :class:`gcal.io.methods.MethodSpec`) measures this type's columns."""
        return spec.method in {m for m, _ in self.methods}

    def spec_mask(self, spec, n: int, n_legs: int) -> np.ndarray:
        """``(n, k)`` bool: the columns method ``spec`` measures at each of ``n`` configurations."""
        return np.full((n, len(self.csv_columns(n_legs))), self.fills(spec))

    def simulate(self, robot, world_R_ee, world_t_ee, which, rng=None, noise=None, frames=None,
                 spec=None) -> np.ndarray:
        """``(n, k)`` readings at the given true poses of ``robot`` where ``which`` ``(n, k)`` is True, NaN elsewhere.

        With ``noise`` (and ``rng``) the readings get the noise of its keys.
        ``frames``: positions and poses as an instrument in its own frame
        measures them. ``spec``: the method measured, when there is one. Only the types with columns of
        their own (:attr:`field`) are simulated this way.
        """
        raise TypeError(f"measurement type {self.name!r} has no columns of its own to simulate")


def add_noise(x, rng, noise, key: str):
    """``x`` plus ``N(0, σ)`` with ``σ`` the ``key`` field of ``noise`` (``x`` itself without noise)."""
    return x if noise is None else x + rng.normal(0.0, getattr(noise, key), np.shape(x))


def fill(which: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` where ``which``, NaN elsewhere (both ``(n, k)``)."""
    return np.where(which, values, np.nan)


CHUNK = 1024   # configurations evaluated together: their arrays stay in cache


def in_chunks(fn, *arrays):
    """``fn(*arrays)``, evaluated :data:`CHUNK` rows at a time: the same arrays, computed in cache."""
    n = len(arrays[0])
    if n <= CHUNK:
        return fn(*arrays)
    out = None
    for k0 in range(0, n, CHUNK):
        k = slice(k0, min(n, k0 + CHUNK))
        part = fn(*(a[k] for a in arrays))
        if out is None:
            out = [np.empty((n,) + p.shape[1:], dtype=p.dtype) for p in part]
        for o, p in zip(out, part):
            o[k] = p
    return tuple(out)


def diagonal(sigmas):
    """A GTSAM diagonal noise model of the standard deviations ``sigmas``."""
    return gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, dtype=float))
