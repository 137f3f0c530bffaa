"""``python -m gcal`` is the ``gcal`` command."""
from gcal.cli import run

run()
