"""``python -m pt1300_dynamics.cli``: the ``pt1300`` command."""

import sys

from . import main

sys.exit(main())
