"""gcal's public API: load a robot and a campaign, identify, calibrate, simulate, kinematics, export.

Everything the ``gcal`` command decides lives here, so that a program gets
the same answers as the command: which methods a campaign's columns hold,
which parameter layout fits it (``gamma`` for inclinometer angles, encoder
offsets, the instrument frame), which rows are held out. ``import gcal`` gives
these names without importing numpy or GTSAM until one is used.

Units are metres and radians throughout; poses are ``world_R_ee`` ``(n, 3, 3)``
and ``world_t_ee`` ``(n, 3)``, the end-effector frame ``F_E`` in the world
frame ``F_-1`` (docs/model.md). Bad arguments raise
:class:`gcal.errors.GcalInputError` (a ``ValueError``) with the message the
command line prints; where an argument has a command-line flag, the message
names the flag.
"""
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from gcal.analysis.accuracy import Accuracy, accuracy, holdout_split, registered_accuracy
from gcal.analysis.design import SIMULATED_REFERENCE
from gcal.arguments import as_noise, as_robot, load_campaign, method_spec, robot_method_spec
from gcal.estimation.calibration import CalibrationResult, Robust, Settings, calibrate as _calibrate
from gcal.io.campaign import Campaign
from gcal.errors import GcalInputError
from gcal.factors import reflectors, registry
from gcal.estimation.drift import check_drift
from gcal.estimation.repeats import Repeats, repeated_configurations
from gcal.estimation.frame import registration
from gcal.estimation.gauge import campaign_gauge
from gcal.estimation.graph import Problem, initial_state
from gcal.io.reach import REACH_MARGIN, check_reach
from gcal.estimation.identifiability import Identifiability
from gcal.model.kinematics import direct_kinematics, readings
from gcal.io.methods import METHODS, MethodSpec
from gcal.analysis.paper import frame_layout, identify_method
from gcal.model.parameters import Layout
from gcal.model.robot import Robot
from gcal.estimation.solve import SOLVERS
from gcal.synthetic import Simulation, read_plan, simulate, simulate_plan, true_frames

__all__ = ["load_campaign", "method_spec", "method_layout", "infer_method", "check_method", "calibration_frame",
           "calibration_layout", "holdout_rows", "identify", "setup_calibration", "CalibrationSetup", "calibrate",
           "Calibration", "simulate", "simulate_plan", "read_plan", "true_frames", "Simulation",
           "forward_kinematics", "inverse_kinematics", "export"]


def method_layout(method, frame: bool = False) -> Layout:
    """The parameter layout of ``method``, with the instrument (and target) frame when ``frame``."""
    spec = method_spec(method)
    return frame_layout(spec) if frame else spec.layout()


# --- what a campaign holds -------------------------------------------------------------------------

def infer_method(campaign: Campaign) -> str:
    """The measurement methods a campaign's columns hold, e.g. ``position`` or ``pose+position``.

    Read from the measurement registry (:func:`gcal.factors.registry.infer_method`);
    a campaign of leg readings only is refused.
    """
    method = registry.infer_method(campaign)
    if not method:
        raise GcalInputError("the campaign has leg readings only: add the columns of a measurement ("
                             + ", ".join(m.label for m in registry.REGISTRY if m.methods) + ")")
    return method


def check_method(method: str | None, campaign: Campaign) -> None:
    """Refuse a method name (one of :data:`gcal.io.methods.METHODS`) whose columns the campaign lacks."""
    if method is None:
        return
    if method not in METHODS:
        raise GcalInputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    present = {name for m in registry.present(campaign) for name, _ in m.methods}
    if campaign.has_position.any():
        present.add("position")          # a measured pose holds a measured position
    if method not in present:
        raise GcalInputError(f"--method {method}: the campaign has no columns for it")


def calibration_frame(frame: str | None, campaign: Campaign) -> bool:
    """Whether the instrument frame is estimated.

    ``frame``: ``"estimate"``, ``"base"`` (positions and poses in the robot's
    base frame, the paper's convention) or None: estimate when the campaign
    has measured positions or poses.
    """
    measured = bool(campaign.has_position.any()) or reflectors.MEASUREMENT.present(campaign)
    if frame is None:
        return measured
    if frame not in ("estimate", "base"):
        raise GcalInputError(f"frame must be 'estimate', 'base' or None, got {frame!r}")
    if frame == "estimate" and not measured:
        raise GcalInputError("--frame estimate: the campaign has no measured positions or poses (px, py, pz)")
    return frame == "estimate"


