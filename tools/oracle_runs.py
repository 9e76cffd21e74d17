#!/usr/bin/env python3
"""The oracle of the commissioning tables (docs/commissioning.md): each model-based law run with
the emulator's true parameters in its configuration, on the bake-off's columns of both drives
(:func:`rasidctl.studies.commissioned.run_oracle`: on the realistic drive the pendulum's values
divided by its force constant 0.95, with its true drive effects).

    python tools/oracle_runs.py [--laws lqr,vsc,ff]     # prints a markdown table per drive, ~2 min

Each cell: ``rasidctl run --clock lockstep --controller LAW --sim-profile P --true … --config
ORACLE.yaml --json`` (tip MSE [mm²]; ticks at the force limit if any).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from rasidctl.studies.bakeoff import PLANT_ERRORS, PROFILES
from rasidctl.studies.commissioned import run_oracle


def cell(run: dict) -> str:
    if run.get("exit_code") or run.get("tip_mse_mm2") is None:
        return f"trip {run.get('exit_code')}"
    text = f"{run['tip_mse_mm2']:.3g}"
    return text + (f" ({run['force_limit_ticks']} at the limit)" if run.get("force_limit_ticks") else "")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", default="lqr,vsc,ff")
    args = parser.parse_args()
    plants = [name for name, _ in PLANT_ERRORS]
    with tempfile.TemporaryDirectory() as tmp:
        for profile in PROFILES:
            print(f"\n**{profile} drive, oracle** (tip MSE [mm²])\n")
            print("| law | " + " | ".join(plants) + " |")
            print("|---|" + "---|" * len(plants))
            for law in args.laws.split(","):
                runs = [run_oracle(profile, plant, law, str(Path(tmp) / "logs"), tmp) for plant in plants]
                print(f"| `{law}` | " + " | ".join(cell(run) for run in runs) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
