"""Process exit codes of the ``rasidctl`` command.

The codes are part of the user interface (systemd, scripts and operators rely
on them), so they are defined once here and documented in ``README.md``.
"""

from __future__ import annotations

#: The command did what was asked.
OK = 0
#: An unexpected internal error (a bug): the message names it.
INTERNAL = 1
#: Bad input: a malformed or invalid configuration, a bad flag value.
USAGE = 2
#: The requested design cannot be computed (e.g. Riccati equation unsolvable).
DESIGN = 3
