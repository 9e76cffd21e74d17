#!/usr/bin/env python3
"""The learning's measurements (docs/learning.md): ``rasidctl run`` on the lockstep emulator,
the same runs with ``control.learning`` on and off, per-cycle tip MSE on the emulator's truth.

    python tools/learning_runs.py seeds    [--cycles 20] [--seeds 1,2,3,4] [--gain G]   # tip +15.8 %, ~2 min
    python tools/learning_runs.py columns  [--cycles 50] [--gain G]                     # every column, ~2 min
    python tools/learning_runs.py laws     [--cycles 20]                                # lqr, vsc, ff, ~1 min
    python tools/learning_runs.py service  [--jobs-n 12] [--cycles 2]                    # jobs on rasidctl serve
    python tools/learning_runs.py convergence                                             # Table 3's corners, ~10 s

``seeds``: the realistic drive with the tip 15.8 % heavier than the host's model, once with the
shipped configuration and once with the file ``rasidctl identify`` wrote at the nominal tip (the
commissioned machine whose payload then changed), each seed on and off. ``columns``: the realistic
drive at every bake-off column, the shipped configuration, learning on and off, to see whether the
learning grows anywhere. Every run: ``rasidctl run --trajectory 55mm --clock lockstep --sim-profile
realistic --controller lqr --cycles N --sim-seed S --true … [--config F] --json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from rasidctl.config import load_config
from rasidctl.studies.bakeoff import PLANT_ERRORS

HEAVY = {"m2": 1.158}


def true_flags(factors: dict) -> list:
    plant = load_config().plant
    return [flag for name, f in factors.items() for flag in ("--true", f"{name}={getattr(plant, name) * f:g}")]


def run(cycles: int, seed: int, factors: dict, config: str | None, law: str = "lqr") -> dict:
    args = [sys.executable, "-m", "rasidctl", "run", "--trajectory", "55mm", "--clock", "lockstep", "--sim-profile",
            "realistic", "--controller", law, "--cycles", str(cycles), "--sim-seed", str(seed),
            *true_flags(factors), "--json"] + (["--config", config] if config else [])
    proc = subprocess.run(args, capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    summary = json.loads(proc.stdout) if proc.stdout.startswith("{") else {"exit_code": proc.returncode}
    learning = summary.get("learning", {})
    return {"mse": [c["tip_mse_mm2"] for c in summary.get("cycles", [])], "exit_code": summary.get("exit_code"),
            "theta": [u["theta_N"] for u in learning.get("updates", [])], "state": learning.get("state", "–"),
            "bounded": sum(1 for u in learning.get("updates", []) if u.get("bounded"))}


def mean(values) -> float:
    return sum(values) / len(values)


def write(folder: Path, name: str, text: str) -> str:
    path = folder / name
    path.write_text(text)
    return str(path)


def learning_file(folder: Path, base: str | None, gain: float | None) -> str:
    text = Path(base).read_text() if base else ""
    extra = f"    gain: {gain!r}\n" if gain is not None else ""
    return write(folder, f"learn-{'commissioned' if base else 'shipped'}.yaml",
                 text + "\ncontrol:\n  learning:\n    enabled: true\n" + extra)


def commissioned(folder: Path) -> str:
    """``rasidctl identify`` at the nominal tip on the realistic drive: the commissioned file."""
    out = folder / "commissioned.yaml"
    subprocess.run([sys.executable, "-m", "rasidctl", "identify", "--emulator", "--clock", "lockstep",
                    "--sim-profile", "realistic", "--out", str(out)], check=True, capture_output=True,
                   stdin=subprocess.DEVNULL, timeout=900)
    return str(out)


def seeds(args, folder: Path) -> None:
    base = commissioned(folder)
    setups = {"shipped": (None, learning_file(folder, None, args.gain)),
              "commissioned": (base, learning_file(folder, base, args.gain))}
    jobs = {(setup, seed, on): (args.cycles, seed, HEAVY, files[1] if on else files[0])
            for setup, files in setups.items() for seed in args.seeds for on in (False, True)}
    with ThreadPoolExecutor(args.jobs) as pool:
        results = dict(zip(jobs, pool.map(lambda a: run(*a), jobs.values())))
    n = args.cycles
    print(f"\n**Realistic drive, tip +15.8 %, lqr, {n} cycles** (tip MSE [mm²] on the truth)\n")
    print("| configuration | seed | learning | cycle 1 | cycles 6–8 | cycles 11–" + f"{n} | θ after the last update [N] |")
    print("|---|---|---|---|---|---|---|")
    for (setup, seed, on), r in results.items():
        mse = r["mse"]
        theta = f"{r['theta'][-1]:.1f}" if r["theta"] else "–"
        print(f"| {setup} | {seed} | {'on' if on else 'off'} | {mse[0]:.2e} | {mean(mse[5:8]):.2e} | "
              f"{mean(mse[10:]):.2e} | {theta} |")


def columns(args, folder: Path) -> None:
    on_file = learning_file(folder, None, args.gain)
    jobs = {(name, on): (args.cycles, 1, factors, on_file if on else None)
            for name, factors in PLANT_ERRORS for on in (False, True)}
    with ThreadPoolExecutor(args.jobs) as pool:
        results = dict(zip(jobs, pool.map(lambda a: run(*a), jobs.values())))
    n = args.cycles
    print(f"\n**Realistic drive, every column, lqr as shipped, {n} cycles, seed 1** (tip MSE [mm²])\n")
    print(f"| column | learning | cycles 1–10 | cycles 11–{n} | worst of 11–{n} | last 10 | trend 11–{n} | "
          "max abs θ [N] | state, updates at the bound |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (name, on), r in results.items():
        mse = r["mse"]
        later = mse[10:]
        half = len(later) // 2
        trend = mean(later[half:]) / mean(later[:half])
        theta = f"{max(abs(t) for t in r['theta']):.1f}" if r["theta"] else "–"
        state = f"{r['state']}, {r['bounded']}" if on else "–"
        print(f"| {name} | {'on' if on else 'off'} | {mean(mse[:10]):.2e} | {mean(later):.2e} | {max(later):.2e} | "
              f"{mean(mse[-10:]):.2e} | {trend:.2f} | {theta} | {state} |")


def laws(args, folder: Path) -> None:
    on_file = learning_file(folder, None, args.gain)
    jobs = {(law, on): (args.cycles, 1, HEAVY, on_file if on else None, law)
            for law in ("lqr", "vsc", "ff") for on in (False, True)}
    with ThreadPoolExecutor(args.jobs) as pool:
        results = dict(zip(jobs, pool.map(lambda a: run(*a), jobs.values())))
    n = args.cycles
    print(f"\n**Realistic drive, tip +15.8 %, every law that learns, as shipped, {n} cycles, seed 1** (tip MSE [mm²])\n")
    print(f"| law | learning | cycle 1 | cycles 6–8 | cycles 11–{n} |")
    print("|---|---|---|---|---|")
    for (law, on), r in results.items():
        mse = r["mse"]
        if len(mse) < n:
            print(f"| {law} | {'on' if on else 'off'} | exit {r['exit_code']} | | |")
            continue
        print(f"| {law} | {'on' if on else 'off'} | {mse[0]:.2e} | {mean(mse[5:8]):.2e} | {mean(mse[10:]):.2e} |")


def service_jobs(config: str | None, jobs: int, cycles: int, folder: Path, name: str) -> list:
    """``jobs`` jobs of ``cycles`` cycles (lqr) on one ``rasidctl serve`` of the realistic lockstep
    emulator with the tip 15.8 % heavier: each job's summary."""
    import time

    from rasidctl.service.client import Client

    socket_path = str(folder / f"{name}.sock")
    serve = subprocess.Popen([sys.executable, "-m", "rasidctl", "serve", "--emulator", "--clock", "lockstep",
                              "--sim-profile", "realistic", *true_flags(HEAVY), "--socket", socket_path]
                             + (["--config", config] if config else []),
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(socket_path, 10.0) as client:
                    if client.call("status")["drive"]["connected"]:
                        break
            except Exception:  # noqa: BLE001 - not up yet
                if time.monotonic() > deadline:
                    raise
            time.sleep(0.2)
        summaries = []
        with Client(socket_path, 60.0) as client:
            for _ in range(jobs):
                job = client.call("queue", cycles=cycles, controller="lqr")["job"]
                while True:
                    record = client.call("history", job=job)["jobs"][0]
                    if record["state"] in ("done", "failed", "cancelled"):
                        break
                    time.sleep(0.1)
                summaries.append(record["summary"])
        return summaries
    finally:
        serve.terminate()
        serve.wait(timeout=60)


def service(args, folder: Path) -> None:
    base = commissioned(folder)
    runs = {"off": service_jobs(base, args.jobs_n, args.cycles, folder, "off"),
            "on": service_jobs(learning_file(folder, base, args.gain), args.jobs_n, args.cycles, folder, "on")}
    print(f"\n**The service, commissioned at the nominal tip, the tip 15.8 % heavier: {args.jobs_n} jobs of "
          f"{args.cycles} cycles, lqr** (each job's tip MSE [mm²] as the service scores it: on the estimate, "
          "as on a drive; the service's emulator gives no truth per job)\n")
    print("| job | learning off | learning on | the estimate it started from [N] |")
    print("|---|---|---|---|")
    for i, (off, on) in enumerate(zip(runs["off"], runs["on"]), 1):
        start = (on.get("learning") or {}).get("started_from")
        begun = f"{start['estimate_N']:+.1f} ± {start['sd_N']:.1f} ({start['cycles']} cycles)" if start else "the model"
        assert off.get("scored_on") == on.get("scored_on") == "estimate"
        print(f"| {i} | {off.get('tip_mse_mm2', float('nan')):.2e} | {on.get('tip_mse_mm2', float('nan')):.2e} | "
              f"{begun} |")


def convergence(args, folder: Path) -> None:
    """``R*/R`` and the step's contraction ``|1 − γ R*/R|`` for plants the model is not."""
    import dataclasses

    from rasidctl.method.laws import build_law
    from rasidctl.method.learning import convergence_radius
    from rasidctl.method.trajectory import resolve
    from rasidctl.sim.responses import learning_plan, response_ratio

    config = load_config(None, law="lqr", document={"control": {"learning": {"enabled": True}}})
    trajectory = resolve("55mm", config, cycles=3)
    law = build_law(config, "lqr", trajectory)
    plan = learning_plan(config, law, trajectory)
    gain = config.control.learning.gain
    print("\n**The learning's step on plants the model is not** (lqr, 55 mm, the nominal model)\n")
    print(f"| true plant | R*/R | contraction at γ = {gain:g} | at γ = 1 |")
    print("|---|---|---|---|")
    corners = (("nominal", {}), ("m2 +15.8 %", {"m2": 1.158}), ("m2 −15.8 %", {"m2": 0.842}),
               ("k −20 %", {"k": 0.8}), ("k +20 %", {"k": 1.2}), ("m2 +15.8 %, k −20 %", {"m2": 1.158, "k": 0.8}),
               ("m2 +15.8 %, k +20 %", {"m2": 1.158, "k": 1.2}), ("m2 −15.8 %, k −20 %", {"m2": 0.842, "k": 0.8}),
               ("m2 −15.8 %, k +20 %", {"m2": 0.842, "k": 1.2}))
    for name, factors in corners:
        true = dataclasses.replace(config.plant, **{n: getattr(config.plant, n) * f for n, f in factors.items()})
        ratio = response_ratio(config, law, plan, true)
        print(f"| {name} | {ratio:.3f} | {convergence_radius([1.0], [ratio], gain):.3f} | "
              f"{convergence_radius([1.0], [ratio], 1.0):.3f} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("seeds", "columns", "laws", "service", "convergence"))
    parser.add_argument("--jobs-n", type=int, default=12, help="service: the jobs queued one after the other")
    parser.add_argument("--cycles", type=int)
    parser.add_argument("--seeds", default="1,2,3,4")
    parser.add_argument("--jobs", type=int, default=4)
    parser.add_argument("--gain", type=float, help="control.learning.gain (default: the configuration's)")
    args = parser.parse_args()
    args.seeds = [int(s) for s in args.seeds.split(",")]
    args.cycles = args.cycles or {"columns": 50, "service": 2}.get(args.what, 20)
    with tempfile.TemporaryDirectory() as tmp:
        {"seeds": seeds, "columns": columns, "laws": laws, "service": service,
         "convergence": convergence}[args.what](args, Path(tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())
