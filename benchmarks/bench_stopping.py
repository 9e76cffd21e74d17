#!/usr/bin/env python3
"""The host's controlled stop planner: trip-time cost, vectorised check, worst cases.

1. **Trip-time cost** -- what the 1 kHz loop pays when a trip or a signal
   starts the stop: :func:`rasidctl.method.stopping.plan_stop` from a state, then the
   setpoints of the next ``--ticks`` ticks as plain-float tuples
   (:meth:`StopProfile.ticks`), and, the alternative, one
   :meth:`StopProfile.sample` per tick.  Baseline in the same run: ruckig (the
   reference implementation, velocity interface, target v = a = 0) -- offline
   ``Ruckig(1).calculate`` + ``Trajectory.at_time`` per tick, and online
   ``Ruckig(1, 1/rate).update`` once per tick (how ruckig is usually driven).
   The states are every tick of the daemon's 55 mm trajectory (tip reference
   x, v, a), taken in turn, so every branch of the planner is timed.
2. **Pre-ENABLE check** -- the stop distance from every tick of a trajectory
   of ``--states`` ticks: :func:`rasidctl.method.stopping.stop_distance` on the
   arrays at once, against a Python loop of ``plan_stop`` and a loop of
   ruckig ``calculate`` on the same states.
3. **Worst cases for the configuration** -- ``runtime.stop_deceleration``,
   ``runtime.stop_jerk`` and the 55 mm trajectory: the largest stop distance
   and duration from the trajectory's own states, from its top speed at
   cruise, and over the box ``|v| <= v_top``, ``|a| <= amax`` (its corner).

gc is frozen and disabled while timing.  Run::

    python benchmarks/bench_stopping.py                 # ~15 s
    python benchmarks/bench_stopping.py --repeat 1000   # quicker, noisier

Not a test: nothing here asserts on time.  Prints markdown to stdout.
"""

from __future__ import annotations

import argparse
import gc
import platform
import time

import numpy as np
import ruckig
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, Trajectory

from rasidctl.method import trajectory
from rasidctl.config import load_config
from rasidctl.method.stopping import plan_stop, stop_distance, stop_extent
from rasidctl.percentiles import percentile  # nearest rank, as every table of rasidctl

CLOCK = time.perf_counter_ns


