"""``python -m gcal`` is the ``gcal`` command."""
import sys

from gcal.cli import main

sys.exit(main())
