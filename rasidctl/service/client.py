"""A small blocking client of the service's API (the CLI's ``--socket`` commands, tests).

One connection, one request at a time; notifications (``telemetry``,
``event``) that arrive before a response are kept for :meth:`Client.notifications`.
Every failure is a :class:`ServiceUnavailable` (cannot connect, the service
went away, a malformed answer) or a :class:`ServiceRefused` (a JSON-RPC
error: its code and message), never a traceback.
"""

from __future__ import annotations

import collections
import itertools
import json
import socket

from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.service.rpc import MAX_LINE_BYTES

#: Longest line accepted from the service (a history with summaries) [bytes].
MAX_ANSWER_BYTES = 16 * 1024 * 1024


class ServiceUnavailable(RasidctlError):
    """No service answers on the socket, or it went away."""

    code = ExitCode.NO_SERVICE


class ServiceRefused(RasidctlError):
    """The service answered with a JSON-RPC error."""

    code = ExitCode.USAGE

    def __init__(self, error: dict) -> None:
        self.error = error
        self.rpc_code = error.get("code")
        data = error.get("data") or {}
        if isinstance(data, dict) and isinstance(data.get("exit_code"), int):
            self.code = data["exit_code"]
        super().__init__(str(error.get("message", "error"))[:500])


class Client:
    def __init__(self, path: str, timeout: float = 5.0) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        try:
            self.sock.connect(path)
        except OSError as exc:
            self.sock.close()
            raise ServiceUnavailable(f"no service on {path}: {exc.strerror or exc}") from None
        self._buffer = b""
        self._ids = itertools.count(1)
        self.pending: collections.deque = collections.deque(maxlen=10_000)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _line(self) -> dict:
        while b"\n" not in self._buffer:
            if len(self._buffer) > MAX_ANSWER_BYTES:
                raise ServiceUnavailable(f"{self.path}: an answer longer than {MAX_ANSWER_BYTES} bytes")
            try:
                chunk = self.sock.recv(65536)
            except socket.timeout:
                raise ServiceUnavailable(f"{self.path}: no answer within {self.sock.gettimeout():g} s") from None
            except OSError as exc:
                raise ServiceUnavailable(f"{self.path}: {exc.strerror or exc}") from None
            if not chunk:
                raise ServiceUnavailable(f"{self.path}: the service closed the connection")
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        try:
            message = json.loads(line)
        except ValueError:
            raise ServiceUnavailable(f"{self.path}: not JSON: {line[:80]!r}") from None
        if not isinstance(message, dict):
            raise ServiceUnavailable(f"{self.path}: not a JSON-RPC message: {line[:80]!r}")
        return message

    def call(self, method: str, **params):
        """The result of ``method(params)``; raises :class:`ServiceRefused` on an error."""
        rid = next(self._ids)
        data = json.dumps({"jsonrpc": "2.0", "id": rid, "method": method, "params": params}).encode() + b"\n"
        if len(data) > MAX_LINE_BYTES:
            raise ServiceRefused({"message": f"request longer than {MAX_LINE_BYTES} bytes"})
        try:
            self.sock.sendall(data)
        except OSError as exc:
            raise ServiceUnavailable(f"{self.path}: {exc.strerror or exc}") from None
        while True:
            message = self._line()
            if "id" not in message:
                self.pending.append(message)
                continue
            if message.get("id") != rid:
                continue
            if "error" in message:
                raise ServiceRefused(message["error"] if isinstance(message["error"], dict) else {})
            return message.get("result")

    def take_buffered(self) -> bytes:
        """What arrived after the last answer and is not read yet (for a caller that reads
        the socket itself from now on)."""
        data, self._buffer = self._buffer, b""
        return data

    def notification(self) -> dict:
        """The next notification (blocking up to the socket's timeout)."""
        if self.pending:
            return self.pending.popleft()
        while True:
            message = self._line()
            if "id" not in message:
                return message
