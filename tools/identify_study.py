"""How well ``rasidctl identify`` measures the beam, and what that buys the loop: the tables of
docs/identification.md §5, measured.

For each true parameter set (Table 1 with ``m1, m2, I, k, b`` each changed by
a random factor in ``[1 − spread, 1 + spread]``, seeded), on the emulator
(lockstep, so every number reruns bit for bit):

1. ``rasidctl identify --clock lockstep --true … --json --out plant.yaml``:
   the errors of each identified parameter against the truth, and the
   standard errors the fit claims (the experiments of set ``i`` run the
   emulator with seeds ``10 i + 11`` and ``10 i + 12``: every set has its own noise);
2. ``rasidctl run --trajectory 55mm --clock lockstep --true …`` three times,
   the ``vsc`` law designed from (a) the identified ``plant.yaml``, (b) the
   true parameters, (c) Table 1 (what a user without identify runs): the
   tip MSE on the emulator's ground truth, and the ratio (a)/(b) — the
   issue's goal is ≤ 1.1.

``--roughness SET`` measures instead how rough the tip MSE is as a function
of the design: the ``vsc`` law designed from set ``SET``'s true parameters
with one parameter at a time changed by ``±--step`` (default 0.03 %, below
the fit's standard errors), each run against the true design's MSE — the
band any estimate's design lands in, however good (docs/identification.md §5).

``--swap SET`` (with ``--profile realistic``, where the designs differ
most) identifies set ``SET`` and runs the design from the true parameters
with one of them replaced by its identified value, and the identified
design with one replaced by its true value: which parameter's difference
decides the run.

``--controller LAW`` scores another law than ``vsc`` (``--roughness``, ``--swap``).

``--profile realistic`` runs the same on the realistic emulated drive
(friction, cogging, k_f = 0.95, a second mode, accelerometer bias and
low-pass, camera jitter): there "true" means the pendulum's own values, which
the drive's force constant makes unreachable (the identified masses, k and
b are those of the commanded force: docs/identification.md §2).

Usage::

    python tools/identify_study.py --sets 8 --spread 0.3 [--profile realistic] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

NAMES = ("m1", "m2", "I", "k", "b")
TABLE1 = {"m1": 8.0, "m2": 2.55, "I": 0.4367, "k": 32199.0, "b": 9.8863}


def rasidctl(*args: str, allow_trip: bool = False) -> dict:
    """One command's ``--json`` output (a run that trips still prints its summary: with
    ``allow_trip`` it is returned with its exit code, else it is an error)."""
    done = subprocess.run([sys.executable, "-m", "rasidctl", *args, "--json"], capture_output=True, text=True,
                          timeout=600)
    if done.returncode != 0 and not (allow_trip and done.stdout.strip()):
        raise RuntimeError(f"rasidctl {' '.join(args)} exited {done.returncode}: {done.stderr[-400:]}")
    out = json.loads(done.stdout)
    out["exit_code"] = done.returncode
    return out


def one_set(true: dict, profile: str, work: Path, seed: int, cycles: int | None = None) -> dict:
    true_flags = [f for n in NAMES for f in ("--true", f"{n}={true[n]!r}")]
    emulator = ["--clock", "lockstep", "--sim-profile", profile, *true_flags]
    plant = work / "plant.yaml"
    # each set's experiments have their own noise (emulator seeds seed, seed + 1), as on a machine;
    # the runs that score the designs all use the emulator's default seed
    ident = rasidctl("identify", *emulator, "--sim-seed", str(seed), "--out", str(plant))
    true_config = work / "true.yaml"
    true_config.write_text("plant:\n" + "".join(f"  {n}: {true[n]!r}\n" for n in NAMES))
    mse = {}
    exits = {}
    for label, config in (("identified", plant), ("true", true_config), ("table1", None)):
        extra = ["--config", str(config)] if config is not None else []
        extra += ["--cycles", str(cycles)] if cycles else []
        summary = rasidctl("run", "--trajectory", "55mm", *emulator, *extra, allow_trip=True)
        mse[label], exits[label] = summary["tip_mse_mm2"], summary["exit_code"]
    errors = {n: ident["parameters"][n] / true[n] - 1.0 for n in NAMES}
    return {"true": true, "identified": ident["parameters"], "errors": errors,
            "relative_stderr": ident["relative_stderr"], "fit_percent": ident["fit_percent"],
            "clamped_hz": ident["clamped_frequency_hz"], "mse": mse, "exits": exits,
            "ratio": (mse["identified"] / mse["true"] if not exits["identified"] and not exits["true"] else None)}


def _sets(rng, count: int, spread: float) -> list:
    out = []
    for _ in range(count):
        factors = rng.uniform(1 - spread, 1 + spread, len(NAMES))
        out.append({n: float(f"{TABLE1[n] * f:.6g}") for n, f in zip(NAMES, factors)})
    return out


def _scorer(true: dict, args, tmp: str):
    """``score(plant) -> summary`` of the 55 mm run of ``args.controller`` designed from ``plant`` on ``true``."""
    flags = ["--clock", "lockstep", "--sim-profile", args.profile,
             *[f for n in NAMES for f in ("--true", f"{n}={true[n]!r}")]]

    def score(plant: dict) -> dict:
        config = Path(tmp) / "plant.yaml"
        config.write_text("plant:\n" + "".join(f"  {n}: {plant[n]!r}\n" for n in NAMES))
        cycles = ["--cycles", str(args.cycles)] if args.cycles else []
        return rasidctl("run", "--trajectory", "55mm", "--controller", args.controller, *flags, *cycles,
                        "--config", str(config), allow_trip=True)
    return flags, score


def swap(rng, args) -> int:
    true = _sets(rng, args.swap + 1, args.spread)[args.swap]
    with tempfile.TemporaryDirectory() as tmp:
        flags, score = _scorer(true, args, tmp)
        ident = rasidctl("identify", *flags, "--sim-seed", str(10 * args.swap + 11))["parameters"]

        def show(label: str, plant: dict) -> None:
            s = score(plant)
            print(f"  {label:<28} {s['exit_reason'][:40]:<40} tip MSE {s['tip_mse_mm2']} mm^2, "
                  f"peak {s['peak_force_N']:.1f} N", flush=True)
        print(f"set {args.swap} {true} ({args.profile}); identified {ident}")
        show("true", true)
        show("identified", ident)
        for name in NAMES:
            show(f"true, {name} identified", dict(true, **{name: ident[name]}))
        for name in NAMES:
            show(f"identified, {name} true", dict(ident, **{name: true[name]}))
    return 0


def roughness(rng, args) -> int:
    true = _sets(rng, args.roughness + 1, args.spread)[args.roughness]
    with tempfile.TemporaryDirectory() as tmp:
        _, score = _scorer(true, args, tmp)

        def mse(plant: dict) -> float:
            return score(plant)["tip_mse_mm2"]
        base = mse(true)
        print(f"set {args.roughness} {true} ({args.controller}): the true design's tip MSE {base:.4e} mm^2")
        ratios = []
        for name in NAMES:
            for sign in (1, -1):
                plant = dict(true, **{name: true[name] * (1 + sign * args.step)})
                ratios.append(mse(plant) / base)
                print(f"  {name} {sign * 100 * args.step:+.3f} %: MSE / true design's {ratios[-1]:.3f}", flush=True)
    print(f"ratios {min(ratios):.3f} … {max(ratios):.3f}, median {np.median(ratios):.3f}, "
          f"{sum(r > 1.1 for r in ratios)} of {len(ratios)} above 1.1")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=8)
    parser.add_argument("--spread", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--profile", default="ideal")
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--cycles", type=int, default=None,
                        help="score on --cycles N of the 55 mm move (default the preset's): a longer run averages "
                             "the roughness out")
    parser.add_argument("--roughness", type=int, metavar="SET", help="the design roughness around set SET")
    parser.add_argument("--swap", type=int, metavar="SET", help="one parameter at a time, true <-> identified")
    parser.add_argument("--controller", default="vsc")
    parser.add_argument("--step", type=float, default=3e-4, help="relative change of --roughness (default 3e-4)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    if args.roughness is not None:
        return roughness(rng, args)
    if args.swap is not None:
        return swap(rng, args)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, true in enumerate(_sets(rng, args.sets, args.spread)):
            work = Path(tmp) / f"set{i}"
            work.mkdir()
            row = one_set(true, args.profile, work, seed=10 * i + 11, cycles=args.cycles)
            rows.append(row)
            errs = " ".join(f"{n} {100 * row['errors'][n]:+6.2f}%" for n in NAMES)
            cells = " ".join(f"{label} " + (f"{row['mse'][label]:.3e}" if row["mse"][label] is not None else "-")
                             + (f" (trip {row['exits'][label]})" if row["exits"][label] else "")
                             for label in ("identified", "true", "table1"))
            ratio = f"{row['ratio']:.3f}" if row["ratio"] is not None else "-"
            print(f"set {i}: {errs} | MSE {cells} ratio {ratio}", flush=True)
    print()
    print(f"profile {args.profile}, {args.sets} sets, factors in [{1 - args.spread:g}, {1 + args.spread:g}], "
          f"seed {args.seed}, scored on {f'{args.cycles} cycles of ' if args.cycles else ''}the 55 mm move")
    print(f"{'':<12}" + "".join(f"{n:>10}" for n in NAMES))
    worst = {n: max(abs(r["errors"][n]) for r in rows) for n in NAMES}
    rms = {n: float(np.sqrt(np.mean([r["errors"][n] ** 2 for r in rows]))) for n in NAMES}
    claimed = {n: float(np.sqrt(np.mean([r["relative_stderr"][n] ** 2 for r in rows]))) for n in NAMES}
    for label, values in (("worst |err|", worst), ("RMS err", rms), ("RMS stderr", claimed)):
        print(f"{label:<12}" + "".join(f"{100 * values[n]:>9.2f}%" for n in NAMES))
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    trips = {label: sum(1 for r in rows if r["exits"][label]) for label in ("identified", "true", "table1")}
    table1 = [r["mse"]["table1"] / r["mse"]["true"] for r in rows if not r["exits"]["table1"] and not r["exits"]["true"]]
    print("runs that tripped: " + ", ".join(f"{label} design {n} of {len(rows)}" for label, n in trips.items()))
    if ratios:
        print(f"tip MSE identified/true: max {max(ratios):.3f}, median {np.median(ratios):.3f}, "
              f"{sum(r > 1.1 for r in ratios)} of {len(ratios)} above 1.1")
    if table1:
        print(f"tip MSE Table 1/true: max {max(table1):.1f}, median {np.median(table1):.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
