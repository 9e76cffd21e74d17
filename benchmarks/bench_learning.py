"""What the learning across cycles (control.learning) costs the loop.

Run as a script (``python benchmarks/bench_learning.py [--rounds 20]``); prints a markdown table.

* ``update``: one cycle's update at its tick — the camera fit, the estimate, and the next
  cycle's reference rows rewritten (:meth:`rasidctl.runtime.loop.ControlLoop._learn`'s work), once
  per cycle, after that tick's setpoint is out;
* baseline, measured in the same run: ``a control tick``, the daemon's per-tick work between a
  sample and a setpoint (the tick pipeline's predict and command, :class:`rasidctl.tick.pipeline.TickPipeline`);
* ``plan``: the stand-in's responses, once per run before it connects
  (:func:`rasidctl.sim.responses.learning_plan`).
"""

from __future__ import annotations

import argparse
import statistics
import time

from rasidctl.config import load_config
from rasidctl.estimator import build_estimator
from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.method.laws import build_law
from rasidctl.method.learning import CycleLearner
from rasidctl.method.trajectory import resolve
from rasidctl.sim.responses import learning_plan
from rasidctl.tick.pipeline import TickPipeline


def update_once(plan, reference) -> tuple[float, int]:
    """One update with a cycle's camera frames, and the rows it returns written: ([s], rows)."""
    learner = CycleLearner(plan, run_start=500, lead=6)
    for row in range(0, plan.cycle_starts[1], 33):
        learner.camera(500 + row, float(plan.tip[row]) + 1e-5)
    rows = [reference[0]] * (len(reference) + 500)
    start = time.perf_counter()
    first, forces = learner.update(learner.due)
    for i, force in enumerate(forces.tolist(), first):
        state, f_ff = reference[i]
        rows[500 + i] = (state, f_ff + force)
    return time.perf_counter() - start, forces.size


def tick_once(pipe, k: int, reference) -> float:
    """The pipeline's work of one tick: fuse, predict, command, sent [s]."""
    start = time.perf_counter()
    pipe.fuse(k, 0.0, 0.0, 0.0, 0.0)
    state = pipe.predict(k)
    ref, f_ff = reference[min(k + 6, len(reference) - 1)]
    u, r = pipe.command(state, ref, f_ff)
    pipe.sent(k + 6, r, u)
    pipe.prepare_next()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args()
    config = load_config(None, law="lqr", document={"control": {"learning": {"enabled": True}}})
    trajectory = resolve("55mm", config, cycles=8)
    law = build_law(config, "lqr", trajectory)
    reference = law.reference.rows()
    plans = []
    for _ in range(3):
        start = time.perf_counter()
        plan = learning_plan(config, law, trajectory)
        plans.append(time.perf_counter() - start)
    runs = [update_once(plan, reference) for _ in range(args.rounds)]
    updates, written = [seconds for seconds, _ in runs], runs[0][1]
    pipe = TickPipeline(build_law(config, "lqr", trajectory), build_estimator(config), 6,
                        PDPredictor(config.plant, config.pd, config.rates.control_period, config.rates.pd_substeps))
    pipe.reset((0.0, 0.0, 0.0, 0.0))
    ticks = [tick_once(pipe, k, reference) for k in range(2000)][200:]
    tick = statistics.median(ticks)
    update = statistics.median(updates)
    print("| what | median | max | ratio to a control tick (median) |")
    print("|---|---|---|---|")
    print(f"| a control tick (baseline) | {1e6 * tick:.1f} µs | {1e6 * max(ticks):.1f} µs | 1 |")
    print(f"| update, once a cycle ({written} rows rewritten) | {1e6 * update:.0f} µs | "
          f"{1e6 * max(updates):.0f} µs | {update / tick:.1f} |")
    print(f"| plan, once a run (8 cycles of 55 mm) | {statistics.median(plans):.3f} s | {max(plans):.3f} s | – |")


if __name__ == "__main__":
    main()
