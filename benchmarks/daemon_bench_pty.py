"""The pty side of `bench_daemon.py`: the emulated drive at 1 kHz, the echo host, helpers.

Split out of ``bench_daemon.py`` (one job each): this module plays the drive
on a pty master and provides the trivial echo host; ``bench_daemon.py`` runs
the measurements and prints the report.
"""

from __future__ import annotations

import asyncio
import gc
import json
import math
import os
import select
import signal
import subprocess
import sys
import termios
import time
import tty
from pathlib import Path

try:
    import firmware_protocol  # noqa: F401  (installed?)
except ImportError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import (
    Direction,
    DriveState,
    Enable,
    FrameDecoder,
    FrameEncoder,
    Sensor,
    Setpoint,
    make_hello,
)

ENABLED = int(DriveState.ENABLED)
SESSION = 0x5EED0001
CHILDREN: list = []  # subprocesses to clean up on any exit


# ----------------------------------------------------------------------------- helpers


from rasidctl.percentiles import percentile  # noqa: E402

pct = percentile  # rasidctl.percentiles: nearest rank


def fmt(v, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}f}"


def table(header: list[str], rows: list[list], align: str | None = None) -> str:
    align = align or "l" + "r" * (len(header) - 1)
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join(":---" if a == "l" else "---:" for a in align) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(c) for c in row) + " |")
    return "\n".join(lines)


