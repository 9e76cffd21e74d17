#!/usr/bin/env python3
"""The oracle of the commissioning tables (docs/commissioning.md): each law run with the
emulator's true parameters in its configuration, on the five bake-off columns of both drives.

The realistic drive's true plant is the pendulum's own values divided by its force constant
k_f = 0.95 (the commanded-force units the loop works in), with its true drive effects (bias
0.1 m/s², Coulomb 4/0.95 N, viscous 15/0.95 N s/m); the ideal drive's is the true plant itself.

    python tools/oracle_runs.py [--laws lqr,vsc,ff]     # prints a markdown table, ~2 min

Each cell: ``rasidctl run --trajectory 55mm --clock lockstep --sim-profile P --true … --config
ORACLE.yaml --controller LAW --json`` (tip MSE [mm²]; ticks at the force limit if any).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

TABLE1 = {"m1": 8.0, "m2": 2.55, "I": 0.4367, "k": 32199.0, "b": 9.8863, "L": 0.526, "r": 0.377}
COLUMNS = {"nominal": {}, "m2 +10.5 %": {"m2": 2.81775}, "m2 +15.8 %": {"m2": 2.953},
           "k −20 %": {"k": 25759.2}, "k +20 %": {"k": 38638.8}}
#: (profile, force constant, the drive's true effects in commanded units)
DRIVES = (("ideal", 1.0, {}),
          ("realistic", 0.95, {"accel_bias": 0.1, "friction_coulomb": 4.0 / 0.95, "friction_viscous": 15.0 / 0.95}))


def oracle_file(directory: Path, profile: str, k_f: float, drive: dict, true: dict) -> Path:
    plant = {name: value / k_f if name not in ("L", "r") else value for name, value in {**TABLE1, **true}.items()}
    path = directory / f"oracle-{profile}-{'-'.join(f'{n}{v}' for n, v in true.items()) or 'nominal'}.yaml"
    text = "plant:\n" + "".join(f"  {n}: {v!r}\n" for n, v in plant.items())
    if drive:
        text += "drive:\n" + "".join(f"  {n}: {v!r}\n" for n, v in drive.items())
    path.write_text(text)
    return path


def cell(profile: str, true: dict, config: Path, law: str) -> str:
    flags = [flag for name, value in true.items() for flag in ("--true", f"{name}={value}")]
    done = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--trajectory", "55mm", "--clock", "lockstep",
                           "--sim-profile", profile, *flags, "--config", str(config), "--controller", law, "--json"],
                          capture_output=True, text=True, timeout=600)
    summary = json.loads(done.stdout)
    if summary["exit_code"]:
        return f"trip {summary['exit_code']}"
    text = f"{summary['tip_mse_mm2']:.3g}"
    return text + (f" ({summary['force_limit_ticks']} at the limit)" if summary.get("force_limit_ticks") else "")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", default="lqr,vsc,ff")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for profile, k_f, drive in DRIVES:
            print(f"\n**{profile} drive, oracle** (tip MSE [mm²])\n")
            print("| law | " + " | ".join(COLUMNS) + " |")
            print("|---|" + "---|" * len(COLUMNS))
            for law in args.laws.split(","):
                cells = [cell(profile, true, oracle_file(Path(tmp), profile, k_f, drive, true), law)
                         for true in COLUMNS.values()]
                print(f"| `{law}` | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
