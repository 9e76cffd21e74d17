"""systemd's end of the notification protocol, for the tests: a bound AF_UNIX datagram socket."""

from __future__ import annotations

import socket
import threading
import time


class Listener:
    """systemd's end of the protocol: a bound datagram socket and what arrived, timestamped."""

    def __init__(self, address: str) -> None:
        self.address = address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + address[1:] if address.startswith("@") else address)
        self.messages: list = []  # (monotonic time, {key: value})
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except OSError:
                return
            fields = dict(line.split("=", 1) for line in data.decode().splitlines())
            self.messages.append((time.monotonic(), fields))

    def close(self) -> None:
        time.sleep(0.1)  # the last datagrams are already queued; let the reader take them
        self.sock.close()

    # views of the sequence
    def tags(self) -> list:
        """One tag per message: READY, WATCHDOG, STOPPING or the STATUS text."""
        out = []
        for _, fields in self.messages:
            for key in ("READY", "WATCHDOG", "STOPPING"):
                if key in fields:
                    out.append(key)
            if "STATUS" in fields:
                out.append("STATUS=" + fields["STATUS"])
        return out

    def index(self, predicate) -> int:
        for i, tag in enumerate(self.tags()):
            if predicate(tag):
                return i
        raise AssertionError(f"not found in {self.tags()}")
