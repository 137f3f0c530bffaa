"""The measurement methods of §4 (docs/model.md) and what each one adds to a configuration.

The method ids come from the measurement registry (:mod:`gcal.factors.registry`):
each measurement type declares the methods it serves.
"""
import math
from dataclasses import dataclass

from gcal.io.campaign import parse_lock_label
from gcal.errors import GcalInputError
from gcal.factors import registry
from gcal.factors.reflectors import DEFAULT_REFLECTORS, check_count
from gcal.model.legs import leg_type
from gcal.model.parameters import N_LEGS, Layout, check_leg_count

METHODS = registry.methods()
# What a delta (two rods per carriage) can be calibrated from: heights, and the tool point tracked or its pose.
DELTA_METHODS = ("probe", "position", "pose", "distance")
PAPER_SECTION = registry.paper_sections()


@dataclass(frozen=True)
class MethodSpec:
    """A measurement method with its options.

    ``locked``: the locked joints, one lock set each, e.g. ``("U1", "S4")``.
    ``encoders``: measured U-joint angles ``((leg, j), …)``, 1-based, ``j`` in 1, 2.
    ``encoder_offsets``: also estimate the encoders' zero offsets (off by default).
    ``n_legs``: legs of the robot the method measures (joints and angles name legs 1…n_legs).
    ``architecture``: the type of its legs (:mod:`gcal.model.legs`), whose parameters the layout holds.
    ``reflectors``: method ``reflectors`` measures the reflectors ``r1 … r<reflectors>`` (at least three).
    """

    method: str
    locked: tuple[str, ...] = ()
    encoders: tuple[tuple[int, int], ...] = ()
    encoder_offsets: bool = False
    n_legs: int = N_LEGS
    architecture: str = "ups"
    reflectors: int = DEFAULT_REFLECTORS

    def __post_init__(self):
        object.__setattr__(self, "n_legs", check_leg_count(self.n_legs))
        if self.method not in METHODS:
            raise GcalInputError(f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}")
        if self.method == "reflectors":
            check_count(self.reflectors, "method reflectors")
        elif self.reflectors != DEFAULT_REFLECTORS:
            raise GcalInputError(f"--reflectors is only for method 'reflectors', not {self.method!r}")
        legs = leg_type(self.architecture)
        if legs.rods_per_actuator == 2 and self.method not in DELTA_METHODS:
            raise GcalInputError(f"method {self.method!r} does not apply to a delta ({legs.name!r} legs, two rods per "
                                 f"{legs.coordinate.split()[0]}): its effector stays nearly level and its joints move "
                                 f"with its actuators; "
                                 f"use {', '.join(DELTA_METHODS)}")
        if self.method in ("locked", "encoders") and not legs.base_ujoint:
            raise GcalInputError(f"method {self.method!r} needs a U-joint at each rod's base end; {legs.name!r} legs "
                                 "have ball joints at both ends, whose rods spin freely about their own axis "
                                 "(use pose, position, inclinometers or ballbar)")
        if self.method == "locked":
            if not self.locked:
                raise GcalInputError("method 'locked' needs at least one locked joint (--locked U1,S4)")
            for label in self.locked:
                parse_lock_label(label, self.n_legs)
            object.__setattr__(self, "locked", tuple(label.strip().upper() for label in self.locked))
        if self.method == "encoders":
            if not self.encoders:
                raise GcalInputError("method 'encoders' needs at least one angle (--encoders 1.1)")
            for leg, j in self.encoders:
                if not (1 <= leg <= self.n_legs and j in (1, 2)):
                    raise GcalInputError(f"encoder {leg}.{j} names no U-joint angle; expected i.j with i in "
                                         f"1…{self.n_legs}, j in 1, 2")
            if len(set(self.encoders)) != len(self.encoders):
                raise GcalInputError("an encoder angle is listed twice")

    @classmethod
    def from_options(cls, method: str, locked: str | None = None, encoders: str | None = None,
                     encoder_offsets: bool = False, n_legs: int = N_LEGS,
                     architecture: str = "ups", reflectors: int | str | None = None,
                     placed: tuple[int, ...] = ()) -> "MethodSpec":
        """Parse the CLI's ``--locked U1,S4``, ``--encoders 1.1,3.2`` and ``--reflectors 4``, with per-method defaults.

        ``placed``: the reflectors the robot file places; when they are ``r1 … rN``, method reflectors
        without a count measures those ``N``.
        """
        if reflectors is not None and method != "reflectors":
            raise GcalInputError(f"--reflectors is only for method 'reflectors', not {method!r}")
        if encoder_offsets and method != "encoders":
            raise GcalInputError(f"--encoder-offsets is only for method 'encoders', not {method!r}")
        if locked and method != "locked":
            raise GcalInputError(f"--locked is only for method 'locked', not {method!r}")
        if encoders and method != "encoders":
            raise GcalInputError(f"--encoders is only for method 'encoders', not {method!r}")
        if method == "locked":
            labels = tuple(s for s in (locked or "U1,S4").split(",") if s.strip())
            return cls(method, locked=labels, n_legs=n_legs, architecture=architecture)
        if method == "encoders":
            pairs = []
            for item in (encoders or "1.1").split(","):
                leg, sep, j = item.strip().partition(".")
                if not sep or not leg.isdigit() or not j.isdigit():
                    raise GcalInputError(f"--encoders: {item.strip()!r} is not i.j (angle j of U-joint i)")
                pairs.append((int(leg), int(j)))
            return cls(method, encoders=tuple(pairs), encoder_offsets=encoder_offsets, n_legs=n_legs,
                       architecture=architecture)
        if method == "reflectors" and reflectors is None and placed == tuple(range(1, len(placed) + 1)) \
                and len(placed) >= DEFAULT_REFLECTORS:
            reflectors = len(placed)
        if method == "reflectors" and reflectors is not None:
            text = str(reflectors).strip()
            if not text.isdigit():
                raise GcalInputError(f"--reflectors: {text[:20]!r} is not a whole number of reflectors")
            return cls(method, n_legs=n_legs, architecture=architecture, reflectors=int(text))
        return cls(method, n_legs=n_legs, architecture=architecture)

    def layout(self) -> Layout:
        """The parameters this method estimates: the geometry and the unknowns its measurement types declare."""
        measured = tuple(name for m in registry.serving(self.method) for name in m.spec_names(self))
        return Layout(measured=measured, n_legs=self.n_legs, architecture=self.architecture)

    def check_robot(self, robot) -> None:
        """:class:`GcalInputError` unless the method is for ``robot``'s number of legs."""
        if robot.n_legs != self.n_legs:
            raise GcalInputError(f"method {self.describe()} is set up for {self.n_legs} legs, robot "
                                 f"{robot.name!r} has {robot.n_legs}")
        if robot.architecture != self.architecture:
            raise GcalInputError(f"method {self.describe()} is set up for {self.architecture!r} legs, robot "
                                 f"{robot.name!r} has {robot.architecture!r} legs")

    @property
    def equations_per_configuration(self) -> float:
        """Independent equations one configuration adds (legs exact, paper convention)."""
        return registry.serving(self.method)[0].equations_per_configuration(self)

    def paper_configurations(self) -> int:
        """About four times as many equations as parameters, as the paper does (its table's campaign size)."""
        n = math.ceil(4 * self.layout().size / self.equations_per_configuration)
        if self.method == "locked":
            n += len(self.locked)   # each lock set spends one configuration on its shared unknown
        return n

    def default_configurations(self) -> int:
        """The paper's size, doubled for a single encoder angle, whose σ are not honest at the paper's size.

        One angle per configuration leaves σ of up to 2.5 mm, where the leg
        equations' second-order term is larger than the leg noise: over 200
        Monte-Carlo trials the mean NEES is 1.09·b at the paper's 168
        configurations, 1.02·b at 336 (README, "Reported uncertainty is honest").
        """
        n = self.paper_configurations()
        if self.method == "encoders" and len(self.encoders) == 1:
            n *= 2
        return n

    def describe(self) -> str:
        if self.method == "locked":
            return f"locked {','.join(self.locked)}"
        if self.method == "encoders":
            return "encoders " + ",".join(f"{leg}.{j}" for leg, j in self.encoders)
        if self.method == "reflectors" and self.reflectors != DEFAULT_REFLECTORS:
            return f"reflectors {self.reflectors}"
        return self.method
