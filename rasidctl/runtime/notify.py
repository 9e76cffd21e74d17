"""systemd's notification protocol (``sd_notify``) over an AF_UNIX datagram socket.

Under a ``Type=notify`` service, systemd passes the address of its
notification socket in ``NOTIFY_SOCKET`` (a filesystem path, or ``@name``
for the abstract namespace) and, with ``WatchdogSec=``, the watchdog period
in ``WATCHDOG_USEC`` (for the process ``WATCHDOG_PID``, when set).  The
daemon reports through :class:`Notifier`:

* ``READY=1`` once the drive is enabled and holding (start-up complete),
* ``STATUS=…`` at each phase (shown by ``systemctl status``),
* ``WATCHDOG=1`` from the event loop while the control loop is healthy, at
  most every half watchdog period (systemd kills and restarts a service
  whose pings stop for a whole period),
* ``STOPPING=1`` when it begins to stop (a trip, a signal, the end of the
  trajectory); systemd stops the watchdog then and waits for the exit;
* ``BARRIER=1`` last (``sd_notify_barrier``): wait until systemd has read
  everything sent before, so the final ``STATUS=exit: …`` is not lost in a
  race with the process's exit.

Without ``NOTIFY_SOCKET`` every method is a no-op.  A notification never
raises: a full or vanished socket is counted (``errors``, ``last_error``)
and the daemon carries on — supervision must not become a way to crash the
thing it supervises.  Sending is one non-blocking ``sendto``; nothing here
runs per 1 kHz tick.

The protocol is small enough to implement directly (``sd_notify(3)``), so
no binding to libsystemd is needed.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import time
from collections.abc import MutableMapping

#: Environment variables of the protocol (removed after reading so that
#: children, e.g. the embedded emulator, do not notify on our behalf).
ENVIRONMENT = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


class Notifier:
    """The no-op notifier: what the daemon uses when not under systemd.

    Attributes
    ----------
    enabled : bool
        ``True`` when notifications go to a socket.
    watchdog_interval : float or None
        Seconds between watchdog pings (half of ``WATCHDOG_USEC``), or
        ``None`` when the service has no watchdog.
    problem : str or None
        Why the environment asked for notifications that cannot be sent
        (an unsupported address, a malformed ``WATCHDOG_USEC``), for the
        start-up log.
    """

    enabled = False
    address: str | None = None
    watchdog_interval: float | None = None

    def __init__(self, problem: str | None = None) -> None:
        self.problem = problem
        self.sent = 0
        self.errors = 0
        self.last_error: str | None = None
        self.stopping_sent = False

    def ready(self, status: str | None = None) -> None:
        """Start-up is complete (``READY=1``), optionally with a status line."""

    def status(self, text: str) -> None:
        """A free-form status line (``STATUS=``), one line."""

    def watchdog(self) -> None:
        """Keep the service watchdog alive; rate-limited to half its period."""

    def stopping(self, status: str | None = None) -> None:
        """The service begins to stop (``STOPPING=1``); sent once."""

    def barrier(self, timeout: float = 1.0) -> bool:
        """Wait until the service manager has processed every earlier message."""
        return True

    def describe(self) -> dict:
        """What this notifier does, for the start-up log."""
        return {"notify": self.address, "watchdog_interval_s": self.watchdog_interval, "problem": self.problem}


class SystemdNotifier(Notifier):
    """Notifications to systemd's socket at ``address``.

    Parameters
    ----------
    address : str
        ``NOTIFY_SOCKET``: an absolute path, or ``@name`` (abstract namespace).
    watchdog_usec : int, optional
        ``WATCHDOG_USEC``: the watchdog period in µs; pings are sent at most
        every ``watchdog_usec / 2``.  ``None``: no watchdog pings at all.
    """

    enabled = True

    def __init__(self, address: str, watchdog_usec: int | None = None, problem: str | None = None) -> None:
        super().__init__(problem)
        if not address or address[0] not in "/@":
            raise ValueError(f"unsupported NOTIFY_SOCKET address {address!r} (a path or @name is expected)")
        self.address = address
        self._target = "\0" + address[1:] if address[0] == "@" else address
        self.watchdog_interval = watchdog_usec / 2e6 if watchdog_usec else None
        self._next_ping = float("-inf")
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._socket.setblocking(False)

    def _send(self, *fields: str) -> None:
        message = "\n".join(fields).encode("utf-8", errors="replace")
        try:
            self._socket.sendto(message, self._target)
            self.sent += 1
        except OSError as exc:  # full, refused, gone: count, never raise
            self.errors += 1
            self.last_error = exc.strerror or str(exc)

    @staticmethod
    def _line(text: str) -> str:
        return "STATUS=" + " ".join(str(text).split())

    def ready(self, status: str | None = None) -> None:
        self._send("READY=1", *([self._line(status)] if status else []))

    def status(self, text: str) -> None:
        self._send(self._line(text))

    def watchdog(self) -> None:
        if self.watchdog_interval is None:
            return
        now = time.monotonic()
        if now < self._next_ping:
            return
        self._next_ping = now + self.watchdog_interval
        self._send("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> None:
        if self.stopping_sent:
            if status:
                self.status(status)
            return
        self.stopping_sent = True
        self._send("STOPPING=1", *([self._line(status)] if status else []))

    def barrier(self, timeout: float = 1.0) -> bool:
        """``BARRIER=1`` with a pipe's write end; systemd closes it once it has
        processed everything sent before.

        Parameters
        ----------
        timeout : float
            Longest wait [s].

        Returns
        -------
        bool
            ``True`` if the manager confirmed in time, ``False`` otherwise
            (counted in ``errors`` when the message could not be sent).
        """
        read_fd, write_fd = os.pipe2(os.O_CLOEXEC)
        try:
            try:
                rights = [(socket.SOL_SOCKET, socket.SCM_RIGHTS, struct.pack("i", write_fd))]
                self._socket.sendmsg([b"BARRIER=1"], rights, 0, self._target)
                self.sent += 1
            except OSError as exc:
                self.errors += 1
                self.last_error = exc.strerror or str(exc)
                return False
            os.close(write_fd)
            write_fd = -1
            poller = select.poll()
            poller.register(read_fd, select.POLLHUP)
            return bool(poller.poll(int(timeout * 1000)))
        finally:
            os.close(read_fd)
            if write_fd >= 0:
                os.close(write_fd)

    def close(self) -> None:
        self._socket.close()


def _watchdog_usec(environ: MutableMapping[str, str]) -> tuple[int | None, str | None]:
    """``WATCHDOG_USEC`` if it is meant for this process, and any problem with it."""
    text = environ.get("WATCHDOG_USEC")
    if not text:
        return None, None
    pid = environ.get("WATCHDOG_PID")
    if pid:
        if not pid.strip().isdigit():
            return None, f"WATCHDOG_PID={pid!r} is not a process id; watchdog pings off"
        if int(pid) != os.getpid():
            return None, None  # the watchdog is another process's (e.g. a wrapper's)
    try:
        usec = int(text)
    except ValueError:
        return None, f"WATCHDOG_USEC={text!r} is not a whole number of microseconds; watchdog pings off"
    if usec <= 0:
        return None, f"WATCHDOG_USEC={text!r} is not positive; watchdog pings off"
    return usec, None


def notifier_from_environment(environ: MutableMapping[str, str] | None = None, unset: bool = True) -> Notifier:
    """The notifier the environment asks for: systemd's socket, or a no-op.

    Parameters
    ----------
    environ : mapping, optional
        The environment (default :data:`os.environ`).
    unset : bool
        Remove the protocol's variables afterwards (as ``sd_notify``'s
        ``unset_environment``), so child processes do not inherit them.

    Returns
    -------
    Notifier
        A :class:`SystemdNotifier` when ``NOTIFY_SOCKET`` holds a path or an
        ``@name``; otherwise a no-op :class:`Notifier` whose ``problem``
        says why, if a socket was asked for but cannot be used.
    """
    environ = os.environ if environ is None else environ
    address = environ.get("NOTIFY_SOCKET") or None
    usec, problem = _watchdog_usec(environ)
    if unset:
        for name in ENVIRONMENT:
            environ.pop(name, None)
    if address is None:
        return Notifier(problem)
    try:
        return SystemdNotifier(address, usec, problem)
    except ValueError as exc:
        return Notifier(f"{exc}; notifications off")
    except OSError as exc:
        return Notifier(f"cannot create the notification socket: {exc.strerror or exc}; notifications off")