def calibration_layout(campaign: Campaign, frame: str | None = None, encoder_offsets: bool = False,
                       architecture: str = "ups", drift: str | None = None) -> Layout:
    """The parameters a calibration of ``campaign`` estimates.

    The geometry, the unknowns of the measurement types the campaign carries
    (each type declares its own: ``gamma`` for inclinometer angles, a ball
    bar's pivots, and with ``encoder_offsets`` the zero offsets ``t<j>off<i>``
    of the measured encoder angles), and the instrument frame (with the target frame when
    it has full poses) as :func:`calibration_frame` decides from ``frame``, and with ``drift``
    (``"time"`` or ``"temperature"``) the drift rate ``drift_x drift_y drift_z`` (:mod:`gcal.estimation.drift`).
    """
    if encoder_offsets and not campaign.encoder_mask.any():
        raise GcalInputError("--encoder-offsets: the campaign has no encoder angles")
    estimated = calibration_frame(frame, campaign)
    measured = tuple(n for m in registry.present(campaign) for n in m.campaign_names(campaign, encoder_offsets))
    return Layout(measured=measured,
                  frame=estimated, target=estimated and bool(campaign.has_pose.any()), n_legs=campaign.n_legs,
                  architecture=architecture, drift=drift is not None)


def holdout_rows(campaign: Campaign, fraction: float, seed: int = 0) -> np.ndarray:
    """Rows held out to measure the accuracy: ``round(fraction·m)`` of the ``m`` rows with a measured
    position outside lock sets, drawn with ``numpy.random.default_rng(seed)``; sorted row indices."""
    if not fraction:
        return np.array([], dtype=int)
    eligible = np.flatnonzero(campaign.has_position & (campaign.lock_set < 0))
    if eligible.size == 0:
        raise GcalInputError("--holdout needs configurations with a measured position (px, py, pz)")
    _, pick = holdout_split(eligible.size, fraction, np.random.default_rng(seed))
    rows = eligible[pick]
    if rows.size == 0:
        raise GcalInputError(f"--holdout {fraction:g} of {eligible.size} configurations holds out none; "
                             "give a larger fraction")
    train = campaign.n - rows.size
    if train < 2:
        raise GcalInputError(f"--holdout {fraction:g} leaves {train} of {campaign.n} configurations to fit")
    return rows


# --- calibrate --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Calibration:
    """A calibration and, with held-out rows, the positioning accuracy before and after."""

    result: CalibrationResult    # estimate, σ, status, fit (gcal.estimation.calibration.CalibrationResult)
    problem: Problem             # the training rows as estimated (frame charts at the estimate's origin)
    campaign: Campaign           # every row, the held-out ones included
    held_out: np.ndarray         # (h,) row indices of ``campaign`` held out of the fit
    before: Accuracy | None      # the nominal robot on the held-out rows (registered with a frame); None: none
    after: Accuracy | None       # the calibrated robot on the held-out rows

    @property
    def robot(self) -> Robot:
        """The calibrated robot, in the base frame the nominal robot file defines."""
        return self.result.robot

    @property
    def trusted(self) -> bool:
        """Converged, and the residuals agree with the stated noise (the command's exit status 0)."""
        return self.result.trusted

    @cached_property
    def repeats(self) -> Repeats | None:
        """The campaign's repeated configurations and their spread (:mod:`gcal.estimation.repeats`), or None.

        Found once (the JSON and the printed line both use it)."""
        return repeated_configurations(self.campaign, self.problem.noise)

    def to_json(self) -> dict:
        """``RESULT.json`` (keys in docs/files.md), with ``accuracy`` when rows were held out."""
        out = self.result.to_json()
        out["repeats"] = None if self.repeats is None else self.repeats.to_json()
        if self.before is not None:
            out["accuracy"] = {"held_out": int(self.held_out.size),
                               "before": accuracy_json(self.before, nominal_label(self.before)),
                               "after": accuracy_json(self.after, "calibrated")}
        return out


