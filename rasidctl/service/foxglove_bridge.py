"""The live stream: the service's telemetry over the Foxglove WebSocket protocol, from a process of its own.

``rasidctl foxglove-bridge --socket S --listen HOST:PORT`` (started by
``rasidctl serve --foxglove HOST:PORT``, or as a unit of its own under
systemd: ``deploy/rasidctl-foxglove.service``) subscribes to the service's
API socket (``subscribe``, docs/api.md) like any viewer and serves what it
gets with the ``foxglove-sdk`` package's WebSocket server (subprotocol
``foxglove.sdk.v1`` or ``foxglove.websocket.v1``, below). The control process therefore keeps no network
listener, and its sandbox (``PrivateNetwork=yes``) stays.

Channels: ``/rasidctl/tick`` and ``/rasidctl/events`` with the schemas of
:mod:`rasidctl.runtime.channels`, the same as an MCAP recording's, so one
Foxglove layout (``deploy/foxglove-layout.json``) works live and on a file.
Times are the bridge's wall clock when a message arrives.

The protocol is the SDK's. Since 0.10 the SDK negotiates only the
protocol's new name, ``foxglove.sdk.v1``, and refuses (HTTP 400) viewers
that ask for ``foxglove.websocket.v1`` (Lichtblick before its 2025 release
that added the new name, PlotJuggler's client, roslibjs-foxglove), though
both names are the same protocol (foxglove/ros-foxglove-bridge#382). So the
SDK's server listens on a private loopback port, and :class:`SubprotocolFront`
listens on ``HOST:PORT``, accepts either name and relays each viewer's
frames to a connection of its own to the SDK, unchanged (it does not read
them).

A slow viewer never delays the service: the service drops (and counts) what
the bridge's socket cannot take (:data:`rasidctl.service.telemetry.MAX_BUFFERED_BYTES`);
the SDK keeps at most :data:`BACKLOG` messages per viewer connection,
dropping the oldest, while the front's relay of a viewer is blocked by
that viewer's socket (the ``websockets`` library's bounded buffers: 16
frames read ahead, 32 KiB to write). A service that goes away (restart, stop) is waited for and
re-subscribed every :data:`RECONNECT_PERIOD`; the viewers stay connected.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time

from rasidctl.errors import ExitCode, InputError
from rasidctl.logs import get_logger
from rasidctl.runtime import channels
from rasidctl.service.client import Client, ServiceRefused, ServiceUnavailable
from rasidctl.service.rpc import MAX_LINE_BYTES

#: Messages kept per viewer before the oldest is dropped (2 s of ticks at 500 Hz).
BACKLOG = 1000
#: Default rate of the tick channel [Hz] (a divisor of the 1 kHz tick; docs/api.md).
DEFAULT_HZ = 100
#: Between attempts to reach the service [s].
RECONNECT_PERIOD = 1.0
#: How often the reader looks at the stop flag [s].
POLL = 0.2


#: Viewers at once; one more is closed at once (1013, try again later).
MAX_VIEWERS = 16
#: The subprotocols the front accepts: the SDK's name first, the older name of the same protocol.
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


class SubprotocolFront:
    """A WebSocket server (``websockets``) on ``host:port`` that relays each viewer to the
    SDK's server on ``upstream`` (a loopback port), accepting either subprotocol name.

    Runs its own asyncio loop in a daemon thread; :meth:`stop` ends it.
    """

    def __init__(self, host: str, port: int, upstream: int) -> None:
        import asyncio

        self.upstream = f"ws://127.0.0.1:{upstream}"
        self.viewers = 0
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(host, port), name="foxglove-front", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise InputError(f"--foxglove {host}:{port}: cannot listen: {self._error}")
        if not self._ready.is_set():
            raise InputError(f"--foxglove {host}:{port}: the server did not start within 10 s")

    def _run(self, host: str, port: int) -> None:
        import asyncio

        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve(host, port))
        except BaseException as exc:  # the listen failed: said to the constructor
            self._error = exc
            self._ready.set()

    async def _serve(self, host: str, port: int) -> None:
        import asyncio

        from websockets.asyncio.server import serve

        self._stopped = asyncio.Event()
        async with serve(self._relay, host, port, subprotocols=list(SUBPROTOCOLS), compression=None,
                         max_size=MAX_LINE_BYTES) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stopped.wait()

    async def _relay(self, viewer) -> None:
        import asyncio

        from websockets.asyncio.client import connect
        from websockets.exceptions import WebSocketException

        if self.viewers >= MAX_VIEWERS:
            await viewer.close(1013, f"at most {MAX_VIEWERS} viewers")  # "try again later"
            return
        self.viewers += 1
        try:
            async with connect(self.upstream, subprotocols=[SUBPROTOCOLS[0]], compression=None,
                               max_size=None) as sdk:
                async def pipe(source, sink):
                    async for frame in source:
                        await sink.send(frame)

                tasks = [asyncio.create_task(pipe(viewer, sdk)), asyncio.create_task(pipe(sdk, viewer))]
                done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for task in pending:
                    task.cancel()
        except (OSError, WebSocketException, asyncio.CancelledError):
            pass  # a viewer or the SDK went away: that viewer's relay ends
        finally:
            self.viewers -= 1

    def stop(self) -> None:
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(5.0)


def parse_listen(text: str) -> tuple[str, int]:
    """``PORT`` (loopback) or ``HOST:PORT`` (that host, given explicitly) → ``(host, port)``.

    Raises
    ------
    InputError
        (exit 2) Not a port of 0 to 65535 (0: any free port), or an empty host.
    """
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = "127.0.0.1"
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535 or (sep and not host):
        raise InputError(f"--foxglove {text!r}: expected PORT or HOST:PORT (port 0 to 65535)")
    return host, port


def _level_of(event: dict) -> int:
    kind = event.get("kind")
    if kind == "fault":
        return channels.ERROR if event.get("latched") else channels.INFO
    if kind == "job" and event.get("state") == "failed":
        return channels.ERROR
    if kind == "drive" and not event.get("connected", True):
        return channels.WARNING
    return channels.INFO


def _text_of(event: dict) -> str:
    kind = event.get("kind")
    if kind == "job":
        text = f"job {event.get('job')} {event.get('state')}"
        if event.get("exit_reason"):
            text += f": {event['exit_reason']}"
            if event.get("exit_code") is not None:
                text += f" (exit {event['exit_code']})"
        return text
    if kind == "phase":
        return f"job {event.get('job')}: phase {event.get('phase')}"
    if kind == "fault":
        return f"fault latched: {event['latched']}" if event.get("latched") else \
            f"fault cleared: {event.get('cleared')}"
    if kind == "drive":
        return ("drive connected: " + str(event.get("device"))) if event.get("connected") else \
            ("drive disconnected: " + str(event.get("detail")))
    return json.dumps(event)[:500]


class Bridge:
    """The service's subscription on one side, the Foxglove server on the other.

    Parameters
    ----------
    socket_path : str
        The service's API socket.
    host, port : str, int
        Where the WebSocket server listens (port 0: any free port, :attr:`port`).
    hz : int
        The tick channel's rate (one of :data:`rasidctl.service.telemetry.RATES`).
    """

    def __init__(self, socket_path: str, host: str, port: int, hz: int = DEFAULT_HZ,
                 parent: int | None = None) -> None:
        import foxglove

        self.socket_path, self.hz, self.parent = socket_path, hz, parent
        self.log = get_logger()
        self.stop_flag = threading.Event()
        self.counts = {"ticks": 0, "events": 0, "malformed": 0, "connects": 0}
        self._context = foxglove.Context()
        self._channels = {
            topic: foxglove.Channel(topic, schema=foxglove.Schema(name=channels.SCHEMAS[topic][0],
                                                                  encoding="jsonschema",
                                                                  data=channels.schema_bytes(topic)),
                                    message_encoding="json", context=self._context)
            for topic in channels.LIVE_TOPICS}
        try:
            self.server = foxglove.start_server(name="rasidctl", host="127.0.0.1", port=0, context=self._context,
                                                message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK's own error type
            raise InputError(f"the Foxglove server did not start: {exc}") from None
        try:
            self.front = SubprotocolFront(host, port, self.server.port)
        except InputError:
            self.server.stop()
            raise
        self.host, self.port = host, self.front.port

    def stop(self, *_args) -> None:
        self.stop_flag.set()

    def _orphaned(self) -> bool:
        """Started by ``serve`` (:attr:`parent`), and ``serve`` is gone (a SIGKILL leaves no
        one to stop us): the port must not stay taken."""
        return self.parent is not None and os.getppid() != self.parent

    def run(self) -> int:
        """Serve until :meth:`stop` (SIGTERM): exit code 0."""
        self.log.info("foxglove bridge listening", host=self.host, port=self.port, socket=self.socket_path,
                      telemetry_hz=self.hz, topics=list(channels.LIVE_TOPICS))
        waiting_said = False
        try:
            while not self.stop_flag.is_set() and not self._orphaned():
                try:
                    self._serve_once()
                    waiting_said = False
                except ServiceUnavailable as exc:
                    if not waiting_said:
                        self.log.warning("foxglove bridge: service not reachable, retrying", detail=str(exc))
                        waiting_said = True
                except ServiceRefused as exc:
                    self.log.error("foxglove bridge: subscription refused", detail=str(exc))
                self.stop_flag.wait(RECONNECT_PERIOD)
        finally:
            self.front.stop()
            self.server.stop()
            self.log.info("foxglove bridge stopped", **self.counts)
        return ExitCode.OK

    def _serve_once(self) -> None:
        """One connection to the service: subscribe, forward until it closes or we stop."""
        with Client(self.socket_path, timeout=5.0) as client:
            client.call("subscribe", telemetry_hz=self.hz, events=True, telemetry=True)
            self.counts["connects"] += 1
            self.log.info("foxglove bridge subscribed", socket=self.socket_path)
            for message in list(client.pending):
                self._forward(message)
            client.pending.clear()
            sock = client.sock
            sock.settimeout(POLL)
            chunk = client.take_buffered()  # what came with the answer is the stream's start
            buffer = b""
            while not self.stop_flag.is_set():
                if chunk:
                    buffer += chunk
                    *lines, buffer = buffer.split(b"\n")
                    if len(buffer) > MAX_LINE_BYTES:  # a line beyond the API's bound: not the service
                        raise ServiceUnavailable(f"{self.socket_path}: a line longer than {MAX_LINE_BYTES} bytes")
                    for line in lines:
                        try:
                            self._forward(json.loads(line))
                        except (ValueError, TypeError, RecursionError):  # not what the service sends: counted
                            self.counts["malformed"] += 1
                if self._orphaned():
                    self.stop()
                    break
                try:
                    chunk = sock.recv(1 << 16)
                except socket.timeout:
                    chunk = b""
                    continue
                except OSError as exc:
                    raise ServiceUnavailable(f"{self.socket_path}: {exc.strerror or exc}") from None
                if not chunk:
                    raise ServiceUnavailable(f"{self.socket_path}: the service closed the connection")

    def _forward(self, message) -> None:
        if not isinstance(message, dict) or not isinstance(message.get("params"), dict):
            self.counts["malformed"] += 1
            return
        params, now = message["params"], time.time_ns()
        method = message.get("method")
        if method == "telemetry":
            self._channels[channels.TICK].log(channels.encode(params), log_time=now)
            self.counts["ticks"] += 1
        elif method == "event":
            kind = str(params.get("kind", ""))[:40]
            tick = params.get("tick") if isinstance(params.get("tick"), int) else None
            log = channels.log_message(now, _level_of(params), kind, _text_of(params), tick)
            self._channels[channels.EVENTS].log(channels.encode(log), log_time=now)
            self.counts["events"] += 1
        else:
            self.counts["malformed"] += 1


def run_bridge(socket_path: str, listen: str, hz: int = DEFAULT_HZ, with_parent: bool = False) -> int:
    """The ``foxglove-bridge`` command: serve until SIGTERM or SIGINT (or, ``with_parent``,
    until the process that started it is gone). A bridge never runs real-time: it
    drops any SCHED_FIFO it inherited (``serve`` under ``chrt``)."""
    from rasidctl.service.jobs import lower_priority

    lower_priority()
    host, port = parse_listen(listen)
    bridge = Bridge(socket_path, host, port, hz, parent=os.getppid() if with_parent else None)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, bridge.stop)
    return bridge.run()
