"""Synthetic campaigns for the public API: a perturbed robot measured by a method (``gcal simulate``).

Poses are ``world_R_ee`` ``(n, 3, 3)`` and ``world_t_ee`` ``(n, 3)`` (m), the
end-effector frame in ``F_-1``; the readings follow :func:`gcal.simulation.simulator.measure`.
"""
from dataclasses import dataclass, replace

import numpy as np

from gcal.arguments import as_noise, as_robot, method_spec, robot_method_spec
from gcal.io.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.estimation.frame import pose_from_spec, transform_toml
from gcal.model.lie import Frames, identity
from gcal.io.methods import MethodSpec
from gcal.analysis.paper import identify_method
from gcal.model.delta import rigid_carriages
from gcal.model.robot import Robot
from gcal.simulation.simulator import measure, perturb_robot, simulate_campaign
from gcal.io.robot_file import robot_toml

SIMULATE_CHUNK = 5000   # configurations per progress step of simulate()


@dataclass(frozen=True)
class Simulation:
    """A synthetic campaign and the truth it was measured on."""

    campaign: Campaign           # the readings, with a ``config`` column 1…n
    truth: Robot                 # the perturbed robot the readings were measured on
    perturbed: tuple[str, ...]   # the parameters perturbed (those a calibration can identify)
    world_R_ee: np.ndarray       # (n, 3, 3) true poses of F_E in F_-1
    world_t_ee: np.ndarray       # (n, 3) m
    instrument_frame: tuple | None = None   # (R (3, 3), t (3,) m): instrument_T_base; None: measured in F_-1
    target_frame: tuple | None = None       # (R, t): ee_T_target, the measured target frame in F_E; None: F_E

    @property
    def frames(self) -> Frames | None:
        if self.instrument_frame is None:
            return None
        return Frames(*self.instrument_frame, *(self.target_frame or identity()))

    def truth_toml(self) -> str:
        """The true robot as a robot file, with the true frames as tables the robot loader does not read."""
        text = robot_toml(self.truth)
        if self.instrument_frame is not None:
            text += transform_toml("measurement_frame", *self.instrument_frame,
                                   "instrument_T_base: a point p of the base frame is measured as "
                                   "rotation·p + translation (m); not read by the robot loader")
        if self.target_frame is not None:
            text += transform_toml("target_frame", *self.target_frame,
                                   "ee_T_target: the measured target frame in F_E (m)")
        return text


def _transform(value, flag):
    """``(R, t)`` from ``"x,y,z,rx,ry,rz"`` (m, degrees; :func:`gcal.estimation.frame.pose_from_spec`) or an ``(R, t)`` pair."""
    if value is None or isinstance(value, str):
        return None if value is None else pose_from_spec(value, flag)
    R, t = (np.asarray(x, dtype=float) for x in value)
    if R.shape != (3, 3) or t.shape != (3,):
        raise GcalInputError(f"{flag}: expected (R (3, 3), t (3,)), got shapes {R.shape} and {t.shape}")
    return R, t


def true_frames(method, instrument_frame=None, target_frame=None):
    """The true ``(instrument, target)`` frames of a simulation, each ``(R, t)`` or None (see :func:`simulate`)."""
    spec = method_spec(method)
    if target_frame is not None and instrument_frame is None:
        raise GcalInputError("--target-frame needs --instrument-frame")
    if instrument_frame is None:
        return None, None
    if spec.method not in ("position", "pose", "reflectors"):
        raise GcalInputError(f"--instrument-frame is for methods that measure positions, poses or reflectors, "
                             f"not {spec.method!r}")
    if target_frame is not None and spec.method != "pose":
        raise GcalInputError("--target-frame is for method pose (a measured target pose)")
    return _transform(instrument_frame, "--instrument-frame"), _transform(target_frame, "--target-frame")


def _truth(robot: Robot, spec: MethodSpec, seed: int, frame: bool, rng, length_error, angle_error):
    """The true robot: the parameters a calibration identifies, perturbed by ``N(0, σ)``."""
    ident = identify_method(robot, spec, seed=seed, frame=frame)
    perturbed = tuple(name for name in ident.identifiable if name in spec.layout().names)
    true = perturb_robot(robot, spec.layout(), perturbed, rng, length_sigma=length_error, angle_sigma=angle_error)
    if robot.leg_type.rods_per_actuator != 2:
        return true, perturbed
    rigid = rigid_carriages(true, held=set(spec.layout().names) - set(perturbed))
    return rigid, tuple(n for n in perturbed if rigid.vector(spec.layout())[spec.layout().index(n)]
                        != robot.vector(spec.layout())[spec.layout().index(n)])


