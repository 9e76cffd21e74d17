"""``python -m rasidctl`` runs the command line."""

import sys

from rasidctl.cli import main

sys.exit(main())
