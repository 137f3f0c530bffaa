"""A simulated campaign whose instrument drifts: for tests and the walk-through of docs/laser-tracker.md.

A position campaign in a tracker's frame, one configuration every
``hours/(n − 1)`` hours, with the first configuration measured again every
``repeat_every`` configurations (a lab's home-pose check), the tracker's
time stamps in ``tracker_time`` (as ``gcal import tracker`` writes them)
and a room warming linearly in ``temperature_c``. The measured points are
moved by ``rate·τ`` in the tracker's axes, ``τ`` the hours since the first
point: a tracker creeping at ``rate`` m/h.
"""
from datetime import timedelta

import numpy as np

from gcal.io.campaign import Campaign
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import Robot
from gcal.simulation.simulator import measure
from gcal.synthetic import simulate
from gcal.tracker_samples import START

RATE = (6e-5, -8e-5, 0.0)     # m/h: 0.1 mm/h, in the tracker's x y plane


def drifting_campaign(robot: Robot, n: int, seed: int, *, rate=RATE, hours: float = 2.0, repeat_every: int = 20,
                      warming: tuple[float, float] = (20.0, 22.0), instrument_frame: str = "2,0,0.5,0,0,30"):
    """``(campaign, simulation)``: ``n`` position rows over ``hours``, drifting at ``rate`` (m/h, 3 numbers).

    The truth and the poses are those of :func:`gcal.synthetic.simulate`,
    except that rows ``0, repeat_every, 2·repeat_every, …`` repeat the first
    pose. Noise: :class:`gcal.io.noise.Noise` defaults, drawn with a generator seeded ``[seed, 2]``.
    """
    sim = simulate("position", robot, n_configs=n, seed=seed, instrument_frame=instrument_frame)
    R, t = sim.world_R_ee.copy(), sim.world_t_ee.copy()
    repeated = np.arange(0, n, repeat_every)
    R[repeated], t[repeated] = R[0], t[0]
    rng = np.random.default_rng([seed, 2])
    campaign = measure(sim.truth, MethodSpec("position"), R, t, rng, Noise(), frames=sim.frames)
    tau = np.linspace(0.0, hours, n)
    campaign.measurements["position"] += tau[:, None] * np.asarray(rate, dtype=float)
    stamps = [(START + timedelta(hours=float(h))).isoformat(timespec="milliseconds") for h in tau]
    celsius = np.linspace(*warming, n)
    extra = {"config": [str(k + 1) for k in range(n)], "tracker_time": stamps,
             "temperature_c": [f"{c:.3f}" for c in celsius]}
    return Campaign(q=campaign.q, measurements=campaign.measurements, extra=extra), sim
