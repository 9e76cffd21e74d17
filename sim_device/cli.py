"""``rasid-sim``: the emulated RASID drive on a pty (not yet implemented)."""

from __future__ import annotations

import sys
from typing import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; the emulator arrives with its own issue."""
    sys.stderr.write("rasid-sim: not yet implemented\n")
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