def nominal_label(acc: Accuracy) -> str:
    return "nominal (registered)" if acc.registered else "nominal"


def accuracy_json(acc: Accuracy, label: str) -> dict:
    """Mean, RMS and largest error (m; orientation rad) of one model on the held-out rows."""
    d = {"label": label, "position": {"mean": acc.position.mean, "rms": acc.position.rms, "max": acc.position.max}}
    if acc.orientation is not None:
        d["orientation"] = {"mean": acc.orientation.mean, "rms": acc.orientation.rms, "max": acc.orientation.max}
    return d


@dataclass(frozen=True)
class CalibrationSetup:
    """A calibration checked and ready to run: everything :func:`calibrate` decides before the work."""

    problem: Problem             # nominal robot, the training rows, layout and noise
    campaign: Campaign           # every row
    held_out: np.ndarray         # (h,) row indices of ``campaign`` held out of the fit
    method: str                  # what the campaign's columns hold (:func:`infer_method`)
    robust: Robust | None
    settings: Settings
    noise_scale: str             # "stated" or "estimate"
    solver: str                  # "schur" or "gtsam"
    order: tuple[str, ...] | None   # priority order of the identifiability analysis (None: the paper's)
    gauge: tuple[str, ...] | None   # parameters to hold, the user's choice (None: from the campaign's information)

    def run(self, progress=None) -> Calibration:
        """Estimate the geometry; ``progress``: optional callable ``(iteration, cost)`` after each step."""
        result = _calibrate(self.problem, method=self.method, robust=self.robust, settings=self.settings,
                            order=self.order, gauge=self.gauge, reference=SIMULATED_REFERENCE,
                            noise_scale=self.noise_scale, solver=self.solver, progress=progress)
        problem = replace(self.problem, frame_origin=result.frame_origin)
        before = after = None
        if self.held_out.size:
            train, held = self.problem.campaign, self.campaign.subset(self.held_out)
            if self.problem.layout.frame:   # the nominal robot registered to the training rows
                before = registered_accuracy(self.problem.robot, train, held, target=self.problem.layout.target)
                after = accuracy(result.robot, held, result.frames)
            else:
                before, after = accuracy(self.problem.robot, held), accuracy(result.robot, held)
        return Calibration(result, problem, self.campaign, self.held_out, before, after)


