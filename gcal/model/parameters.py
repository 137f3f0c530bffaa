"""Names, storage layout and QR priority order of the geometry parameters.

A robot with ``n ≥ 6`` legs has ``7n`` geometry parameters (docs/model.md):
``xA1 yA1 zA1 … zAn`` (U-joint centres in ``F_-1``), ``xB1 … zBn`` (S-joint
centres in ``F_E``), ``qoff1 … qoffn``; the paper's robot has ``n = 6`` and 42.
Leg types other than ``ups`` (:mod:`gcal.model.legs`) add their own per-leg
parameters after the offsets, parameter by parameter (``az1 … azn``, ``el1 …``,
``rod1 …``), with ``A_i`` the base-side point of their actuator.
Measurement types add the unknowns they declare (:mod:`gcal.factors.registry`):
``gamma`` (inclinometers), encoder zero offsets ``t1off<i>``/``t2off<i>``, a
ball bar's pivots, …, held by name in :attr:`Layout.measured`. A measurement instrument in its own frame adds the
six coordinates of that frame (``frame_rx … frame_z``) and, for a measured
pose, six of the measured target frame on the platform (``target_rx …
target_z``): local charts around a rigid registration, see :mod:`gcal.estimation.frame`.
The geometry is one GTSAM ``Vector`` variable whose entries are stored in
:attr:`Layout.names` order: the ``3n`` base coordinates, the ``3n`` platform
coordinates, the ``n`` offsets, then the method parameters.
"""
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gcal.errors import GcalInputError
from gcal.model.legs import leg_type

N_LEGS = 6        # legs of the paper's robot: the default of a Layout and of a method
MIN_LEGS = 6      # a pose has six degrees of freedom: fewer legs do not hold the platform
MAX_LEGS = 99     # a sanity bound on a robot file (names such as t1off99 stay short)


@lru_cache(maxsize=None)
def geometry_names(n_legs: int = N_LEGS) -> tuple[str, ...]:
    """``xA1 yA1 zA1 … zAn``, ``xB1 … zBn``, ``qoff1 … qoffn``: the storage order of the geometry."""
    legs = range(1, n_legs + 1)
    return (tuple(f"{c}A{i}" for i in legs for c in "xyz") + tuple(f"{c}B{i}" for i in legs for c in "xyz")
            + tuple(f"qoff{i}" for i in legs))


def frame_names(n_legs: int = N_LEGS) -> tuple[str, ...]:
    """Priority 1: the 12 coordinates that define ``F_0`` and ``F_m`` (joints 1, 2 and n)."""
    return ("xA1", "yA1", "yA2", "zA1", "zA2", f"zA{n_legs}",
            "xB1", "yB1", "yB2", "zB1", "zB2", f"zB{n_legs}")


def base_frame_names(n_legs: int = N_LEGS) -> tuple[str, ...]:
    """The base-frame coordinates an estimated instrument frame absorbs (a rigid motion of the whole robot)."""
    return ("xA1", "yA1", "zA1", "yA2", "zA2", f"zA{n_legs}")


def _priority_2(n_legs: int) -> tuple[str, ...]:
    """``xA2…xAn, yA3…yAn, zA3…zA(n−1)``, then the same for B (``zAn``, ``zBn`` are priority 1)."""
    out = ()
    for point in "AB":
        out += (tuple(f"x{point}{i}" for i in range(2, n_legs + 1)) + tuple(f"y{point}{i}" for i in range(3, n_legs + 1))
                + tuple(f"z{point}{i}" for i in range(3, n_legs)))
    return out


GEOMETRY_NAMES = geometry_names(N_LEGS)          # the 42 names of a six-leg robot
BASE_NAMES, PLATFORM_NAMES, OFFSET_NAMES = GEOMETRY_NAMES[:18], GEOMETRY_NAMES[18:36], GEOMETRY_NAMES[36:]
FRAME_NAMES = frame_names(N_LEGS)
BASE_FRAME_NAMES = base_frame_names(N_LEGS)
# Chart coordinates δ = [ω, v] (rad, m) of the instrument frame and of the measured target frame.
INSTRUMENT_FRAME_NAMES = ("frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y", "frame_z")
TARGET_FRAME_NAMES = ("target_rx", "target_ry", "target_rz", "target_x", "target_y", "target_z")
# A linear drift of the measured points, in the instrument frame's axes: m per hour or m per kelvin.
DRIFT_NAMES = ("drift_x", "drift_y", "drift_z")