def raw_tty(fd: int) -> None:
    """Raw mode, no echo, no signals (as sim_device's PtyLink does for its slave)."""
    tty.setraw(fd, termios.TCSANOW)
    attrs = termios.tcgetattr(fd)
    attrs[3] &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process from /proc (None if gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def machine_cpu() -> tuple[int, int, int] | None:
    """(busy, steal, total) jiffies of all CPUs from /proc/stat."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    steal = v[7] if len(v) > 7 else 0
    total = sum(v[:8])
    return total - idle - steal, steal, total


def make_drive(watchdog_ticks: int | None = None):
    from sim_device.config import load_config as sim_config
    from sim_device.config import with_changes
    from sim_device.drive import Drive

    cfg = sim_config()
    if watchdog_ticks is not None:
        cfg = with_changes(cfg, drive={"watchdog_ticks": watchdog_ticks})
    return Drive(cfg)


def stop_children() -> None:
    for proc in CHILDREN:
        if proc.poll() is None:
            try:
                proc.terminate()
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)
            except OSError:
                pass
    CHILDREN.clear()


# =========================================================================== 1. compute


class DriveSide:
    """This process as the drive: a pty master, sim_device's Drive, 1 kHz deadlines."""

    def __init__(self, watchdog_ticks: int, spin: float, freeze_threshold: float = 0.002) -> None:
        from sim_device.link import FrameWriter

        self.master, self.slave = os.openpty()
        raw_tty(self.slave)
        raw_tty(self.master)
        # keep our slave fd open (never read): no EIO/HUP on the master before
        # the host opens it or after it closes it
        self.slave_path = os.ttyname(self.slave)
        os.set_blocking(self.master, False)
        self.drive = make_drive(watchdog_ticks)
        self.decoder = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
        self.writer = FrameWriter()
        self.spin = spin
        self.freeze_threshold = freeze_threshold
        self.tx_dropped = 0

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def _write(self, data: bytes) -> None:
        try:
            written = os.write(self.master, data)
        except (BlockingIOError, OSError):
            self.tx_dropped += 1
            return
        if written != len(data):
            self.tx_dropped += 1

    def run(self, proc, kind: str, seconds: float, warmup: float, startup_timeout: float = 20.0) -> dict:
        """Tick until the window is over and the host has exited; return the measurements."""
        drive = self.drive
        master = self.master
        decoder = self.decoder
        writer = self.writer
        clock = time.perf_counter
        T = 1e-3
        spin = self.spin
        threshold = self.freeze_threshold
        window_ticks = round(seconds * 1000)
        warm_ticks = round(warmup * 1000)
        sent: dict = {}  # SENSOR tick -> time just before its write
        replies: dict = {}  # for_tick -> time of the read that completed it
        applies: dict = {}  # for_tick -> apply_tick of that (first) reply (0: the next tick)
        duplicates = [0]
        rxq: list = []
        out: list = []
        wake_late: list = []
        write_late: list = []
        freezes = 0
        frozen = 0.0
        enabled_tick = None
        start_tick = end_tick = None  # window [start_tick, end_tick)
        recording = [False]
        stop_sent_at = None
        counters0 = counters1 = None
        cpu0 = cpu1 = None
        machine0 = machine1 = None
        t_window0 = t_window1 = None
        host_exit_early = None
        poller = select.poll()
        poller.register(master, select.POLLIN)
        t_begin = clock()

        def read() -> None:
            try:
                data = os.read(master, 65536)
            except (BlockingIOError, OSError):
                return
            now = clock()
            for frame in decoder.feed(data):
                m = frame.message
                if type(m) is Setpoint:
                    k = m.for_tick
                    if k in sent:
                        if k in replies:
                            duplicates[0] += 1
                        else:
                            replies[k] = now
                            applies[k] = m.apply_tick
                rxq.append(m)

        if kind == "echo":  # the echo does no handshake: open the session ourselves
            drive.receive(make_hello(session=SESSION))
            drive.receive(Enable(session=SESSION))

        gc.collect()
        gc.freeze()
        gc.disable()
        t0 = clock()
        n = 0
        try:
            while True:
                deadline = t0 + n * T
                while True:
                    now = clock()
                    if now >= deadline:
                        break
                    nap = deadline - now - spin
                    if nap > 0:
                        r, _, _ = select.select([master], [], [], nap)
                        if r:
                            read()
                        continue
                    while clock() < deadline:
                        if poller.poll(0):
                            read()
                    break
                now = clock()
                late = now - deadline
                if late > threshold:  # a freeze of this process / the VM: pause emulated time
                    t0 += late
                    deadline = now  # re-anchored: the write below is late only by the tick itself
                    if recording[0]:
                        freezes += 1
                        frozen += late
                    drive.note_freeze()
                elif recording[0]:
                    wake_late.append(late)
                read()
                if rxq:
                    for m in rxq:
                        ack = drive.receive(m)
                        if ack is not None:
                            self._write(writer.encode_message(ack))
                    rxq.clear()
                k = drive.tick_no
                drive.tick(out)
                has_sensor = False
                if out:
                    has_sensor = any(cls is Sensor for cls, _ in out)
                    data = b"".join([writer.encode(cls, values) for cls, values in out])
                    out.clear()
                    tw = clock()
                    self._write(data)
                    if has_sensor and start_tick is not None and start_tick <= k <= end_tick:
                        sent[k] = tw
                    if recording[0]:
                        write_late.append(tw - deadline)
                n += 1
                # ---- window bookkeeping
                if enabled_tick is None and has_sensor and drive.state == ENABLED:
                    enabled_tick = k
                    start_tick = k + warm_ticks
                    end_tick = start_tick + window_ticks
                if start_tick is not None:
                    if k + 1 >= start_tick and counters0 is None:
                        recording[0] = True
                        counters0 = drive.counters()
                        cpu0 = cpu_seconds(proc.pid)
                        machine0 = machine_cpu()
                        t_window0 = clock()
                    elif k == end_tick and recording[0]:
                        recording[0] = False
                        counters1 = drive.counters()
                        cpu1 = cpu_seconds(proc.pid)
                        machine1 = machine_cpu()
                        t_window1 = clock()
                        stop_sent_at = clock()
                        proc.send_signal(signal.SIGINT if kind == "daemon" else signal.SIGTERM)
                if n % 100 == 0:
                    if proc.poll() is not None:
                        if recording[0]:  # ended early (e.g. a trip): close the window here
                            host_exit_early = proc.returncode
                            recording[0] = False
                            end_tick = k
                            counters1 = drive.counters()
                            t_window1 = clock()
                        break
                    if enabled_tick is None and clock() - t_begin > startup_timeout:
                        break
                    if stop_sent_at is not None and clock() - stop_sent_at > 6.0:
                        proc.kill()
                        break
        finally:
            gc.enable()
            gc.unfreeze()
        if proc.poll() is None:
            try:
                proc.wait(3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)

        result = {"kind": kind, "enabled": enabled_tick is not None, "exit_code": proc.returncode,
                  "host_exit_early": host_exit_early}
        if enabled_tick is None or start_tick is None or end_tick is None or counters0 is None:
            return result
        ticks = [k for k in range(start_tick, end_tick) if k in sent]
        latency, late, never, past_deadline = [], 0, 0, 0
        run = longest = trips5 = trips20 = 0
        for k in ticks:
            tw = sent[k]
            tn = sent.get(k + 1)
            tr = replies.get(k)
            missed = False
            if tr is None:
                never += 1
                missed = True
            else:
                latency.append((tr - tw) * 1e6)
                if tn is not None and tr > tn:
                    late += 1
                    missed = True
                # its own deadline: before the drive runs the tick it is for
                # (the next one if unscheduled, else its apply_tick)
                apply = applies.get(k) or k + 1
                deadline = sent.get(apply)
                if deadline is not None and tr > deadline:
                    past_deadline += 1
            if missed:
                run += 1
                longest = max(longest, run)
                if run == 5:
                    trips5 += 1
                if run == 20:
                    trips20 += 1
            else:
                run = 0
        if counters1 is None:
            counters1 = drive.counters()
        window_s = len(ticks) / 1000.0
        result.update(
            ticks=len(ticks), window_s=window_s, wall_s=(t_window1 - t_window0) if t_window1 else None,
            latency_us=latency, late=late, never=never, past_deadline=past_deadline, longest_miss_run=longest,
            runs5=trips5, runs20=trips20, duplicates=duplicates[0],
            drive_missed=counters1["missed_setpoints"] - counters0["missed_setpoints"],
            drive_late=counters1["late_setpoints"] - counters0["late_setpoints"],
            drive_rejected=counters1["rejected_commands"] - counters0["rejected_commands"],
            drive_state=counters1["state"],
            wake_late_us=[v * 1e6 for v in wake_late], write_late_us=[v * 1e6 for v in write_late],
            freezes=freezes, frozen_ms=frozen * 1e3, tx_dropped=self.tx_dropped,
            machine=(tuple(b - a for a, b in zip(machine0, machine1)) if machine0 and machine1 else None),
            host_cpu=(cpu1 - cpu0) / (t_window1 - t_window0) if cpu0 is not None and cpu1 is not None else None,
        )
        return result


#: CPUs the host processes (echo, daemon) are pinned to; None: not pinned.
HOST_CPUS: set | None = None


def pin_drive_and_hosts(drive_cpus: set, host_cpus: set) -> None:
    """This process (the drive side) on ``drive_cpus``, every host spawned
    from now on on ``host_cpus``: the echo and the daemon then meet the same
    placement (on 2 CPUs, unpinned, a host sharing the spinning drive's CPU
    measured 2-3x the latency of one that did not)."""
    global HOST_CPUS
    os.sched_setaffinity(0, drive_cpus)
    HOST_CPUS = set(host_cpus)


def spawn(cmd: list[str], stderr_path: str) -> subprocess.Popen:
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err,
                                start_new_session=True)  # Ctrl-C reaches only us; we stop it
    if HOST_CPUS:
        os.sched_setaffinity(proc.pid, HOST_CPUS)
    CHILDREN.append(proc)
    return proc