def setup_calibration(campaign, robot=None, *, noise=None, method: str | None = None, frame: str | None = None,
                      encoder_offsets: bool = False, holdout: float = 0.0, seed: int = 0, robust: str | None = None,
                      max_iterations: int = 100, noise_scale: str = "stated", solver: str = "schur",
                      reach_margin: float = REACH_MARGIN, order=None, gauge=None,
                      drift: str | None = None) -> CalibrationSetup:
    """Check the inputs of :func:`calibrate` and decide the layout and the held-out rows; no estimation yet."""
    robot, noise = as_robot(robot), as_noise(noise)
    campaign = campaign if isinstance(campaign, Campaign) else load_campaign(campaign, robot.n_legs)
    robust = Robust(robust) if robust else None
    check_method(method, campaign)
    inferred = infer_method(campaign)
    if max_iterations < 1:
        raise GcalInputError(f"--max-iterations must be at least 1, got {max_iterations}")
    if noise_scale not in ("stated", "estimate"):
        raise GcalInputError(f"--noise-scale must be 'stated' or 'estimate', got {noise_scale!r}")
    if solver not in SOLVERS:
        raise GcalInputError(f"--solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if encoder_offsets and not campaign.encoder_mask.any():
        raise GcalInputError("--encoder-offsets: the campaign has no encoder angles")
    check_reach(robot, campaign, reach_margin)
    if drift is not None:
        check_drift(campaign, drift)
    layout = calibration_layout(campaign, frame, encoder_offsets, robot.architecture, drift)
    held_out = holdout_rows(campaign, holdout, seed)
    train = campaign.subset(np.setdiff1d(np.arange(campaign.n), held_out))
    return CalibrationSetup(Problem(robot, train, layout, noise, reach_margin=reach_margin, drift=drift), campaign, held_out,
                            inferred, robust, Settings(max_iterations=max_iterations), noise_scale, solver,
                            None if order is None else tuple(order), None if gauge is None else tuple(gauge))


def calibrate(campaign, robot=None, *, progress=None, **options) -> Calibration:
    """Estimate the geometry of ``robot`` (default: Table 1) from ``campaign`` (a :class:`Campaign` or a CSV path).

    The nominal robot is the start, and the value of the parameters the
    campaign cannot identify (held at nominal). The method is read from the
    campaign's columns (:func:`infer_method`); options (all keywords):

    - ``noise``: a :class:`Noise`, a dict ``{"q": 2e-6, "position": 1e-5}`` or its text ``"q=2e-6,position=1e-5"``
      (m, rad); default :class:`Noise()`.
    - ``frame``: ``"estimate"`` (positions and poses in an instrument's own
      frame, estimated too), ``"base"`` (in ``F_-1``), None: estimate when measured.
    - ``holdout`` (fraction in [0, 1) of the position rows) and ``seed``: rows
      held out to measure the accuracy before and after.
    - ``method``: a method name the campaign must hold; ``encoder_offsets``;
      ``robust`` (``"huber"`` or ``"cauchy"``); ``max_iterations``;
      ``noise_scale`` (``"stated"`` or ``"estimate"``); ``solver``
      (``"schur"`` or ``"gtsam"``); ``reach_margin`` (m); ``order``; ``gauge`` (names of the
      parameters to hold instead of those the campaign's information leaves undetermined; checked admissible);
      ``drift``: ``"time"`` or ``"temperature"``, also estimate a linear drift of the measured points.

    ``progress``: optional callable ``(iteration, cost)``. A run that did not
    converge or whose fit disagrees with the noise is returned, not raised:
    see ``Calibration.trusted`` and ``result.status``, ``result.fit``.
    """
    return setup_calibration(campaign, robot, **options).run(progress)


# --- identify ---------------------------------------------------------------------------------------

def identify(source, robot=None, *, n_configs: int | None = None, seed: int = 0, order=None,
             frame: str | bool | None = None, encoder_offsets: bool = False, gauge=None) -> Identifiability:
    """What can be estimated: the QR analysis in the priority order (docs/model.md, §3 of the paper).

    ``source``: a method (``"position"``, ``"locked U1,S4"`` or a
    :class:`MethodSpec`), analysed on ``n_configs`` noise-free random
    configurations drawn with ``seed`` (default: about four equations per
    parameter), in an instrument's frame when ``frame`` is True or
    ``"estimate"`` (default: the base frame, the paper's convention); or a campaign
    (a :class:`Campaign` or a :class:`pathlib.Path` to its CSV), whose own
    marginal information is analysed at the nominal robot as :func:`calibrate`
    does (:func:`gcal.estimation.gauge.campaign_gauge`; ``gauge``: names to hold, checked
    admissible), its method read from its columns and ``frame`` as in :func:`calibrate`.
    ``encoder_offsets``: also the encoders' zero offsets (method encoders, or a campaign with encoder angles).
    ``order``: the priority order, every parameter name once (default: the paper's).
    """
    robot = as_robot(robot)
    if isinstance(source, (str, MethodSpec)):
        spec = robot_method_spec(source, robot)
        if encoder_offsets and spec.method != "encoders":
            raise GcalInputError(f"--encoder-offsets is only for method 'encoders', not {spec.method!r}")
        spec = replace(spec, encoder_offsets=spec.encoder_offsets or encoder_offsets)
        estimate = frame is True or frame == "estimate"
        return identify_method(robot, spec, n_configs, seed=seed, order=order, frame=estimate)
    campaign = load_campaign(source, robot.n_legs) if isinstance(source, Path) else source
    if not isinstance(campaign, Campaign):
        raise GcalInputError(f"identify: source must be a method, a Campaign or a Path, got {type(source).__name__}")
    check_reach(robot, campaign)
    problem = Problem(robot, campaign, calibration_layout(campaign, frame, encoder_offsets, robot.architecture))
    if problem.layout.frame:
        problem = replace(problem, frame_origin=registration(robot, campaign, target=problem.layout.target))
    return campaign_gauge(problem, initial_state(problem), method=infer_method(campaign), order=order, gauge=gauge,
                          reference=SIMULATED_REFERENCE)


# --- kinematics and export --------------------------------------------------------------------------

def forward_kinematics(q, robot=None):
    """The direct kinematic model: poses from leg readings.

    ``q``: ``(n, n_legs)`` readings (m), or one configuration ``(n_legs,)``.
    Returns ``(world_R_ee (n, 3, 3), world_t_ee (n, 3))`` (without the batch
    axis for one configuration). Raises :class:`GcalInputError` naming the
    first configuration for which no pose was found.
    """
    robot = as_robot(robot)
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    R, t, ok = direct_kinematics(np.atleast_2d(q), robot)
    if not ok.all():
        raise GcalInputError(f"forward_kinematics: no pose of {robot.name!r} found for configuration "
                             f"{int(np.flatnonzero(~ok)[0]) + 1} ({int((~ok).sum())} of {len(ok)})")
    return (R[0], t[0]) if single else (R, t)


def inverse_kinematics(world_R_ee, world_t_ee, robot=None) -> np.ndarray:
    """The inverse kinematic model (eq. 1): readings ``q_i = ‖A_i − T·B_i‖ − qoff_i`` (m).

    ``world_R_ee`` ``(n, 3, 3)`` and ``world_t_ee`` ``(n, 3)`` (or one pose,
    ``(3, 3)`` and ``(3,)``); returns ``(n, n_legs)`` (or ``(n_legs,)``).
    """
    robot = as_robot(robot)
    R, t = np.asarray(world_R_ee, dtype=float), np.asarray(world_t_ee, dtype=float)
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,) or R.shape[:-2] != t.shape[:-1] or R.ndim > 3:
        raise GcalInputError(f"inverse_kinematics: world_R_ee (n, 3, 3) and world_t_ee (n, 3) expected, "
                             f"got shapes {R.shape} and {t.shape}")
    q = readings(R.reshape(-1, 3, 3), t.reshape(-1, 3), robot)
    return q[0] if R.ndim == 2 else q


