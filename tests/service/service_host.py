"""A real ``rasidctl serve`` (a child process, the lockstep emulator) and a real socket: the tests' handle."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from rasidctl.service.client import Client, ServiceUnavailable

RASIDCTL = [sys.executable, "-m", "rasidctl"]


class Service:
    def __init__(self, tmp: Path, extra=(), env=None) -> None:
        self.dir = tmp
        self.socket = str(tmp / "s.sock")
        self.records = tmp / "rec"
        self.records.mkdir(exist_ok=True)
        self.stderr_path = tmp / "serve.stderr"
        self._stderr = self.stderr_path.open("wb")
        self.proc = subprocess.Popen(
            RASIDCTL + ["serve", "--emulator", "--clock", "lockstep", "--socket", self.socket,
                        "--record-dir", str(self.records), *extra],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr,
            env={**os.environ, **(env or {})})
        deadline = time.monotonic() + 30
        while True:
            try:
                with self.client() as client:
                    if client.call("status")["drive"]["connected"]:
                        return
            except ServiceUnavailable:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the service did not come up: {self.stderr()[-2000:]}")
            time.sleep(0.1)

    def client(self, timeout: float = 10.0) -> Client:
        return Client(self.socket, timeout)

    def call(self, method: str, **params):
        with self.client() as client:
            return client.call(method, **params)

    def wait_job(self, job: int, timeout: float = 120.0) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            record = self.call("history", job=job)["jobs"][0]
            if record["state"] in ("done", "failed", "cancelled"):
                return record
            time.sleep(0.05)
        raise AssertionError(f"job {job} did not end within {timeout} s")

    def wait_phase(self, phase: str, job: int | None = None, timeout: float = 90.0) -> None:
        """Until the running job (``job``, when given) is in ``phase``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            status = self.call("status")
            if status.get("phase") == phase and (job is None or (status["job"] or {}).get("job") == job):
                return
            time.sleep(0.02)
        raise AssertionError(f"phase {phase} of job {job} not reached")

    def in_background(self, method: str, **params) -> "Pending":
        """``method`` called from a thread: a ``queue`` sent while a job moves may be answered
        only when that job ends (the worker that checks it runs below the job)."""
        return Pending(self, method, params)

    def raw(self, data: bytes, timeout: float = 5.0) -> list[dict]:
        """Send raw bytes on a new connection; every answer line until the service closes or goes quiet."""
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(timeout)
        sock.connect(self.socket)
        sock.sendall(data)
        sock.shutdown(socket.SHUT_WR)
        received = b""
        try:
            while True:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                received += chunk
        except (socket.timeout, ConnectionResetError):
            pass
        sock.close()
        return [json.loads(line) for line in received.splitlines() if line.strip()]

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def events(self, name: str) -> list[dict]:
        out = []
        for line in self.stderr().splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if record.get("event") == name:
                out.append(record)
        return out

    def stop(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self._stderr.close()
        return self.proc.returncode


class Pending:
    """One call in a thread; ``result()`` is its answer or the exception it raised."""

    def __init__(self, service: Service, method: str, params: dict, timeout: float = 120.0) -> None:
        self.outcome = None
        self._thread = threading.Thread(target=self._call, args=(service, method, params, timeout), daemon=True)
        self._thread.start()

    def _call(self, service: Service, method: str, params: dict, timeout: float) -> None:
        try:
            with service.client(timeout) as client:
                self.outcome = client.call(method, **params)
        except Exception as exc:  # noqa: BLE001 - handed to the test
            self.outcome = exc

    def result(self, timeout: float = 130.0):
        self._thread.join(timeout)
        assert not self._thread.is_alive(), "the call did not end"
        return self.outcome


def until(predicate, timeout: float = 30.0):
    """``predicate()``'s first true value, polled every 20 ms; an AssertionError after ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError("timed out")


@contextlib.contextmanager
def held_connections(path: str, count: int):
    """``count`` connections opened to the service's socket and kept silent; closed after."""
    held = []
    try:
        for _ in range(count):
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.connect(path)
            held.append(sock)
        yield held
    finally:
        for sock in held:
            sock.close()