def echo_main(device: str) -> int:
    """The bare host: answer every SENSOR at once with a constant SETPOINT."""
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    raw_tty(fd)
    decoder = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    encoder = FrameEncoder()
    clock = time.perf_counter
    own: list = []
    loop = asyncio.new_event_loop()

    def readable() -> None:
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            loop.stop()
            return
        t_rx = clock()
        for frame in decoder.feed(data):
            m = frame.message
            if type(m) is Sensor:
                try:
                    os.write(fd, encoder.encode(Setpoint(for_tick=m.tick, position_counts=0,
                                                         force_ff_mn=0, apply_tick=0)))
                except OSError:
                    pass
                own.append(clock() - t_rx)

    def collect() -> None:  # the daemon's policy: gc off, generation 0 once a second
        gc.collect(0)
        loop.call_later(1.0, collect)

    loop.add_reader(fd, readable)
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, loop.stop)
    gc.collect()
    gc.freeze()
    gc.disable()
    loop.call_later(1.0, collect)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    loop.run_forever()
    loop.remove_reader(fd)
    os.close(fd)
    us = [v * 1e6 for v in own]
    sys.stdout.write(json.dumps({"answered": len(us), "p50_us": pct(us, 50), "p99_us": pct(us, 99)}) + "\n")
    sys.stdout.flush()
    return 0


# ============================================================================ main