def export(robot, format: str, units: str = "mm", source: dict | None = None) -> str:
    """The text of a controller file: ``format`` ``"linuxcnc"`` (genhexkins HAL lines) or ``"json"``.

    ``units``: ``"mm"`` or ``"m"``, the machine's linear unit. ``source``:
    provenance written into the file (:func:`gcal.io.controllers.source_of`).
    """
    from gcal.io.controllers import export_text        # hashes and dates: only for an export
    return export_text(as_robot(robot), format, units, source)


def montecarlo(method, robot=None, *, trials: int = 200, n_configs: int | None = None, seed: int = 0, noise=None,
               workers: int | None = 1, scheduler: str | None = None, progress=None):
    """``trials`` times: simulate a campaign on a new perturbed ``robot`` and calibrate it (``gcal montecarlo``).

    Returns a :class:`gcal.planning.monte_carlo.MonteCarloResult`: each parameter's RMS error against the
    σ calibrate reported, and the mean NEES against its exact χ² intervals.
    """
    from gcal.planning.monte_carlo import montecarlo as run_trials
    robot = as_robot(robot)
    return run_trials(robot, robot_method_spec(method, robot), trials, n_configs=n_configs,
                      seed=seed, noise=as_noise(noise), workers=workers, scheduler=scheduler, progress=progress)


def make_plan(method, robot=None, *, n_configs: int, criterion: str = "d", pool_size: int | None = None,
              noise=None, seed: int = 0, frame: str = "base", workers: int | None = 1, scheduler: str | None = None):
    """The ``n_configs`` configurations to measure with ``method`` on the nominal ``robot`` (``gcal plan``).

    Returns a :class:`gcal.planning.plan.Plan` (its rows in visiting order, the criterion's value and
    the σ it predicts, and the equivalent size of a random campaign).
    """
    from gcal.planning.plan import DEFAULT_POOL, make_plan as search
    robot = as_robot(robot)
    return search(robot, robot_method_spec(method, robot), n_configs,
                  pool_size=pool_size or DEFAULT_POOL, criterion=criterion, noise=as_noise(noise), seed=seed,
                  frame=frame, workers=workers, scheduler=scheduler)
