"""Leg readings a robot cannot produce, refused before anything is estimated."""
import numpy as np

from gcal.errors import GcalInputError
from gcal.io.campaign import Campaign
from gcal.model.kinematics import in_reach
from gcal.model.robot import Robot

# How far (m) a leg length computed with the nominal offsets may lie outside the robot's stroke before the
# readings are called out of reach. A robot that needs calibrating can be off by centimetres (a leg offset
# mis-set by 2 cm is a real case), so the default is generous; readings of another robot, or in the wrong
# unit, are off by much more and are still refused.
REACH_MARGIN = 0.05


def check_reach(robot: Robot, campaign: Campaign, margin: float = REACH_MARGIN) -> None:
    """Refuse leg readings the robot cannot produce.

    A leg length ``q_i + qoff_i`` (nominal offsets) more than ``margin`` m
    outside ``robot.leg_length`` raises :class:`GcalInputError` naming the
    configuration, the leg and by how much.
    """
    if campaign.n_legs != robot.n_legs:
        raise GcalInputError(f"the campaign has {campaign.n_legs} leg readings per configuration, robot "
                             f"{robot.name!r} has {robot.n_legs} legs")
    lo, hi = robot.leg_length
    legs = campaign.q + robot.offsets                                   # (n, L) m (rad for a crank)
    excess = in_reach(legs, robot)                                      # > 0: outside the stroke
    out = np.argwhere(excess > margin)
    if out.size:
        k, i = (int(v) for v in out[0])
        side = "too short" if legs[k, i] < lo else "too long"
        if robot.leg_type.angular:
            side = "beyond its range"
        rows = len(np.unique(out[:, 0]))
        u, mu = ("rad", "mrad") if robot.leg_type.angular else ("m", "mm")
        raise GcalInputError(
            f"configuration {k + 1}: leg {i + 1} reading q{i + 1} = {campaign.q[k, i]:.6g} {u} gives "
            f"{robot.leg_type.coordinate} {legs[k, i]:.6g} {u}, {excess[k, i] * 1e3:.4g} {mu} {side}, outside the "
            f"robot's reach [{lo:g}, {hi:g}] {u} by more than the {margin * 1e3:g} {mu} margin for miscalibration "
            f"(--reach-margin); {rows} configuration{'s' if rows > 1 else ''} out of reach, by up to "
            f"{excess.max() * 1e3:.4g} {mu}")
