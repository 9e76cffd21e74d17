"""``python -m sim_device`` is ``rasid-sim``."""

import sys

from .cli import main

sys.exit(main())