def ruckig_input(x0, v0, a0, amax, jmax) -> InputParameter:
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [x0]
    inp.current_velocity = [v0]
    inp.current_acceleration = [a0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_acceleration = [amax]
    inp.max_jerk = [jmax]
    return inp


def timed(states, bodies, repeat):
    """Per-call times [µs] of each ``body(x, v, a)``, ``repeat`` calls, states in turn.

    The bodies take turns call by call, so a burst of machine load hits all alike.
    """
    samples = np.empty((len(bodies), repeat))
    n = len(states)
    for k in range(repeat):
        x, v, a = states[k % n]
        for m, body in enumerate(bodies):
            t0 = CLOCK()
            body(x, v, a)
            samples[m, k] = (CLOCK() - t0) / 1000.0
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300, help="setpoints sampled at trip time")
    parser.add_argument("--repeat", type=int, default=5000, help="trips timed per method")
    parser.add_argument("--states", type=int, default=5000, help="states in the vectorised check")
    args = parser.parse_args()

    config = load_config()
    amax, jmax = config.runtime.stop_deceleration, config.runtime.stop_jerk
    rate = float(config.rates.control_hz)
    traj = trajectory.resolve("55mm", config)
    _, xs, vs, accs = traj.sampled(rate)
    moving = (vs != 0.0) | (accs != 0.0)  # a trip at rest plans nothing worth timing
    states = [(float(x), float(v), float(a)) for x, v, a in zip(xs[moving], vs[moving], accs[moving])]
    n_ticks, dt = args.ticks, 1.0 / rate

    def ours_batch(x, v, a):
        plan_stop(x, v, a, amax, jmax).ticks(rate, n_ticks)

    def ours_per_tick(x, v, a):
        p = plan_stop(x, v, a, amax, jmax)
        for k in range(n_ticks):
            p.sample(k * dt)

    def ours_plan(x, v, a):
        plan_stop(x, v, a, amax, jmax)

    otg_offline = Ruckig(1)

    def ruckig_offline(x, v, a):
        result_traj = Trajectory(1)
        otg_offline.calculate(ruckig_input(x, v, a, amax, jmax), result_traj)
        [result_traj.at_time(k * dt) for k in range(n_ticks)]

    def ruckig_plan(x, v, a):
        otg_offline.calculate(ruckig_input(x, v, a, amax, jmax), Trajectory(1))

    otg_online = Ruckig(1, dt)

    def ruckig_online(x, v, a):
        inp, out = ruckig_input(x, v, a, amax, jmax), OutputParameter(1)
        otg_online.reset()
        for _ in range(n_ticks):  # one setpoint per tick, also after Result.Finished
            if otg_online.update(inp, out) not in (Result.Working, Result.Finished):
                raise RuntimeError("ruckig update failed")
            out.pass_to_input(inp)

    names = [f"plan_stop + ticks({n_ticks}) (plain-float tuples)", f"plan_stop + {n_ticks} × sample(t) (scalar)",
             "plan_stop alone", f"ruckig calculate + {n_ticks} × at_time", f"ruckig online: {n_ticks} × update",
             "ruckig calculate alone"]
    bodies = [ours_batch, ours_per_tick, ours_plan, ruckig_offline, ruckig_online, ruckig_plan]
    timed(states, bodies, 100)  # warm up
    gc.collect()
    gc.freeze()
    gc.disable()
    rows = list(zip(names, timed(states, bodies, args.repeat)))
    gc.enable()
    gc.unfreeze()

    print(f"Python {platform.python_version()}, numpy {np.__version__}, ruckig {ruckig.__version__}, "
          f"amax {amax:g} m/s², jmax {jmax:g} m/s³, {rate:g} Hz; "
          f"states: the {len(states)} moving ticks of 55mm; {args.repeat} trips per method")
    print()
    print("### Trip-time cost")
    print()
    print("| method | p50 [µs] | p99 [µs] | max [µs] | p50 / ours |")
    print("|---|---:|---:|---:|---:|")
    base = percentile(rows[0][1], 50)
    for name, samples in rows:
        p50, p99 = percentile(samples, 50), percentile(samples, 99)
        print(f"| {name} | {p50:.1f} | {p99:.1f} | {samples.max():.1f} | {p50 / base:.2f}× |")
    ratio = percentile(rows[3][1], 50) / base
    print()
    print(f"ruckig offline / ours (plan + {n_ticks} ticks, p50): {ratio:.1f}×; "
          f"plan alone: {percentile(rows[5][1], 50) / percentile(rows[2][1], 50):.1f}×")

    # ------------------------------------------------------ vectorised check
    rng = np.random.default_rng(13)
    n = args.states
    idx = rng.integers(0, len(states), n)
    v, a = vs[idx], accs[idx]
    t0 = CLOCK()
    rounds = 50
    for _ in range(rounds):
        stop_distance(v, a, amax, jmax, with_duration=True)
    t_vec = (CLOCK() - t0) / 1e3 / rounds
    t0 = CLOCK()
    for _ in range(rounds):
        stop_extent(v, a, amax, jmax)
    t_ext = (CLOCK() - t0) / 1e3 / rounds
    t0 = CLOCK()
    loop = [plan_stop(0.0, float(vi), float(ai), amax, jmax).distance for vi, ai in zip(v, a)]
    t_loop = (CLOCK() - t0) / 1e3
    t0 = CLOCK()
    for vi, ai in zip(v, a):
        otg_offline.calculate(ruckig_input(0.0, float(vi), float(ai), amax, jmax), Trajectory(1))
    t_rk = (CLOCK() - t0) / 1e3
    same = np.array_equal(stop_distance(v, a, amax, jmax), np.array(loop))
    print()
    print(f"### Stop distance from {n} states at once (pre-ENABLE check)")
    print()
    print("| method | total [µs] | per state [µs] | / vectorised |")
    print("|---|---:|---:|---:|")
    for name, total in (("stop_distance (numpy, with duration)", t_vec), ("stop_extent (numpy)", t_ext),
                        ("loop of plan_stop", t_loop), ("loop of ruckig calculate", t_rk)):
        print(f"| {name} | {total:.0f} | {total / n:.3f} | {total / t_vec:.1f}× |")
    print()
    print(f"stop_distance equal to the plan_stop loop bit for bit: {same}")

    # ------------------------------------------------------------ worst cases
    d, t = stop_distance(vs, accs, amax, jmax, with_duration=True)
    low, high = stop_extent(vs, accs, amax, jmax)
    i, k = int(np.argmax(np.abs(d))), int(np.argmax(t))
    v_top = float(np.abs(vs).max())
    cruise = plan_stop(0.0, v_top, 0.0, amax, jmax)
    corner = plan_stop(0.0, v_top, amax, amax, jmax)
    print()
    print("### Worst cases (55mm trajectory, runtime.stop_deceleration / stop_jerk)")
    print()
    print("| from | v [m/s] | a [m/s²] | distance [mm] | duration [ms] |")
    print("|---|---:|---:|---:|---:|")
    print(f"| trajectory state with the longest distance | {vs[i]:.3f} | {accs[i]:.3f} | "
          f"{1e3 * d[i]:.2f} | {1e3 * t[i]:.1f} |")
    print(f"| trajectory state with the longest duration | {vs[k]:.3f} | {accs[k]:.3f} | "
          f"{1e3 * d[k]:.2f} | {1e3 * t[k]:.1f} |")
    print(f"| top speed at cruise | {v_top:.3f} | 0 | {1e3 * cruise.distance:.2f} | {1e3 * cruise.duration:.1f} |")
    print(f"| box corner (top speed, +amax) | {v_top:.3f} | {amax:g} | {1e3 * corner.distance:.2f} | "
          f"{1e3 * corner.duration:.1f} |")
    print()
    print(f"positions reached when stopping from the trajectory's states: "
          f"[{1e3 * float((xs + low).min()):.3f}, {1e3 * float((xs + high).max()):.3f}] mm "
          f"(the move spans [{1e3 * xs.min():.3f}, {1e3 * xs.max():.3f}] mm)")


if __name__ == "__main__":
    main()
