"""``python -m hetuav_ros``: the ``hetuav`` command line (``hetuav_ros/cli/``)."""

import sys

from .cli import main

sys.exit(main())
