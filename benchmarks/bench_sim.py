"""Offline simulation speed: multiples of real time, and the robustness sweep.

Run as a script (``python benchmarks/bench_sim.py``); prints a markdown table.
Baselines measured in the same run:

* ``numpy baseline``: the same level-1 loop written the obvious way with numpy
  (``E = X - Xd; sigma = S @ E; K = where(...); X = Ad @ X + Bd * u``) —
  what the unrolled scalar controller and plant are measured against;
* ``explicit sub-steps``: level 2 with the 10 PD sub-steps computed one by
  one (the reference implementation) instead of the lifted map.

Goals (issue 3): level 1 ≥ 200× real time, level 2 ≥ 100×, sweep ≤ 30 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from rasidctl.config import load_config
from rasidctl.method.design import design_vsc
from rasidctl.method.laws import build_law
from rasidctl.sim.loop import build_plant, simulate
from rasidctl.studies.robustness import robustness_sweep
from rasidctl.method.trajectory import resolve


def numpy_baseline(config, design, trajectory) -> None:
    t, x_d, v_d, _ = trajectory.sampled(config.rates.control_hz)
    Ad, Bd = design.discrete.Ad, design.discrete.Bd[:, 0]
    S, alpha, beta = design.S, design.alpha, design.beta
    X = np.zeros(4)
    limit = config.actuator.force_limit
    for k in range(t.size):
        E = X - np.array([x_d[k], x_d[k], v_d[k], v_d[k]])
        sigma = S @ E
        K = np.where(sigma * E > 0, alpha, beta)
        u = float(np.clip(K @ E, -limit, limit))
        X = Ad @ X + Bd * u


class SubstepPlant:
    """Wraps a level-2 plant so that ``advance`` runs the explicit sub-steps."""

    def __init__(self, plant):
        self.plant = plant

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def advance(self, u, r):
        return self.plant.advance_substeps(u, r)


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sweep-step", type=float, default=1.0)
    args = parser.parse_args()

    config = load_config()
    design = design_vsc(config)
    trajectory = resolve("55mm", config)
    duration = trajectory.duration
    rate = config.rates.control_hz

    def run(level, pd_model="paper", substeps=False):
        plant = build_plant(config, level, pd_model=pd_model)
        if substeps:
            plant = SubstepPlant(plant)
        law = build_law(config, "vsc-paper", trajectory, design)
        return lambda: simulate(law.controller, plant, law.reference, rate, level)

    cases = [
        ("level 1 (unrolled scalar)", run(1)),
        ("level 1 numpy baseline", lambda: numpy_baseline(config, design, trajectory)),
        ("level 2 paper PD, lifted", run(2, "paper")),
        ("level 2 paper PD, explicit sub-steps", run(2, "paper", substeps=True)),
        ("level 2 rasid PD, lifted", run(2, "rasid")),
        ("level 2 rasid PD, explicit sub-steps", run(2, "rasid", substeps=True)),
    ]
    print(f"trajectory 55mm: {duration:.3f} s simulated, {int(duration * rate) + 1} ticks; best of {args.repeats}")
    print()
    print("| case | best [ms] | median [ms] | × real time (best) |")
    print("|---|---:|---:|---:|")
    speeds = {}
    for name, fn in cases:
        best, median = best_of(fn, args.repeats)
        speeds[name] = duration / best
        print(f"| {name} | {1e3 * best:.1f} | {1e3 * median:.1f} | {duration / best:.0f} |")
    print()
    print("| ratio | value |")
    print("|---|---:|")
    print(f"| level 1 scalar / numpy baseline | {speeds['level 1 (unrolled scalar)'] / speeds['level 1 numpy baseline']:.1f}× |")
    print(f"| level 2 paper lifted / sub-steps | {speeds['level 2 paper PD, lifted'] / speeds['level 2 paper PD, explicit sub-steps']:.1f}× |")
    print(f"| level 2 rasid lifted / sub-steps | {speeds['level 2 rasid PD, lifted'] / speeds['level 2 rasid PD, explicit sub-steps']:.1f}× |")

    print()
    cores = os.cpu_count()
    walls = {}
    for executor in ("process", "serial"):
        start = time.perf_counter()
        result = robustness_sweep(config, trajectory, step_pct=args.sweep_step, executor=executor, progress=False)
        walls[executor] = time.perf_counter() - start
    runs = len(result.factors) * len(result.errors_mm)
    print("| robustness sweep | runs | wall [s] |")
    print("|---|---:|---:|")
    print(f"| {args.sweep_step:g} % grid, {cores} processes | {runs} | {walls['process']:.1f} |")
    print(f"| {args.sweep_step:g} % grid, serial (baseline) | {runs} | {walls['serial']:.1f} |")
    print(f"| speed-up of the process pool | | {walls['serial'] / walls['process']:.2f}× |")


if __name__ == "__main__":
    main()
