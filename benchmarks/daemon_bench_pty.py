"""The pty side of `bench_daemon.py`: the emulated drive at 1 kHz, the echo host, the link runs.

Split out of ``bench_daemon.py`` (one job each): this module plays the drive
on a pty (``rasid-sim``'s realtime runner, timed), runs the echo host (run as
a script: ``python daemon_bench_pty.py <pty slave>``) and the daemon against
it; ``bench_daemon.py`` runs the compute benchmark and prints the report.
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


def drive_config(watchdog_ticks: int | None = None, spin: float | None = None):
    """sim_device's defaults, with no USB latency model (the bench measures the host's own
    reply time), and the watchdog and the realtime spin asked for."""
    from sim_device.config import load_config as sim_config
    from sim_device.config import with_changes

    cfg = with_changes(sim_config(), usb={"latency": 0.0, "jitter": 0.0, "rx_latency": 0.0})
    if watchdog_ticks is not None:
        cfg = with_changes(cfg, drive={"watchdog_ticks": watchdog_ticks})
    if spin is not None:
        cfg = with_changes(cfg, clock={"spin": spin})
    return cfg


def make_drive(watchdog_ticks: int | None = None):
    """The emulator's pure drive (the compute benchmark's closed loop)."""
    from sim_device.drive import Drive

    return Drive(drive_config(watchdog_ticks))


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


# =========================================================================== 2. the drive side


class MeasuringLink:
    """sim_device's pty link with the bench's clock on what crosses it.

    :class:`sim_device.clocks.RealtimeRunner` writes each frame through
    :meth:`write` (with no latency model, right after its tick) and calls
    :meth:`flush` once per tick after it; this link times, just before the bytes go
    out, each SENSOR it writes, and at each read the SETPOINTs that arrive (a decoder
    of its own on a copy of the bytes), and after each tick lets ``after_tick`` keep
    the window. Everything else is the :class:`sim_device.link.PtyLink`'s.
    """

    def __init__(self, link, after_tick) -> None:
        self.link = link
        self.after_tick = after_tick
        self.sent: dict = {}      # SENSOR tick -> time just before its write
        self.replies: dict = {}   # for_tick -> time of the read that completed it
        self.applies: dict = {}   # for_tick -> apply_tick of that (first) reply (0: the next tick)
        self.duplicates = 0
        self.timing = False       # SENSOR ticks are timed (inside the window)
        self.last_write = 0.0     # when the last SENSOR went out
        self._tx = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
        self._rx = FrameDecoder(direction=Direction.HOST_TO_DRIVE)

    def __getattr__(self, name):  # slave_name, connected, bytes_*: the pty link's
        return getattr(self.link, name)

    def wait_readable(self, timeout: float) -> bool:
        return self.link.wait_readable(timeout)

    def read(self) -> bytes:
        data = self.link.read()
        if data:
            now = time.perf_counter()
            for frame in self._rx.feed(data):
                m = frame.message
                if type(m) is Setpoint and m.for_tick in self.sent:
                    if m.for_tick in self.replies:
                        self.duplicates += 1
                    else:
                        self.replies[m.for_tick] = now
                        self.applies[m.for_tick] = m.apply_tick
        return data

    def write(self, data: bytes) -> None:
        sensors = [f.message.tick for f in self._tx.feed(data) if type(f.message) is Sensor]
        now = time.perf_counter()
        if sensors:
            self.last_write = now
            if self.timing:
                for k in sensors:
                    self.sent[k] = now
        self.link.write(data)

    def flush(self) -> None:
        self.link.flush()
        self.after_tick()

    def close(self) -> None:
        self.link.close()


class DriveSide:
    """This process as the drive: ``rasid-sim``'s own realtime runner
    (:class:`sim_device.clocks.RealtimeRunner`: 1 kHz absolute deadlines, select then
    spin, a wake-up more than 2 ms late re-anchors the clock) on a pty, with no USB
    latency model, timed by a :class:`MeasuringLink`."""

    def __init__(self, watchdog_ticks: int, spin: float) -> None:
        from sim_device.clocks import RealtimeRunner
        from sim_device.link import PtyLink

        self.window = None
        self.link = MeasuringLink(PtyLink(), self._after_tick)
        self.runner = RealtimeRunner(drive_config(watchdog_ticks, spin), self.link)
        self.slave_path = self.link.slave_name

    def close(self) -> None:
        self.link.close()

    def run(self, proc, kind: str, seconds: float, warmup: float, startup_timeout: float = 20.0) -> dict:
        """Tick until the window is over and the host has exited; return the measurements."""
        runner = self.runner
        if kind == "echo":  # the echo does no handshake: open the session ourselves
            runner.drive.receive(make_hello(session=SESSION))
            runner.drive.receive(Enable(session=SESSION))
        window = self.window = _Window(runner, self.link, proc, kind, seconds, warmup, startup_timeout)
        runner.run()
        if proc.poll() is None:
            try:
                proc.wait(3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)
        return window.result(proc.returncode)

    def _after_tick(self) -> None:
        if self.window is not None:
            self.window.after_tick()


class _Window:
    """The measured window: ``warmup`` after ENABLE, ``seconds`` of drive ticks; then the
    host is told to stop (the daemon SIGINT: its controlled stop; the echo SIGTERM), and
    the runner stops once the host is gone (or never enabled within ``startup_timeout``)."""

    def __init__(self, runner, link: MeasuringLink, proc, kind: str, seconds: float, warmup: float,
                 startup_timeout: float) -> None:
        self.runner, self.link, self.proc, self.kind = runner, link, proc, kind
        self.window_ticks, self.warm_ticks = round(seconds * 1000), round(warmup * 1000)
        self.startup_timeout = startup_timeout
        self.enabled_tick = self.start_tick = self.end_tick = None
        self.begin = self.end = None  # snapshots at the window's bounds
        self.write_late: list = []
        self.stop_sent_at = None
        self.host_exit_early = None
        self.stopping = False
        self.t_begin = time.perf_counter()

    def _snapshot(self) -> dict:
        runner = self.runner
        lat = runner.lateness
        return {"counters": runner.drive.counters(), "cpu": cpu_seconds(self.proc.pid), "machine": machine_cpu(),
                "t": time.perf_counter(), "hist": list(lat.hist), "freezes": lat.freezes,
                "frozen_s": lat.frozen_s, "dropped": self.runner.link.bytes_dropped}

    def after_tick(self) -> None:
        runner, drive = self.runner, self.runner.drive
        k = (drive.tick_no - 1) & 0xFFFFFFFF  # the tick that just ran
        if self.enabled_tick is None and drive.state == ENABLED and self.link.last_write:
            self.enabled_tick = k
            self.start_tick = k + self.warm_ticks
            self.end_tick = self.start_tick + self.window_ticks
        if self.start_tick is not None and self.begin is None and k + 1 >= self.start_tick:
            self.begin = self._snapshot()
            self.link.timing = True
        elif self.begin is not None and self.end is None:
            deadline = runner.t0 + (drive.n - 1) * runner.period
            self.write_late.append(self.link.last_write - deadline)
            if k + 1 >= self.end_tick:
                self.link.timing = False
                self.end = self._snapshot()
                self.stop_sent_at = time.perf_counter()
                self.proc.send_signal(signal.SIGINT if self.kind == "daemon" else signal.SIGTERM)
        if drive.n % 100 or self.stopping:
            return
        if self.proc.poll() is not None:
            if self.begin is not None and self.end is None:  # ended early (e.g. a trip): the window ends here
                self.host_exit_early = self.proc.returncode
                self.link.timing = False
                self.end_tick = k
                self.end = self._snapshot()
            self.stopping = True
            runner.request_stop("host exited")
        elif self.enabled_tick is None and time.perf_counter() - self.t_begin > self.startup_timeout:
            self.stopping = True
            runner.request_stop("host never enabled")
        elif self.stop_sent_at is not None and time.perf_counter() - self.stop_sent_at > 6.0:
            self.proc.kill()

    def result(self, exit_code) -> dict:
        out = {"kind": self.kind, "enabled": self.enabled_tick is not None, "exit_code": exit_code,
               "host_exit_early": self.host_exit_early}
        if self.begin is None or self.end is None:
            return out
        link, begin, end = self.link, self.begin, self.end
        ticks = [k for k in range(self.start_tick, self.end_tick) if k in link.sent]
        out.update(_misses(ticks, link.sent, link.replies, link.applies))
        c0, c1 = begin["counters"], end["counters"]
        wall = end["t"] - begin["t"]
        out.update(
            ticks=len(ticks), window_s=len(ticks) / 1000.0, wall_s=wall, duplicates=link.duplicates,
            drive_missed=c1["missed_setpoints"] - c0["missed_setpoints"],
            drive_late=c1["late_setpoints"] - c0["late_setpoints"],
            drive_rejected=c1["rejected_commands"] - c0["rejected_commands"], drive_state=c1["state"],
            wake_late_us=_histogram_values([b - a for a, b in zip(begin["hist"], end["hist"])]),
            write_late_us=[v * 1e6 for v in self.write_late],
            freezes=end["freezes"] - begin["freezes"], frozen_ms=(end["frozen_s"] - begin["frozen_s"]) * 1e3,
            tx_dropped=end["dropped"] - begin["dropped"],
            machine=(tuple(b - a for a, b in zip(begin["machine"], end["machine"]))
                     if begin["machine"] and end["machine"] else None),
            host_cpu=((end["cpu"] - begin["cpu"]) / wall if begin["cpu"] is not None and end["cpu"] is not None
                      else None),
        )
        return out


def _histogram_values(counts: list) -> list:
    """The values of a 1-µs histogram (each bin's lower edge, as often as it was counted) [µs]."""
    out: list = []
    for us, count in enumerate(counts):
        if count:
            out.extend([float(us)] * count)
    return out


def _misses(ticks: list, sent: dict, replies: dict, applies: dict) -> dict:
    """Reply latency and the missed ticks of the window's SENSOR ticks."""
    latency, late, never, past_deadline = [], 0, 0, 0
    run = longest = trips5 = trips20 = 0
    for k in ticks:
        tw, tn, tr = sent[k], sent.get(k + 1), replies.get(k)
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
            deadline = sent.get(applies.get(k) or k + 1)
            if deadline is not None and tr > deadline:
                past_deadline += 1
        if missed:
            run += 1
            longest = max(longest, run)
            trips5 += run == 5
            trips20 += run == 20
        else:
            run = 0
    return {"latency_us": latency, "late": late, "never": never, "past_deadline": past_deadline,
            "longest_miss_run": longest, "runs5": trips5, "runs20": trips20}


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


# ============================================================================ the runs

def cycles_for(config, seconds: float) -> int:
    """Cycles of the 55 mm preset that outlast ``seconds`` of trajectory."""
    from rasidctl.method.trajectory import resolve

    one = resolve("55mm", config, cycles=1).duration
    two = resolve("55mm", config, cycles=2).duration
    return max(1, math.ceil((seconds - one) / (two - one)) + 2)




def run_echo(args, tmp: str) -> dict:
    side = DriveSide(args.watchdog_ticks, args.spin)
    try:
        proc = spawn([sys.executable, str(Path(__file__).resolve()), side.slave_path], os.path.join(tmp, "echo.err"))
        ready, _, _ = select.select([proc.stdout], [], [], 20.0)
        line = proc.stdout.readline().decode().strip() if ready else ""
        if line != "ready":
            proc.kill()
            proc.wait()
            raise RuntimeError(f"echo host did not start: {line!r}; "
                               + Path(tmp, "echo.err").read_text()[-2000:])
        result = side.run(proc, "echo", args.seconds, args.warmup)
        tail = proc.stdout.read().decode().strip().splitlines()
        try:
            result["self"] = json.loads(tail[-1]) if tail else {}
        except json.JSONDecodeError:
            result["self"] = {}
        return result
    finally:
        side.close()
        stop_children()


#: The daemon's monitors, loosened for the link benchmark (not --strict-monitors). The base's
#: limit also widens the motion check's worst case (the base may be that far off before the
#: trip, then stops): 10 mm keeps the 55 mm move's worst-case stop inside the -20 .. +80 mm travel
#: (with the drive's own 5-tick watchdog; 15 mm or a 20-tick watchdog do not).
RELAXED_MONITORS = """\
runtime:
  link_timeout: 0.5
  tip_error_limit: 0.05
  base_error_limit: 0.01
  saturation_limit: 5.0
"""


def run_daemon(args, tmp: str) -> dict:
    from rasidctl.config import load_config

    config = load_config()
    cycles = cycles_for(config, config.runtime.settle + args.warmup + args.seconds + 3.0)
    side = DriveSide(args.watchdog_ticks, args.spin)
    err_path = os.path.join(tmp, "daemon.err")
    try:
        cmd = [sys.executable, "-m", "rasidctl", "run", "--device", side.slave_path, "--json",
               "--controller", args.controller, "--cycles", str(cycles)]
        if not args.strict_monitors:
            # a timing benchmark: a VM freeze must not end the window early
            # (the monitors themselves are tested in tests/hil)
            relaxed = os.path.join(tmp, "relaxed.yaml")
            Path(relaxed).write_text(RELAXED_MONITORS)
            cmd += ["--config", relaxed]
        proc = spawn(cmd, err_path)
        result = side.run(proc, "daemon", args.seconds, args.warmup)
        text = proc.stdout.read().decode().strip().splitlines()
        try:
            result["self"] = json.loads(text[-1]) if text else {}
        except json.JSONDecodeError:
            result["self"] = {}
        result["cycles"] = cycles
        stats, problems = None, []
        for line in Path(err_path).read_text().splitlines():
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                problems.append(line)
                continue
            if event.get("event") == "stats":
                stats = event
            elif event.get("level") in ("warning", "error"):
                problems.append(f"{event.get('event')}: " + ", ".join(
                    f"{k}={v}" for k, v in event.items() if k not in ("event", "level", "timestamp")))
        result["last_stats"] = stats or {}
        result["log_problems"] = problems
        return result
    finally:
        side.close()
        stop_children()


if __name__ == "__main__":  # the echo host: python daemon_bench_pty.py <pty slave>
    sys.exit(echo_main(sys.argv[1]))
