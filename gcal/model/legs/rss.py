"""``rss``: a crank turning about a fixed axis, a rod of fixed length between two ball joints (a rotary delta's rod).

The crank-side point is ``rus``'s: ``A_i(θ) = A0_i + r_i·(cos θ·h_i + sin θ·v_i)`` with ``θ = q_i + qoff_i``,
``A0_i`` the centre of the circle the ball joint describes (on the crank axis ``w_i``, azimuth ``az<i>`` and
elevation ``el<i>``), ``r_i = crank<i>`` (the upper arm), ``h_i = (−sin az_i, cos az_i, 0)``, ``v_i = w_i × h_i``
and ``ℓ_i = rod<i>`` (the lower arm). For a horizontal axis (a rotary delta's shoulder) ``v_i`` is ``+z``
and ``h_i`` is ``w_i`` turned by +90° about ``z``: θ is the crank's elevation above ``h_i``. The azimuth-
elevation chart is regular at a horizontal axis.

Branch of the inverse kinematics (:meth:`Rus.stroke`): ``θ = atan2(b, a) + arccos(K/√(a² + b²))``, the
elbow on the ``+w_i`` side of the turn from the shoulder-to-joint line: with ``h_i`` pointing away from the
effector (a rotary delta's axis ``w_i`` turned −90° from the outward direction about ``z``), the elbow out,
the branch of Klipper's rotary delta. Out of reach (``|K| > √(a² + b²)``) the reading is NaN.

Each crank carries two such rods, a parallelogram: legs ``2c`` and ``2c + 1`` turn with crank ``c`` and take
its one reading (:attr:`Rss.rods_per_actuator`; :mod:`gcal.model.rotary_delta`), as a linear delta's
carriage does (:mod:`gcal.model.legs.pss`).
"""
from gcal.model.legs.pss import BALLS
from gcal.model.legs.rus import Rus


class Rss(Rus):
    """A ``rus`` leg with ball joints at both ends, two rods per crank (module docstring)."""

    name = "rss"
    title = "crank turning about a fixed axis, ball joints at both ends of a rod of fixed length (a rotary delta's rod)"
    joints = BALLS
    rods_per_actuator = 2      # a rotary delta's crank carries a parallelogram of two rods
    per_actuator = ("az", "el", "crank")   # one axis and one radius per crank


RSS = Rss()