def check_leg_count(n_legs, what: str = "number of legs") -> int:
    """``n_legs`` as an int in ``MIN_LEGS…MAX_LEGS``; :class:`GcalInputError` otherwise."""
    if isinstance(n_legs, bool) or not isinstance(n_legs, (int, np.integer)) or not MIN_LEGS <= n_legs <= MAX_LEGS:
        raise GcalInputError(f"{what} must be an integer from {MIN_LEGS} to {MAX_LEGS}, got {n_legs!r}")
    return int(n_legs)


@dataclass(frozen=True)
class Layout:
    """Which parameters the geometry variable holds, and where.

    ``names`` is the storage order: the geometry names (the leg type's
    included), then the unknowns of measurement types (``measured``), then
    the instrument frame and the target frame if they are estimated, then
    the drift. The layout does not know what each measured unknown means:
    the measurement type that declares it reads it by name.
    """

    measured: tuple[str, ...] = ()           # unknowns measurement types bring (gcal.factors.registry), e.g.
                                             # ("gamma",), ("t1off1", "t2off3"), a ball bar's pivots; in this order
    frame: bool = False                      # True: positions and poses are measured in an instrument frame
    target: bool = False                     # True: a measured pose is that of a target frame on the platform
    n_legs: int = N_LEGS                     # legs of the robot (6 for the paper's)
    architecture: str = "ups"                # the legs' type (gcal.model.legs): its parameters follow the offsets
    drift: bool = False                      # True: measured points drift linearly in time or temperature

    def __post_init__(self):
        object.__setattr__(self, "n_legs", check_leg_count(self.n_legs))
        object.__setattr__(self, "measured", tuple(str(name) for name in self.measured))
        leg_type(self.architecture)          # unknown names raise here
        if self.target and not self.frame:
            raise GcalInputError("a target frame is estimated only with the instrument frame (frame=True)")
        if len(set(self.names)) != len(self.names):
            raise GcalInputError(f"a parameter is listed twice in the layout: {', '.join(self.method_names)}")

    @property
    def leg_type(self):
        """The :class:`gcal.model.legs.LegType` of every leg."""
        return leg_type(self.architecture)

    @property
    def geometry_names(self) -> tuple[str, ...]:
        """The ``7·n_legs`` names of the base, platform and offsets, then the leg type's, in storage order."""
        return geometry_names(self.n_legs) + leg_names(self.architecture, self.n_legs)

    @property
    def geometry_size(self) -> int:
        return (7 + len(self.leg_type.extra)) * self.n_legs

    @property
    def method_names(self) -> tuple[str, ...]:
        """The parameters after the geometry names, in storage order (also their priority order)."""
        return (tuple(self.measured) + (INSTRUMENT_FRAME_NAMES if self.frame else ())
                + (TARGET_FRAME_NAMES if self.target else ()) + (DRIFT_NAMES if self.drift else ()))

    @property
    def names(self) -> tuple[str, ...]:
        return self.geometry_names + self.method_names

    @property
    def size(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise GcalInputError(f"unknown parameter {name!r}; expected one of {', '.join(self.names)}") from None

    def indices(self, names) -> np.ndarray:
        return np.array([self.index(n) for n in names], dtype=int)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Priority 1: the 12 coordinates of joints 1, 2 and n that define ``F_0`` and ``F_m``."""
        return frame_names(self.n_legs)

    @property
    def frame_legs(self) -> tuple[int, int, int]:
        """The frame-defining legs, 0-based: ``A1, A2, An`` define ``F_0`` (``B1, B2, Bn`` define ``F_m``)."""
        return (0, 1, self.n_legs - 1)

    def base_slice(self, leg: int) -> slice:
        """Storage slice of ``A_leg`` (leg 0-based)."""
        return slice(3 * leg, 3 * leg + 3)

    def platform_slice(self, leg: int) -> slice:
        """Storage slice of ``B_leg`` (leg 0-based)."""
        return slice(3 * (self.n_legs + leg), 3 * (self.n_legs + leg) + 3)

    def offset_index(self, leg: int) -> int:
        """Storage index of ``qoff_leg`` (leg 0-based)."""
        return 6 * self.n_legs + leg

    def base_points(self, g: np.ndarray) -> np.ndarray:
        """``A_i`` of the geometry vector ``g``, ``(n_legs, 3)`` m in ``F_-1``."""
        return g[:3 * self.n_legs].reshape(self.n_legs, 3)

    def platform_points(self, g: np.ndarray) -> np.ndarray:
        """``B_i`` of the geometry vector ``g``, ``(n_legs, 3)`` m in ``F_E``."""
        return g[3 * self.n_legs:6 * self.n_legs].reshape(self.n_legs, 3)

    def offsets(self, g: np.ndarray) -> np.ndarray:
        """``qoff_i`` of the geometry vector ``g``, ``(n_legs,)`` m."""
        return g[6 * self.n_legs:7 * self.n_legs]

    def leg_parameters(self, g: np.ndarray) -> np.ndarray:
        """The leg type's own parameters of ``g``, ``(n_legs, k)`` in :attr:`LegType.extra` order."""
        k = len(self.leg_type.extra)
        return g[7 * self.n_legs:(7 + k) * self.n_legs].reshape(k, self.n_legs).T

    def leg_parameter_index(self, j: int, leg: int) -> int:
        """Storage index of the leg type's parameter ``j`` of leg ``leg`` (both 0-based)."""
        return (7 + j) * self.n_legs + leg

    def angle_names(self) -> frozenset:
        """The parameters of this layout in radians (the crank's zero angles of a revolute leg type too)."""
        return frozenset(n for n in self.names if is_angle(n, self.architecture))

    def measured_index(self, name: str) -> int | None:
        """Storage index of the measurement-type unknown ``name``, or None when the layout does not estimate it."""
        return self.names.index(name) if name in self.measured else None

    @property
    def frame_slice(self) -> slice | None:
        """Storage slice of the instrument frame's chart ``[ω, v]``, or None."""
        return self._slice(INSTRUMENT_FRAME_NAMES) if self.frame else None

    @property
    def target_slice(self) -> slice | None:
        """Storage slice of the target frame's chart ``[ω, v]``, or None."""
        return self._slice(TARGET_FRAME_NAMES) if self.target else None

    @property
    def drift_slice(self) -> slice | None:
        """Storage slice of the drift rate ``drift_x drift_y drift_z``, or None."""
        return self._slice(DRIFT_NAMES) if self.drift else None

    def _slice(self, names) -> slice:
        start = self.names.index(names[0])
        return slice(start, start + len(names))

    def priority_order(self) -> tuple[str, ...]:
        """Offsets, method parameters, priority 2, then the frame coordinates (priority 1).

        The instrument and target frames count as method parameters: placed
        before the base and platform coordinates, they take the rigid motions
        of the base and of the platform, so QR drops the priority-1
        coordinates those motions move (``xA1 yA1 zA1 yA2 zA2 zAn``, and for a
        target frame ``xB1 yB1 zB1 yB2 zB2 zBn``).
        """
        offsets = self.geometry_names[6 * self.n_legs:]
        return offsets + self.method_names + _priority_2(self.n_legs) + self.frame_names


@lru_cache(maxsize=None)
def leg_names(architecture: str, n_legs: int) -> tuple[str, ...]:
    """The leg type's own parameter names, parameter by parameter: ``rod1 … rodn`` after ``el1 … eln``."""
    return tuple(f"{p.prefix}{i}" for p in leg_type(architecture).extra for i in range(1, n_legs + 1))


def is_angle(name: str, architecture: str) -> bool:
    """True for the parameters in radians (``gamma``, encoder offsets, frame rotations, rail and crank axis angles).

    The zero angles ``qoff<i>`` of a revolute leg type (``architecture``) are radians too.
    """
    if leg_type(architecture).angular and re.fullmatch(r"qoff[0-9]+", name):
        return True
    return (name == "gamma" or (name.startswith("t") and name[2:5] == "off") or re.fullmatch(r"(az|el)[0-9]+", name)
            is not None or name in INSTRUMENT_FRAME_NAMES[:3] or name in TARGET_FRAME_NAMES[:3])


# Storage of a six-leg layout (the paper's robot); code that knows the robot uses the Layout methods.
def base_slice(leg: int) -> slice:
    """Storage slice of ``A_leg`` (leg 0-based)."""
    return Layout().base_slice(leg)


def platform_slice(leg: int) -> slice:
    """Storage slice of ``B_leg`` of a six-leg robot (leg 0-based)."""
    return Layout().platform_slice(leg)


def offset_index(leg: int) -> int:
    """Storage index of ``qoff_leg`` of a six-leg robot (leg 0-based)."""
    return Layout().offset_index(leg)