def simulate(method, robot=None, *, n_configs: int | None = None, seed: int = 0, noise=None,
             length_error: float = 1e-3, angle_error: float = 1e-3, instrument_frame=None, target_frame=None,
             progress=None) -> Simulation:
    """A campaign measured on a perturbed ``robot`` (default: Table 1) with method ``method``.

    The true robot has the parameters a calibration can identify perturbed by
    ``N(0, length_error)`` (m) and ``N(0, angle_error)`` (rad);
    ``n_configs`` random configurations (default: about four equations per
    parameter) are measured with ``noise`` (a :class:`Noise`, a dict, its text, or
    ``False`` for exact readings; default :class:`Noise()`), all drawn from
    ``numpy.random.default_rng(seed)``. ``instrument_frame``: positions and
    poses measured in an instrument's frame, ``"x,y,z,rx,ry,rz"`` (m,
    degrees) or ``(R, t)``; ``target_frame`` (method pose): the measured
    target's frame in ``F_E``. ``progress``: optional callable ``(configurations)``.
    """
    robot = as_robot(robot)
    spec = robot_method_spec(method, robot)
    noise = None if noise is False else as_noise(noise)
    instrument, target = true_frames(spec, instrument_frame, target_frame)
    n = spec.default_configurations() if n_configs is None else n_configs
    rng = np.random.default_rng(seed)
    # In an instrument frame only what a calibration with the frame estimated can see is perturbed:
    # the absorbed base-frame (and target-frame) coordinates keep their nominal values, so the truth
    # is in the base frame that the nominal file defines, the frame of a calibrated robot.
    true, perturbed = _truth(robot, spec, seed, instrument is not None, rng, length_error, angle_error)
    frames = Frames(*instrument, *(target or identity())) if instrument is not None else None
    # Lock sets are simulated whole; other campaigns in chunks, so a long run can show its progress.
    chunks = [n] if spec.method == "locked" else [min(SIMULATE_CHUNK, n - k) for k in range(0, n, SIMULATE_CHUNK)]
    parts = []
    for size in chunks:
        parts.append(simulate_campaign(true, spec, size, rng, noise=noise, frames=frames))
        if progress is not None:
            progress(size)
    campaign = replace(Campaign.concatenate([p[0] for p in parts]), extra={"config": [str(k + 1) for k in range(n)]})
    return Simulation(campaign, true, perturbed, np.concatenate([p[1] for p in parts]),
                      np.concatenate([p[2] for p in parts]), instrument, target)


def read_plan(path, method, robot=None):
    """The configurations of a plan file (``gcal plan --out``), checked against the nominal ``robot``.

    Returns ``(Candidates, q (K, n_legs), config ids or None)`` for :func:`simulate_plan`.
    """
    robot = as_robot(robot)
    from gcal.planning.plan import read_targets        # the planner's modules: only for a plan
    return read_targets(path, robot, robot_method_spec(method, robot), need_q=True, what="plan file")


def simulate_plan(method, plan, robot=None, *, seed: int = 0, noise=None, length_error: float = 1e-3,
                  angle_error: float = 1e-3) -> Simulation:
    """A campaign measured at exactly the configurations of ``plan`` (:func:`read_plan`), commanding its ``q``.

    The true robot and the noise are drawn as in :func:`simulate`; the
    measurements are in the base frame.
    """
    robot = as_robot(robot)
    spec = robot_method_spec(method, robot)
    noise = None if noise is False else as_noise(noise)
    candidates, q, config = plan
    rng = np.random.default_rng(seed)
    true, perturbed = _truth(robot, spec, seed, False, rng, length_error, angle_error)
    from gcal.planning.plan import commanded_poses
    R, t = commanded_poses(true, robot, candidates, q)
    locks = {"lock": candidates.lock, "lock_set": candidates.lock_set} if spec.method == "locked" else {}
    campaign = measure(true, spec, R, t, rng, noise, **locks)
    campaign = replace(campaign, extra={"config": config or [str(k + 1) for k in range(campaign.n)]})
    return Simulation(campaign, true, perturbed, R, t)
