"""``python -m hetuav_ros.cli``: the ``hetuav`` command line."""

import sys

from .main import main

sys.exit(main())
