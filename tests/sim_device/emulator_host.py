"""Helpers for the emulator tests: run ``rasid-sim`` and talk to it over a pty.

The host side is a minimal lockstep host written here with
``firmware_protocol`` and pyserial (no rasidctl): handshake, enable, answer
every SENSOR with one SETPOINT.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import serial
import yaml

from firmware_protocol import (Camera, ClearFault, Direction, Enable, Fault, FrameDecoder,
                               FrameEncoder, HelloAck, Sensor, Setpoint, Status, make_hello)

SIM = [sys.executable, "-m", "sim_device"]


class Sim:
    """A running ``rasid-sim`` subprocess."""

    def __init__(self, args: list[str], tmp: Path, config: dict | None = None) -> None:
        argv = list(args)
        if config is not None:
            path = tmp / f"sim{len(list(tmp.glob('sim*.yaml')))}.yaml"
            path.write_text(yaml.safe_dump(config))
            argv = ["--config", str(path)] + argv
        self.proc = subprocess.Popen(SIM + argv, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline().strip()
        if not line:
            err = self.proc.stderr.read()
            raise RuntimeError(f"rasid-sim did not start: {err}")
        self.pty = line
        self.stderr = ""

    def terminate(self, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.wait(timeout)

    def wait(self, timeout: float = 20.0) -> int:
        try:
            _, self.stderr = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, self.stderr = self.proc.communicate()
            raise
        return self.proc.returncode

    def report(self) -> dict:
        for line in reversed(self.stderr.splitlines()):
            if line.startswith("{"):
                return json.loads(line)
        raise AssertionError(f"no exit report in stderr: {self.stderr!r}")


class Host:
    """Minimal host: pyserial on the pty, firmware_protocol codec."""

    def __init__(self, pty: str, session: int = 0x1234ABCD, timeout: float = 20.0) -> None:
        self.ser = serial.Serial(pty, baudrate=921600, timeout=0.05)
        self.dec = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
        self.enc = FrameEncoder()
        self.session = session
        self.timeout = timeout
        self.ack: HelloAck | None = None
        self.sensors: list[Sensor] = []
        self.cameras: list[Camera] = []
        self.faults: list[Fault] = []
        self.statuses: list[Status] = []
        self.eof = False
        self._next = 0   # index of the first SENSOR not yet returned by next_sensor

    def send(self, msg) -> None:
        """Write one frame; a port the emulator has closed (EIO) is end of file, as
        for a read (an emulator finishing its stop exits while this host still answers)."""
        if self.eof:
            return
        try:
            self.ser.write(self.enc.encode(msg))
        except (serial.SerialException, OSError):
            self.eof = True

    def _pump(self) -> list:
        try:
            data = self.ser.read(max(1, self.ser.in_waiting))
        except (serial.SerialException, OSError):
            self.eof = True
            return []
        out = []
        for fr in self.dec.feed(data):
            m = fr.message
            if isinstance(m, Sensor):
                self.sensors.append(m)
            elif isinstance(m, Camera):
                self.cameras.append(m)
            elif isinstance(m, Fault):
                self.faults.append(m)
            elif isinstance(m, Status):
                self.statuses.append(m)
            elif isinstance(m, HelloAck):
                self.ack = m
            out.append(m)
        return out

    def handshake(self, retry: float = 0.1) -> HelloAck:
        """HELLO every ``retry`` seconds (the protocol's 100 ms) until HELLO_ACK.

        A test that compares two faulted runs byte for byte passes a long
        ``retry``: a HELLO repeated because a loaded machine answered late
        arrives after the session opened, and shifts every later host byte
        under the seeded ``dir=rx`` corruption."""
        hello = make_hello(self.session)
        t_end = time.monotonic() + self.timeout
        while self.ack is None:
            if time.monotonic() > t_end:
                raise AssertionError("no HELLO_ACK")
            self.send(hello)
            t_retry = time.monotonic() + retry
            while self.ack is None and time.monotonic() < t_retry:
                self._pump()
        return self.ack

    def next_sensor(self) -> Sensor | None:
        """Wait for the next SENSOR frame (None on EOF / timeout)."""
        t_end = time.monotonic() + self.timeout
        while True:
            if self._next < len(self.sensors):
                self._next += 1
                return self.sensors[self._next - 1]
            self._pump()
            if self._next < len(self.sensors):
                continue
            if self.eof or time.monotonic() > t_end:
                return None

    def run(self, ticks: int, setpoint=None, enable_at: int = 0, answer=None) -> list[Sensor]:
        """Answer ``ticks`` SENSOR frames.

        ``setpoint(i, sensor) -> counts`` (default: hold 0); the first answer
        (i == enable_at) is ENABLE. ``answer(i, sensor)`` may return a list of
        messages to send instead (or None for the default).
        """
        seen = []
        for i in range(ticks):
            s = self.next_sensor()
            if s is None:
                break
            seen.append(s)
            msgs = answer(i, s) if answer is not None else None
            if msgs is None:
                if i == enable_at:
                    msgs = [Enable(session=self.session)]
                else:
                    pos = setpoint(i, s) if setpoint is not None else 0
                    msgs = [Setpoint(for_tick=s.tick, position_counts=int(pos))]
            for m in msgs:
                self.send(m)
        return seen

    def clear_fault(self) -> ClearFault:
        return ClearFault(session=self.session)

    def close(self) -> None:
        self.ser.close()


LOCKSTEP = {"clock": {"mode": "lockstep", "lockstep_timeout": 2.0}}
"""Base config for deterministic pty tests (generous timeout: robust under load)."""


def lockstep(**sections) -> dict:
    """LOCKSTEP merged with extra sections: ``lockstep(drive={...})``."""
    cfg = {k: dict(v) for k, v in LOCKSTEP.items()}
    for name, values in sections.items():
        if isinstance(values, dict):
            cfg.setdefault(name, {}).update(values)
        else:
            cfg[name] = values
    return cfg
