#!/usr/bin/env python3
"""``rasidctl run`` (the 1 kHz controller daemon): tick cost, reply latency, missed ticks.

1. **Tick compute cost** -- the pure per-tick work of
   :class:`rasidctl.runtime.loop.ControlLoop` for one read's frames, through
   its public entry ``ControlLoop.on_frames`` (the checks of each frame, the
   tick pipeline :class:`rasidctl.tick.pipeline.TickPipeline`: estimator step,
   PD-loop prediction over the loop delay, control law, Eq. 13; SETPOINT
   build + encode + "send"; the monitors), in-process, no I/O.  The SENSOR/CAMERA/STATUS frames are model-consistent:
   they come from the emulator's own pure drive (:class:`sim_device.drive.Drive`,
   true plant, 10 kHz PD, sensor noise) in closed loop with the loop's
   setpoints (zero transport latency), framed and decoded with
   ``firmware_protocol`` outside the timed region.  The fake link encodes each
   SETPOINT with :class:`firmware_protocol.FrameEncoder` and discards the
   bytes.  The recorded inputs are then replayed through each stage alone
   (estimator, PD prediction, law, SETPOINT encode) so the table shows where
   the time goes.  Baseline in the same run: filterpy 2.0.0 ``KalmanFilter``
   predict + update (dim_x=5 with the disturbance state, dim_z=2) plus a numpy
   dot-product law per tick, on the same measurements, timed in blocks of 500
   ticks interleaved with the loop's warm replay (so that a drift of the
   machine's speed falls on both alike).  gc is frozen and disabled while timing, as in
   the daemon (which collects generation 0 once a second, as here).
2. **Reply latency seen by the drive** -- this process plays the drive on a
   pty: ``rasid-sim``'s own realtime runner (:class:`sim_device.clocks.RealtimeRunner`
   on a :class:`sim_device.link.PtyLink`: 1 kHz absolute deadlines, select until
   ``--spin`` before the deadline, then spin; a wake-up more than 2 ms late
   re-anchors the clock), with no USB latency model, timed by a wrapper of its
   link (``daemon_bench_pty.MeasuringLink``).  Latency = from just before the
   ``write`` of SENSOR(k) to the read that completes ``SETPOINT(for_tick=k)``.
   Hosts, one after the other:

   * **echo** -- a subprocess (this script, ``--role echo``) that opens the
     pty slave, reads with asyncio ``add_reader`` + ``FrameDecoder`` and
     answers every SENSOR at once with a constant SETPOINT (only
     ``for_tick`` varies) from ``FrameEncoder``; no estimator, no control.
     The drive is enabled by this process.
   * **daemon** -- the real ``python -m rasidctl run --device <pty slave>
     --json``: handshake (HELLO → ``answer_hello`` via the drive),
     constants check, ENABLE, settle, trajectory (enough cycles of 55 mm to
     outlast the window), then SIGINT → controlled stop → DISABLE.

   The window starts ``--warmup`` s after the drive is ENABLED and lasts
   ``--seconds`` of drive ticks.
3. **Missed ticks** -- over the same windows: SENSOR ticks whose SETPOINT did
   not come back before the next SENSOR was written (late) or at all (never),
   per minute, daemon / echo.  The drive's own count of ticks without a new
   setpoint (``SETPOINT_MISSED``) is shown beside it.  The drive keeps its own
   watchdog (5 ticks; on the plan, a silent host trips it only after
   ``drive.host_silence``, 0.25 s) unless ``--watchdog-ticks`` says otherwise (the
   daemon's motion check then counts the longer watchdog in its worst-case stop);
   runs of consecutive misses that would have tripped a 5- or 20-tick watchdog are
   counted.

Machine noise is reported alongside: how late the drive side's own 1 kHz
writer woke and wrote (p50/p99/max), its freezes, and how busy all CPUs were
(``/proc/stat``, including steal) during each window.  The two hosts run one
after the other, so a change in the machine's load between them shows up in
the ratios.

Run::

    python benchmarks/bench_daemon.py                         # ~2 min: 4 rounds of 10 s each
    python benchmarks/bench_daemon.py --rounds 1 --seconds 5  # quick, noisier

Not a test: nothing here asserts on time.  Prints markdown to stdout.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# the helpers beside this script; daemon_bench_pty also puts a checkout without
# `pip install -e .` on the path
sys.path.insert(0, str(Path(__file__).resolve().parent))
from daemon_bench_report import report_link, report_rounds  # noqa: E402
from daemon_bench_pty import (  # noqa: E402
    ENABLED,
    SESSION,
    pct,
    fmt,
    table,
    make_drive,
    stop_children,
    cycles_for,
    run_daemon,
    run_echo,
    pin_drive_and_hosts,
)
from firmware_protocol import (  # noqa: E402
    Camera, Direction, Enable, FrameDecoder, FrameEncoder, Plan, Sensor, Setpoint, make_hello, plan_depth,
)


class FakeLink:
    """Stands in for SerialLink: encodes the frame and throws the bytes away."""

    def __init__(self) -> None:
        self.encoder = FrameEncoder()
        self.pending: list = []

    def send(self, message) -> bool:
        self.encoder.encode(message)
        self.pending.append(message)  # the closed loop hands it to the drive (untimed, outside)
        return True

    def send_values(self, cls, *values) -> int:
        """As :meth:`rasidctl.runtime.link.SerialLink.send_values`, but the ``os.write``: the frames
        encoded (one, or joined), the write kept once (as the link's post-mortem ring keeps it)."""
        encode = self.encoder.encode_values
        if len(values) == 1:
            encode(cls, values[0])
        else:
            b"".join([encode(cls, v) for v in values])
        self.pending.append((cls, values))  # built into messages outside the timed region
        return len(values)

    def take(self) -> list:
        """The messages sent since the last call (for the drive)."""
        out = []
        for m in self.pending:
            if isinstance(m, tuple):
                out.extend(m[0].from_wire_values(v) for v in m[1])
            else:
                out.append(m)
        self.pending.clear()
        return out

    def stats(self) -> dict:
        return {}


def _control_loop(config, controller: str, cycles: int, units, link, plan_depth: int = 0):
    from rasidctl.estimator import build_estimator
    from rasidctl.method.laws import build_law
    from rasidctl.runtime.loop import ControlLoop
    from rasidctl.method.trajectory import resolve

    law = build_law(config, controller, resolve("55mm", config, cycles=cycles))
    return ControlLoop(config, law, build_estimator(config), units, link, plan_depth=plan_depth)


def drive_read(drive, link, writer, decoder, out: list, sent: list | None = None) -> tuple:
    """One tick of the pure drive, given the host's messages since the last:
    ``(frames as decoded, their bytes, the SENSOR or None)``."""
    for message in link.take():
        if sent is not None:
            sent.append(message)
        drive.receive(message)
    drive.tick(out)
    data = b"".join([writer.encode(cls, values) for cls, values in out])
    out.clear()
    frames = decoder.feed(data)
    return frames, data, next((f.message for f in frames if type(f.message) is Sensor), None)


def ready(control, sensor) -> bool:
    """Whether the loop takes this read: a SENSOR frame, from the first ENABLED one on
    (which starts the loop)."""
    if sensor is None:
        return False
    if not control.started:
        if sensor.state != ENABLED:
            return False
        control.start(sensor)
    return True


def bench_compute(args) -> str:
    import numpy as np
    from filterpy.kalman import KalmanFilter

    from rasidctl.config import load_config
    from rasidctl.method.design import design_vsc, lqr_gain
    from rasidctl.estimator import build_estimator
    from rasidctl.method.laws import build_law
    from rasidctl.runtime.units import DeviceUnits
    from rasidctl.method.trajectory import resolve
    from sim_device.link import FrameWriter

    config = load_config()
    n = args.ticks
    cycles = cycles_for(config, n / config.rates.control_hz)
    clock = time.perf_counter_ns

    # ---- pass 1: the full tick, closed loop on the emulator's drive ------------------
    drive = make_drive()
    ack = drive.receive(make_hello(session=SESSION))  # answer_hello(hello, drive.template)
    units = DeviceUnits.from_hello_ack(ack)
    drive.receive(Enable(session=SESSION))
    link = FakeLink()
    control = _control_loop(config, args.controller, cycles, units, link, plan_depth(ack))
    writer = FrameWriter()
    decoder = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    stream: list = []  # per tick: (sensor, the tick's frames as decoded, whether one is a CAMERA)
    sent_closed_loop: list = []  # every SETPOINT of pass 1, to check the replay does the same work
    full: list = []
    camera_cost: list = []
    out: list = []
    phases: dict = {}
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        while len(stream) < n:
            frames, data, sensor = drive_read(drive, link, writer, decoder, out, sent_closed_loop)
            camera = any(type(f.message) is Camera for f in frames)
            if not ready(control, sensor):
                continue
            t_rx = time.monotonic()
            t0 = clock()
            control.on_frames(frames, t_rx)
            t1 = clock()
            (camera_cost if camera else full).append((t1 - t0) / 1e3)
            stream.append((sensor, frames, camera))
            phases[control.phase.value] = phases.get(control.phase.value, 0) + 1
            if len(stream) % 1000 == 0:  # the daemon's once-a-second stats + gen-0 collection
                control.take_stats()
                gc.collect(0)
    finally:
        gc.enable()
        gc.unfreeze()
    trip = control.trip
    est_stats = dict(control.estimator.stats)

    sent_closed_loop.extend(link.take())

    # ---- pass 2 (untimed): replay the same frames, record every stage's inputs -------
    link2 = FakeLink()
    control2 = _control_loop(config, args.controller, cycles, units, link2, plan_depth(ack))
    rec = {"reset": None, "step": [], "camera": [], "predict": [], "law": [], "setpoint": [], "plan": []}
    est2 = control2.estimator
    pipe2 = control2.pipeline
    est_reset, est_step, est_cam = est2.reset, est2.step, est2.add_camera
    pred = pipe2._predict_d  # the prediction over D the pipeline bound (rasidctl.estimator.pd_predictor)
    law_step = pipe2.controller.step
    tick_index = [0]

    def rec_reset(*a, **kw):
        rec["reset"] = (a, kw)
        return est_reset(*a, **kw)

    def rec_step(*a):
        rec["step"].append(a)
        return est_step(*a)

    def rec_cam(*a):
        rec["camera"].append((tick_index[0], a))
        return est_cam(*a)

    def rec_predict(*args):  # (x̂, targets, r_prev): the pipeline's bound prediction over D
        rec["predict"].append(args)
        return pred(*args)

    def rec_law(*a):
        rec["law"].append(a)
        return law_step(*a)

    def rec_send(cls, *values):
        rec["setpoint" if cls is Setpoint else "plan"].extend(values)
        return len(values)

    est2.reset, est2.add_camera = rec_reset, rec_cam
    # (the intake binds the estimator's step, the pipeline its prediction over D, at their construction)
    control2.intake._fuse, pipe2._predict_d = rec_step, rec_predict
    pipe2.controller.step = rec_law
    link2.send_values = rec_send
    control2.start(stream[0][0])
    for i, (sensor, frames, camera) in enumerate(stream):
        tick_index[0] = i
        control2.on_frames(frames, time.monotonic())
        if i % 1000 == 999:
            control2.take_stats()
    cams_by_tick: dict = {}
    for i, a in rec["camera"]:
        cams_by_tick.setdefault(i, []).append(a)

    # ---- pass 3: each stage alone, on the recorded inputs ----------------------------
    est_alone, cam_alone, pred_alone, law_alone, enc_alone, base, base_u = [], [], [], [], [], [], []
    plan_alone: list = []
    est3 = build_estimator(config)
    a, kw = rec["reset"]
    est3.reset(*a, **kw)
    predict_alone = pred  # the unwrapped bound method (the instance attribute is the recorder)
    law3 = build_law(config, args.controller, resolve("55mm", config, cycles=cycles))
    law3.controller.reset(control2.x0)
    ctl3 = law3.controller
    encoder3 = FrameEncoder()
    model = est3.model
    n_states = model.phi.shape[0]  # 4, or 5 with the disturbance force (the default)
    kf = KalmanFilter(dim_x=n_states, dim_z=2, dim_u=2)
    kf.F, kf.B, kf.Q = model.phi, np.column_stack([model.g0, model.g1]), model.q
    kf.H = np.vstack([np.eye(n_states)[0], model.h_accel])
    kf.R = np.diag([model.r_encoder, model.r_accel])
    x_start = list(rec["reset"][0][0])
    kf.x = np.array(x_start + [0.0] * (n_states - len(x_start)), dtype=float)
    kf.P = np.diag([1e-12, 1e-8, 1e-8, 1e-6, 25.0][:n_states])
    design = design_vsc(config)
    K = np.asarray(lqr_gain(design.discrete.Ad, design.discrete.Bd, np.diag(config.control.lqr_q),
                            config.control.lqr_r), dtype=float).ravel()
    limit = config.actuator.force_limit
    prev_force = rec["reset"][1].get("force", 0.0)
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for i, sa in enumerate(rec["step"]):
            t0 = clock()
            est3.step(*sa)
            t1 = clock()
            est_alone.append((t1 - t0) / 1e3)
            for ca in cams_by_tick.get(i, ()):
                t0 = clock()
                est3.add_camera(*ca)
                cam_alone.append((clock() - t0) / 1e3)
        for call in rec["predict"]:
            t0 = clock()
            predict_alone(*call)
            pred_alone.append((clock() - t0) / 1e3)
        for la in rec["law"]:
            t0 = clock()
            ctl3.step(*la)
            law_alone.append((clock() - t0) / 1e3)
        encode_values = encoder3.encode_values
        for values in rec["setpoint"]:
            t0 = clock()
            encode_values(Setpoint, values)
            enc_alone.append((clock() - t0) / 1e3)
        for values in rec["plan"]:
            t0 = clock()
            encode_values(Plan, values)
            plan_alone.append((clock() - t0) / 1e3)
    finally:
        gc.enable()
        gc.unfreeze()

    # ---- pass 4: the tick replayed back to back (warm caches, as the baseline), in blocks
    # interleaved with the baseline's, so that a drift of this shared machine's speed
    # falls on both alike. The loop is deterministic: fed the same frames it sends the
    # same setpoints (checked), so this is the same work as pass 1 without the drive's
    # simulation running on this core between ticks.
    baseline_inputs = list(zip(rec["step"], rec["law"]))
    link_warm = FakeLink()
    control_warm = _control_loop(config, args.controller, cycles, units, link_warm, plan_depth(ack))
    control_warm.start(stream[0][0])
    warm: list = []
    warm_camera: list = []
    sent_warm: list = []
    block = 500
    done_baseline = 0
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for first in range(0, len(stream), block):
            for i in range(first, min(first + block, len(stream))):
                sensor, frames, camera = stream[i]
                t_rx = time.monotonic()
                t0 = clock()
                control_warm.on_frames(frames, t_rx)
                t1 = clock()
                (warm_camera if camera else warm).append((t1 - t0) / 1e3)
                sent_warm.extend(link_warm.take())
                if i % 1000 == 999:
                    control_warm.take_stats()
                    gc.collect(0)
            upto = len(baseline_inputs) * min(first + block, len(stream)) // len(stream)
            for sa, la in baseline_inputs[done_baseline:upto]:
                _tick, x1, accel, force, _mean = sa
                _state, ref, f_ff, *_ = la  # (the law's call: x̂, reference, feed-forward, …)
                z = np.array([x1, accel - model.d_accel * force])
                u_in = np.array([prev_force, force])
                r = np.array(ref)
                t0 = clock()
                kf.predict(u=u_in)
                kf.update(z)
                u = float(np.clip(f_ff - K @ (kf.x[:4] - r), -limit, limit))
                t1 = clock()
                base.append((t1 - t0) / 1e3)
                base_u.append(u)
                prev_force = force
            done_baseline = upto
    finally:
        gc.enable()
        gc.unfreeze()
    if sent_warm != sent_closed_loop:
        raise SystemExit("bench_daemon: the replay sent other setpoints than the closed loop (not the same work)")

    D = control.delay
    rows = []

    def row(name, samples):
        rows.append([name, len(samples), fmt(pct(samples, 50)), fmt(pct(samples, 99)),
                     fmt(pct(samples, 99.9)), fmt(max(samples) if samples else None)])

    row(f"**ControlLoop tick** `ControlLoop.on_frames` of a read with one SENSOR frame ({args.controller}, "
        f"D = {D}), replayed back to back (warm, as the baseline)", warm)
    row("  the same, ticks whose read also holds a CAMERA frame (fused at its capture tick)", warm_camera)
    row("  the ticks without a camera frame in the closed loop, the drive's simulation run on this core "
        "between ticks (cold caches)", full)
    row("  the closed loop's ticks with a camera frame", camera_cost)
    row("  estimator alone: `MultirateEstimator.step`", est_alone)
    row("  estimator alone: `add_camera` (arrival ticks, extra)", cam_alone)
    row(f"  PD-loop prediction alone: `PDPredictor.horizon({D})` (written out)", pred_alone)
    row(f"  law alone: `{type(ctl3).__name__}.step` (law + Eq. 13)", law_alone)
    per_tick = len(rec["setpoint"]) / max(1, len(rec["step"]))
    row(f"  SETPOINT `FrameEncoder.encode_values` alone (per frame; {per_tick:.2f} frames per tick)", enc_alone)
    plans_per_tick = len(rec["plan"]) / max(1, len(rec["step"]))
    if plan_alone:
        row(f"  PLAN `FrameEncoder.encode_values` alone (per frame; {plans_per_tick:.3f} frames per tick)", plan_alone)
    parts = [pct(s, 50) for s in (est_alone, pred_alone, law_alone)] + [per_tick * pct(enc_alone, 50)]
    if plan_alone:
        parts.append(plans_per_tick * pct(plan_alone, 50))
    rest = pct(warm, 50) - sum(parts)
    rows.append(["  rest: units, targets, plan or bridge, reference, monitors (p50 difference)", "", fmt(rest), "",
                 "", ""])
    row(f"baseline: filterpy `KalmanFilter` predict+update ({n_states}×2) + numpy dot-product law", base)

    lines = [f"## 1. Tick compute cost (in-process, {len(full)} SENSOR ticks, no I/O) [µs]", ""]
    lines.append(table(["path", "samples", "p50", "p99", "p99.9", "max"], rows))
    lines.append("")
    lines.append(
        f"Closed loop on `sim_device.drive.Drive` (zero latency), {cycles} cycles of 55 mm; phases "
        + ", ".join(f"{k} {v}" for k, v in phases.items())
        + f"; trip: {trip.cause + ' — ' + trip.detail if trip else 'none'}; estimator: "
        + ", ".join(f"{k} {v}" for k, v in est_stats.items() if v)
        + "."
    )
    r50 = pct(warm, 50) / pct(base, 50)
    r99 = pct(warm, 99) / pct(base, 99)
    lines.append("")
    lines.append(f"Tick p99, warm: {fmt(pct(warm, 99))} µs vs goal ≤ 50 µs: "
                 f"{'met' if pct(warm, 99) <= 50.0 else '**not met**'}; with the drive's simulation "
                 f"between ticks: {fmt(pct(full, 99))} µs ({'met' if pct(full, 99) <= 50.0 else '**not met**'}).  "
                 f"Ratio to the baseline (warm to warm): p50 {r50:.2f}×, p99 {r99:.2f}× (the baseline has no "
                 f"delayed camera, no PD-loop prediction, no Eq. 13, no SETPOINT encode, no monitors).  "
                 f"The replay sent the same {len(sent_warm)} SETPOINTs as the closed loop.")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="measured window per host and round [s] (default 10)")
    parser.add_argument("--rounds", type=int, default=4,
                        help="rounds of echo then daemon; ratios are reported per round and as medians "
                             "(default 4)")
    parser.add_argument("--warmup", type=float, default=0.5,
                        help="drive ticks after ENABLE not measured [s] (default 0.5)")
    parser.add_argument("--ticks", type=int, default=20_000, help="ticks of the in-process compute benchmark")
    parser.add_argument("--controller", default="vsc", choices=("vsc", "vsc-paper", "lqr", "pd"))
    parser.add_argument("--watchdog-ticks", type=int, default=None,
                        help="the emulated drive's watchdog during the link runs (default: its own, 5)")
    parser.add_argument("--spin", type=float, default=2e-4, help="drive side: spin before each deadline [s]")
    parser.add_argument("--skip-compute", action="store_true", help="only the link runs (2, 3)")
    parser.add_argument("--skip-link", action="store_true", help="only the compute benchmark (1)")
    parser.add_argument("--strict-monitors", action="store_true",
                        help="run the daemon with its default monitors (a VM freeze may then end the "
                             "window with a trip); default: link timeout 0.5 s, tip/base error limits "
                             "50 / 10 mm, saturation limit 5 s")
    parser.add_argument("--no-pin", action="store_true",
                        help="do not pin the drive side and the hosts to separate CPUs")
    args = parser.parse_args(argv)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if started with SIGINT ignored
    print("# `rasidctl run` daemon benchmark")
    print()
    try:
        head = subprocess.run(["git", "-C", str(Path(__file__).resolve().parents[1]), "describe", "--always",
                               "--dirty"], check=False, capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        head = "?"
    print(f"{platform.node()}: {os.cpu_count()} CPUs, Python {platform.python_version()}, tree {head or '?'}, "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} at start.")
    print()
    sys.stdout.flush()
    try:
        if not args.skip_compute:
            print(bench_compute(args))
            print()
            sys.stdout.flush()
        if not args.skip_link:
            cpus = sorted(os.sched_getaffinity(0))
            if not args.no_pin and len(cpus) >= 2:
                pin_drive_and_hosts({cpus[0]}, set(cpus[1:]))
                print(f"Link runs: drive side pinned to CPU {cpus[0]}, hosts to CPU "
                      f"{', '.join(map(str, cpus[1:]))} (`--no-pin` to let the scheduler place them).")
                print()
            rounds = []
            with tempfile.TemporaryDirectory(prefix="bench_daemon_") as tmp:
                for _ in range(args.rounds):
                    rounds.append((run_echo(args, tmp), run_daemon(args, tmp)))
            print(report_rounds(rounds, args))
            print(f"Details of round {len(rounds)}:")
            print()
            print(report_link(*rounds[-1], args))
            print()
        print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} at the end.")
    except KeyboardInterrupt:
        sys.stderr.write("bench_daemon: interrupted\n")
        return 130
    finally:
        stop_children()
    return 0


if __name__ == "__main__":
    sys.exit(main())
