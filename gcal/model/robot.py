"""The robot description (docs/model.md): its legs of a registered type and the unknowns its sensors bring.

A :class:`Robot` holds the nominal or calibrated geometry; its file is read
and written by :mod:`gcal.io.robot_file` (docs/files.md). The built-in
:data:`TABLE_1` is the robot of the paper's Table 1.
"""
import math
from dataclasses import dataclass, field, replace

import numpy as np

from gcal.errors import GcalInputError
from gcal.model.parameters import Layout, MAX_LEGS, MIN_LEGS
from gcal.model.legs import leg_type


@dataclass(frozen=True)
class Robot:
    """Geometry of a Stewart-Gough robot with ``n ≥ 6`` legs (``n`` = rows of ``base``). Metres and radians."""

    name: str                    # free text, shown in reports and plot titles
    base: np.ndarray             # (n, 3) U-joint centres A_i in F_-1
    platform: np.ndarray         # (n, 3) S-joint centres B_i in F_E
    offsets: np.ndarray          # (n,) offsets qoff_i of the readings: s_i = q_i + qoff_i
    leg_length: tuple[float, float]  # reachable [min, max] of s_i: the leg length l_i of a ups leg, the
    # carriage position of a pus, the crank angle of a rus (the file's 'leg_length' or 'stroke')
    measured: dict = field(default_factory=dict)
    # {name: value} of the unknowns measurement types declare (the inclinometers' gamma, the encoders' zero
    # offsets t<j>off<i>, a ball bar's pivots, …), from the robot file or a calibration; a name left out
    # takes the type's nominal value (Measurement.nominal_parameters, gcal.factors.registry.nominal_values)
    architecture: str = "ups"    # the legs' type (gcal.model.legs)
    leg_parameters: np.ndarray | None = None   # (n, k) the leg type's own parameters (LegType.extra order)

    def __post_init__(self):
        n = np.shape(self.base)[0] if np.ndim(self.base) == 2 else -1
        if not MIN_LEGS <= n <= MAX_LEGS:
            raise GcalInputError(f"robot 'base' must have shape (n, 3) with {MIN_LEGS} <= n <= {MAX_LEGS} "
                                 f"(one row per leg), got {np.shape(self.base)}")
        k = len(leg_type(self.architecture).extra)
        if self.leg_parameters is None:
            if k:
                raise GcalInputError(f"a robot of architecture {self.architecture!r} needs its leg parameters")
            object.__setattr__(self, "leg_parameters", np.zeros((n, 0)))
        for attr, shape in (("base", (n, 3)), ("platform", (n, 3)), ("offsets", (n,)),
                            ("leg_parameters", (n, k))):
            value = np.array(getattr(self, attr), dtype=float)
            if value.shape != shape:
                raise GcalInputError(f"robot {attr!r} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise GcalInputError(f"robot {attr!r} contains a non-finite value")
            value.setflags(write=False)
            object.__setattr__(self, attr, value)
        lo_hi = tuple(float(x) for x in np.ravel(self.leg_length))
        key, low = self.leg_type.range_key, (0 if self.architecture == "ups" else -math.inf)
        if len(lo_hi) != 2 or not all(math.isfinite(x) for x in lo_hi) or not (low < lo_hi[0] < lo_hi[1]):
            raise GcalInputError(f"robot {key!r} must be [min, max] with {'0 < ' if low == 0 else ''}min < max, "
                                 f"got {np.ravel(self.leg_length).tolist()!r}")
        object.__setattr__(self, "leg_length", lo_hi)
        measured = {str(k): float(v) for k, v in dict(self.measured).items()}
        bad = [k for k, v in measured.items() if not math.isfinite(v)]
        if bad:
            raise GcalInputError(f"robot {bad[0]!r} must be finite")
        object.__setattr__(self, "measured", measured)

    @property
    def leg_type(self):
        """The :class:`gcal.model.legs.LegType` of every leg."""
        return leg_type(self.architecture)

    @property
    def n_legs(self) -> int:
        """Number of legs ``n`` (6 for the paper's robot)."""
        return self.base.shape[0]

    def layout(self, **options) -> Layout:
        """A :class:`Layout` for this robot's legs; ``options`` are its other fields (``measured=…``, …)."""
        return Layout(n_legs=self.n_legs, architecture=self.architecture, **options)

    def vector(self, layout: Layout, nominal: dict | None = None) -> np.ndarray:
        """Parameter vector in ``layout.names`` order (instrument and target frame charts at 0).

        The layout's measurement-type unknowns (``layout.measured``) take the
        robot's :attr:`measured` values, else ``nominal`` ``{name: value}``
        (:func:`gcal.factors.registry.nominal_values` gives every type's).
        """
        self._check_layout(layout)
        g = np.zeros(layout.size)
        n = self.n_legs
        g[:3 * n], g[3 * n:6 * n], g[6 * n:7 * n] = self.base.ravel(), self.platform.ravel(), self.offsets
        g[7 * n:layout.geometry_size] = self.leg_parameters.T.ravel()
        values = (nominal or {}) | self.measured
        for name in layout.measured:
            if name not in values:
                raise GcalInputError(f"robot {self.name!r} has no value of {name!r} and none was given as its "
                                     "nominal value")
            g[layout.index(name)] = values[name]
        return g

    def _check_layout(self, layout: Layout) -> None:
        if layout.n_legs != self.n_legs:
            raise GcalInputError(f"the parameter layout is for {layout.n_legs} legs, robot {self.name!r} "
                                 f"has {self.n_legs}")
        if layout.architecture != self.architecture:
            raise GcalInputError(f"the parameter layout is for {layout.architecture!r} legs, robot {self.name!r} "
                                 f"has {self.architecture!r} legs")

    def with_vector(self, layout: Layout, g: np.ndarray, name: str | None = None) -> "Robot":
        """A copy with the parameters of ``layout`` taken from ``g``."""
        self._check_layout(layout)
        g = np.asarray(g, dtype=float)
        return replace(
            self,
            name=self.name if name is None else name,
            base=layout.base_points(g).copy(),
            platform=layout.platform_points(g).copy(),
            offsets=layout.offsets(g).copy(),
            leg_parameters=layout.leg_parameters(g).copy(),
            measured=self.measured | {p: float(g[layout.index(p)]) for p in layout.measured},
        )


TABLE_1 = Robot(
    name="paper-table-1",
    base=np.array([[0, 0, 0], [0.8426, 0, 0], [0.9382, 0.1654, 0],
                   [0.5168, 0.8952, 0], [0.3258, 0.8952, 0], [-0.0955, 0.1654, 0]]),
    platform=np.array([[0, 0, 0], [0.1042, 0, 0], [0.3340, 0.3980, 0],
                       [0.2819, 0.4883, 0], [-0.1777, 0.4883, 0], [-0.2298, 0.3980, 0]]),
    offsets=np.full(6, 0.85),
    leg_length=(0.86, 1.20),
)
