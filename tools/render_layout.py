#!/usr/bin/env python3
"""Draw deploy/foxglove-layout.json's panels from an MCAP recording (where no viewer can run).

    python tools/render_layout.py run.mcap -o docs/figures/telemetry_layout.png [--layout deploy/foxglove-layout.json]

Prints the points drawn per signal (``rasidctl.output.layout_figure``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rasidctl.output.layout_figure import render  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording")
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--layout", default=str(ROOT / "deploy" / "foxglove-layout.json"))
    parser.add_argument("--title", default=None)
    args = parser.parse_args(argv)
    for signal, points in render(args.layout, args.recording, args.output, args.title).items():
        print(f"{signal:45} {points:8d} points")
    return 0


if __name__ == "__main__":
    sys.exit(main())
