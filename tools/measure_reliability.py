"""Measurements behind docs/reliability.md (run as a script; prints tables).

    python tools/measure_reliability.py stop [--jerk 300] [--decel 5] [--at 40 90 130]
    python tools/measure_reliability.py telemetry-loss [--runs 5]

``stop``: the host's controlled stop in a closed loop in-process — the
daemon's own :class:`rasidctl.runtime.loop.ControlLoop` against the drive-like
PD plant (:class:`rasidctl.sim.plants.SetpointInterpolatingPD`: 10 kHz PD on a
1 µm encoder, the pendulum model), a stop requested ``--at`` milliseconds into
the first move of the 55 mm trajectory. Deterministic; the same script runs
on an older checkout (``PYTHONPATH=<checkout>``) for a before/after table.

``telemetry-loss``: ``rasidctl run`` on the realtime emulator with
``--record``, SIGKILLed at a random moment of the move; the loss is the wall
time between the kill and the last row that reached the file, measured as
``(kill − enabled) − t_last`` (``t`` counts ticks of 1 ms from the first
enabled sample, the ``enabled`` log line stamps that moment).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime

import numpy as np


def _stop(args) -> None:
    from firmware_protocol import DriveState, Frame, HelloAck, Sensor, SensorFlag

    from rasidctl.config import load_config
    from rasidctl.estimator import build_estimator
    from rasidctl.method.laws import build_law
    from rasidctl.method.model import pendulum_state_space
    from rasidctl.runtime.loop import ControlLoop, Phase
    from rasidctl.runtime.units import DeviceUnits
    from rasidctl.sim.plants import SetpointInterpolatingPD
    from rasidctl.method.trajectory import resolve

    class Link:
        def send(self, message):
            return True

        def send_values(self, cls, *values):
            return len(values)

        def stats(self):
            return {}

    ack = HelloAck(version_major=1, version_minor=0, accepted=1, session=1, device_serial=1, device_name="M",
                   tick_rate_hz=1000, pd_rate_hz=10000, encoder_nm_per_count=1000, accel_ng_per_lsb=122070,
                   accel_range_mg=4000, watchdog_ticks=5, force_limit_mn=100000, kp_n_per_m=150000.0,
                   kd_ns_per_m=1200.0, travel_min_counts=-50000, travel_max_counts=150000, camera_rate_mhz=0,
                   camera_delay_us=0)
    config = load_config()
    runtime = config.runtime
    if hasattr(runtime, "stop_jerk") and args.jerk is not None:
        runtime = dataclasses.replace(runtime, stop_jerk=args.jerk)
    if args.decel is not None:
        runtime = dataclasses.replace(runtime, stop_deceleration=args.decel)
    config = dataclasses.replace(config, runtime=runtime)
    ss = pendulum_state_space(config.plant)
    lsb = 122070e-9 * 9.80665
    dwell = round(config.trajectory.dwell * config.rates.control_hz)
    print(f"stop_jerk {getattr(runtime, 'stop_jerk', 'n/a')} m/s^3, stop_deceleration {runtime.stop_deceleration} m/s^2")
    print(f"{'at [ms]':>8} {'v0 [m/s]':>9} {'peak F [N]':>10} {'peak |a1| [m/s2]':>16} {'max |x2-x1| [mm]':>16} "
          f"{'tip p-p at end [mm]':>19} {'v1 at end [mm/s]':>16} {'moved [mm]':>10} {'ticks':>6}")
    for at in args.at:
        plant = SetpointInterpolatingPD(ss, config.pd, config.rates.control_period, config.rates.pd_substeps,
                                        config.actuator.force_limit, 1e-6)
        loop = ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                           build_estimator(config), DeviceUnits.from_hello_ack(ack), Link())
        k, target, rows = 0, 0.0, []

        def sensor():
            x = plant.state
            accel = float(ss.A[3] @ np.array(x)) + float(ss.B[3, 0]) * plant.last_force
            return Sensor(tick=1000 + k, encoder_counts=round(x[0] / 1e-6), accel_raw=round(accel / lsb),
                          state=DriveState.ENABLED, flags=SensorFlag.SETPOINT_VALID, fault_flags=0,
                          sp_applied_tick=0, sp_for_tick=0, force_mn=round(plant.last_force * 1e3),
                          force_mean_mn=round(plant.mean_force * 1e3))

        loop.start(sensor())
        stop_at = loop.run_start + dwell + at
        while loop.phase is not Phase.DONE and k < 5000:
            if k == stop_at:
                loop.request_stop("SIGTERM")
            loop.on_frames([Frame(seq=0, message=sensor())], 0.0)
            target = loop.schedule.get(k, target)
            plant.advance(0.0, target)
            rows.append((k, *plant.state, plant.peak_force))
            plant.peak_force = 0.0
            k += 1
        r = np.array(rows)
        i = int(np.searchsorted(r[:, 0], stop_at))
        after = r[i:]
        accel = np.diff(r[:, 3]) * config.rates.control_hz
        print(f"{at:>8} {r[i, 3]:>9.3f} {after[:, 5].max():>10.1f} {np.abs(accel[i:]).max():>16.2f} "
              f"{1e3 * np.abs(after[:, 2] - after[:, 1]).max():>16.3f} {1e3 * np.ptp(r[-50:, 2] - r[-50:, 1]):>19.4f} "
              f"{1e3 * r[-1, 3]:>16.2f} {1e3 * (after[-1, 1] - after[0, 1]):>+10.2f} {len(after):>6}")


def _stamp(line: str) -> float:
    return datetime.fromisoformat(json.loads(line)["timestamp"].replace("Z", "+00:00")).timestamp()


def _telemetry_loss(args) -> None:
    rng = random.Random(args.seed)
    print(f"{'run':>4} {'killed after [s]':>16} {'rows on disk':>12} {'lost [ms]':>10} {'last row whole':>14}")
    losses = []
    for run in range(args.runs):
        folder = tempfile.mkdtemp(prefix="loss-")
        record = os.path.join(folder, "run.csv")
        proc = subprocess.Popen([sys.executable, "-m", "rasidctl", "run", "--json", "--cycles", "2", "--record", record],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        enabled = None
        for line in proc.stderr:
            if '"enabled"' in line:
                enabled = _stamp(line)
                break
        if enabled is None:
            proc.kill()
            print(f"{run:>4} the run never enabled the drive")
            continue
        time.sleep(0.3 + rng.random() * 1.5)  # somewhere in the move
        killed = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
        lines = open(record).read().splitlines()
        whole = lines[-1].count(",") == lines[0].count(",")
        last_t = float(lines[-1].split(",")[0]) if len(lines) > 1 else 0.0
        lost = 1e3 * ((killed - enabled) - last_t)
        losses.append(lost)
        print(f"{run:>4} {killed - enabled:>16.3f} {len(lines) - 1:>12} {lost:>10.1f} {str(whole):>14}")
        subprocess.run(["pkill", "-f", f"rasidctl-emulator-"], check=False)  # the orphaned emulator
    if losses:
        print(f"lost [ms]: median {np.median(losses):.1f}, max {max(losses):.1f} (flush interval 100 ms)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    stop = sub.add_parser("stop")
    stop.add_argument("--jerk", type=float, default=None)
    stop.add_argument("--decel", type=float, default=None)
    stop.add_argument("--at", type=int, nargs="+", default=[40, 90, 130])
    loss = sub.add_parser("telemetry-loss")
    loss.add_argument("--runs", type=int, default=5)
    loss.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    {"stop": _stop, "telemetry-loss": _telemetry_loss}[args.what](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
