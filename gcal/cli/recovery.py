"""Before a command reads anything: finish the killed commits that touch its inputs' and outputs' directories."""
from pathlib import Path

from gcal.cli.common import truth_path
from gcal.io.journal import recover

# Every option that names a file or directory the command reads or writes (``robot`` is export's ROBOT.toml).
PATH_OPTIONS = ("robot", "data", "order", "plan", "candidates", "out", "json", "truth", "robot_out", "plots")


def recover_before_reading(args) -> None:
    """Roll forward (or back) every pending journal in the directories of the paths ``args`` names.

    A directory output (``--plots D``) is committed from ``D``'s parent, so
    that is the directory recovered. Raises GcalInputError naming a journal
    that cannot be resolved.
    """
    paths = [getattr(args, name) for name in PATH_OPTIONS if isinstance(getattr(args, name, None), str)]
    if args.command == "simulate" and getattr(args, "out", None):
        paths.append(truth_path(args))
    dirs = {Path(p).absolute().parent for p in paths if p.strip() and "\0" not in p}
    recover(dirs)
