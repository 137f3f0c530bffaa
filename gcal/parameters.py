"""Names, storage layout and QR priority order of the geometry parameters.

Spec §1: 42 geometry parameters, ``xA1 yA1 zA1 … zA6`` (U-joint centres in
``F_-1``), ``xB1 … zB6`` (S-joint centres in ``F_E``), ``qoff1 … qoff6``.
Methods may add ``gamma`` (inclinometers) and encoder zero offsets
``t1off<i>``/``t2off<i>``. A measurement instrument in its own frame adds the
six coordinates of that frame (``frame_rx … frame_z``) and, for a measured
pose, six of the measured target frame on the platform (``target_rx …
target_z``): local charts around a rigid registration, see :mod:`gcal.frame`.
The geometry is one GTSAM ``Vector`` variable whose entries are stored in
:attr:`Layout.names` order.
"""
from dataclasses import dataclass

import numpy as np

from gcal.errors import GcalInputError

N_LEGS = 6
BASE_NAMES = tuple(f"{c}A{i}" for i in range(1, 7) for c in "xyz")
PLATFORM_NAMES = tuple(f"{c}B{i}" for i in range(1, 7) for c in "xyz")
OFFSET_NAMES = tuple(f"qoff{i}" for i in range(1, 7))
GEOMETRY_NAMES = BASE_NAMES + PLATFORM_NAMES + OFFSET_NAMES

# Spec §2, priority 1: the 12 coordinates that define F_0 and F_m.
FRAME_NAMES = ("xA1", "yA1", "yA2", "zA1", "zA2", "zA6",
               "xB1", "yB1", "yB2", "zB1", "zB2", "zB6")
# Spec §2, priority 2 (zA3…zA5 and zB3…zB5: zA6 and zB6 are priority 1).
_PRIORITY_2 = (tuple(f"xA{i}" for i in range(2, 7)) + tuple(f"yA{i}" for i in range(3, 7))
               + tuple(f"zA{i}" for i in range(3, 6))
               + tuple(f"xB{i}" for i in range(2, 7)) + tuple(f"yB{i}" for i in range(3, 7))
               + tuple(f"zB{i}" for i in range(3, 6)))
# Chart coordinates δ = [ω, v] (rad, m) of the instrument frame and of the measured target frame.
INSTRUMENT_FRAME_NAMES = ("frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y", "frame_z")
TARGET_FRAME_NAMES = ("target_rx", "target_ry", "target_rz", "target_x", "target_y", "target_z")
# The base-frame parameters an estimated instrument frame absorbs (a rigid motion of the whole robot).
BASE_FRAME_NAMES = ("xA1", "yA1", "zA1", "yA2", "zA2", "zA6")


@dataclass(frozen=True)
class Layout:
    """Which parameters the geometry variable holds, and where.

    ``names`` is the storage order: the 42 geometry names, then ``gamma`` if
    the inclinometer angle is estimated, then the encoder offsets, then the
    unknowns of measurement types (``measured``), then the instrument frame
    and the target frame if they are estimated.
    """

    gamma: bool = False                      # True: `gamma` is a parameter (inclinometers)
    encoder_offsets: tuple[str, ...] = ()    # e.g. ("t1off1", "t2off3"), estimated zero offsets
    measured: tuple[str, ...] = ()           # unknowns a measurement type brings (gcal.factors.registry), e.g. a
                                             # ball bar's pivots; after the encoder offsets, in this order
    frame: bool = False                      # True: positions and poses are measured in an instrument frame
    target: bool = False                     # True: a measured pose is that of a target frame on the platform

    def __post_init__(self):
        for name in self.encoder_offsets:
            leg, angle = _parse_offset(name)
            if not (1 <= leg <= N_LEGS and angle in (1, 2)):
                raise GcalInputError(f"encoder offset {name!r} names no U-joint angle")
        if self.target and not self.frame:
            raise GcalInputError("a target frame is estimated only with the instrument frame (frame=True)")
        if len(set(self.names)) != len(self.names):
            raise GcalInputError(f"a parameter is listed twice in the layout: {', '.join(self.method_names)}")

    @property
    def method_names(self) -> tuple[str, ...]:
        """The parameters after the 42 geometry names, in storage order (also their priority order)."""
        return ((("gamma",) if self.gamma else ()) + tuple(self.encoder_offsets) + tuple(self.measured)
                + (INSTRUMENT_FRAME_NAMES if self.frame else ()) + (TARGET_FRAME_NAMES if self.target else ()))

    @property
    def names(self) -> tuple[str, ...]:
        return GEOMETRY_NAMES + self.method_names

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
    def gamma_index(self) -> int | None:
        return 42 if self.gamma else None

    def encoder_offset_index(self, leg: int, angle: int) -> int | None:
        """Storage index of ``t<angle>off<leg>`` (legs and angles 1-based), or None."""
        name = f"t{angle}off{leg}"
        return self.names.index(name) if name in self.encoder_offsets else None

    @property
    def frame_slice(self) -> slice | None:
        """Storage slice of the instrument frame's chart ``[ω, v]``, or None."""
        return self._slice(INSTRUMENT_FRAME_NAMES) if self.frame else None

    @property
    def target_slice(self) -> slice | None:
        """Storage slice of the target frame's chart ``[ω, v]``, or None."""
        return self._slice(TARGET_FRAME_NAMES) if self.target else None

    def _slice(self, names) -> slice:
        start = self.names.index(names[0])
        return slice(start, start + len(names))

    def priority_order(self) -> tuple[str, ...]:
        """Offsets, method parameters, priority 2, then the frame coordinates (priority 1).

        The instrument and target frames count as method parameters: placed
        before the base and platform coordinates, they take the rigid motions
        of the base and of the platform, so QR drops the priority-1
        coordinates those motions move (``xA1 yA1 zA1 yA2 zA2 zA6``, and for a
        target frame ``xB1 yB1 zB1 yB2 zB2 zB6``).
        """
        return OFFSET_NAMES + self.method_names + _PRIORITY_2 + FRAME_NAMES


def _parse_offset(name: str) -> tuple[int, int]:
    if len(name) == 6 and name[0] == "t" and name[2:5] == "off" and name[1].isdigit() and name[5].isdigit():
        return int(name[5]), int(name[1])
    raise GcalInputError(f"encoder offset {name!r} is not of the form t<1|2>off<leg>")


def is_angle(name: str) -> bool:
    """True for the parameters in radians (``gamma``, encoder offsets, frame rotations); the others are metres."""
    return (name == "gamma" or (name.startswith("t") and name[2:5] == "off")
            or name in INSTRUMENT_FRAME_NAMES[:3] or name in TARGET_FRAME_NAMES[:3])


def base_slice(leg: int) -> slice:
    """Storage slice of ``A_leg`` (leg 0-based)."""
    return slice(3 * leg, 3 * leg + 3)


def platform_slice(leg: int) -> slice:
    """Storage slice of ``B_leg`` (leg 0-based)."""
    return slice(18 + 3 * leg, 18 + 3 * leg + 3)


def offset_index(leg: int) -> int:
    """Storage index of ``qoff_leg`` (leg 0-based)."""
    return 36 + leg
