"""gcal: geometric calibration of parallel robots with GTSAM factor graphs.

The public API (:mod:`gcal.api`; README, "Python API")::

    import gcal
    robot = gcal.load_robot("robot.toml")             # None: the paper's Table 1 robot
    campaign = gcal.load_campaign("campaign.csv")
    ident = gcal.identify(campaign, robot)            # or gcal.identify("position", robot)
    fit = gcal.calibrate(campaign, robot, holdout=0.2)
    world_R_ee, world_t_ee = gcal.forward_kinematics(campaign.q, fit.robot)

The names below load on first use, so that ``import gcal`` (and the ``gcal``
command's start-up, where Ctrl-C must be one clean line) does not wait for
numpy and GTSAM. The modules are laid out by layer (``gcal.model``, ``gcal.io``,
``gcal.estimation``, ``gcal.simulation``, ``gcal.analysis``, ``gcal.planning``,
``gcal.report``, ``gcal.cli``), and no module shares a name with an API function.
"""
import importlib

_API = {
    **dict.fromkeys(("TABLE_1", "Robot"), "gcal.model.robot"),
    **dict.fromkeys(("load_robot", "save_robot"), "gcal.io.robot_file"),
    **dict.fromkeys(("load_campaign", "method_spec", "infer_method", "identify", "calibrate", "setup_calibration",
                     "Calibration", "simulate", "simulate_plan", "read_plan", "Simulation", "forward_kinematics",
                     "inverse_kinematics", "export", "montecarlo", "make_plan"), "gcal.api"),
    "CalibrationResult": "gcal.estimation.calibration", "Identifiability": "gcal.estimation.identifiability",
    "MonteCarloResult": "gcal.planning.monte_carlo", "Plan": "gcal.planning.plan",
    "Campaign": "gcal.io.campaign", "Noise": "gcal.io.noise", "MethodSpec": "gcal.io.methods", "METHODS": "gcal.io.methods",
    "GcalInputError": "gcal.errors",
}
__all__ = list(_API) + ["__version__"]


def _installed_version() -> str:
    """gcal's version, from the installed package's metadata (pyproject.toml).

    Read on first use: :mod:`importlib.metadata` and its scan of the installed
    distributions cost a command that prints no version some 20 ms.
    """
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("gcal")
    except PackageNotFoundError:
        return "unknown (not installed)"


def __getattr__(name):
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    if name == "__version__":
        globals()["__version__"] = _installed_version()
        return globals()["__version__"]
    raise AttributeError(f"module 'gcal' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API) | {"__version__"})
