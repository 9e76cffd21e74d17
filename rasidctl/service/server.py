"""The service's local API: a Unix socket, newline-delimited JSON-RPC 2.0 (``docs/api.md``).

The socket is created mode 0660 (group ``rasidctl`` when that group exists)
in a directory the service can write; there is no network listener. A
socket file left by a dead service is replaced; one a live service answers
on is not (the second service refuses to start, exit 2). Every input is
bounded: at most :data:`MAX_CLIENTS` connections (one more is told so and
closed), one line of at most :data:`rasidctl.service.rpc.MAX_LINE_BYTES`
(a longer one is answered with an error and the connection closed, since
the rest of it cannot be framed), requests answered one at a time per
connection, in order.
"""

from __future__ import annotations

import asyncio
import grp
import os
import socket
import stat
from pathlib import Path

from rasidctl.errors import InputError
from rasidctl.logs import get_logger
from rasidctl.service import rpc
from rasidctl.service.telemetry import RATES

#: The default socket (``/run/rasidctl`` is the unit's RuntimeDirectory).
DEFAULT_SOCKET = "/run/rasidctl/rasidctl.sock"
#: Most connections at once.
MAX_CLIENTS = 32
#: Connections beyond the bound read at once (for their estop / stop / status).
MAX_OVERFLOW = 64
#: How long such a connection may take to send its one line [s].
OVERFLOW_READ_TIMEOUT = 2.0
#: The methods answered even beyond the connection bound.
CONTROL_METHODS = ("estop", "stop", "status")
#: The group that may use the socket, if it exists.
SOCKET_GROUP = "rasidctl"


def _live(path: str) -> bool:
    """Someone accepts connections on ``path``."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(0.5)
    try:
        probe.connect(path)
        return True
    except OSError:
        return False
    finally:
        probe.close()


def prepare_socket_path(path: str) -> None:
    """Refuse a path we must not take; remove a dead service's socket."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        if not Path(path).parent.is_dir():
            raise InputError(f"--socket {path}: the directory {Path(path).parent} does not exist") from None
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise InputError(f"--socket {path}: exists and is not a socket (not removed)")
    if _live(path):
        raise InputError(f"--socket {path}: another service answers on it")
    os.unlink(path)


class ApiServer:
    """Accepts connections and answers their requests through the service."""

    def __init__(self, service, path: str, idle_timeout: float = 300.0) -> None:
        self.service, self.path = service, path
        self.idle_timeout = idle_timeout
        self.log = get_logger()
        self.clients = 0
        self.refused_connections = 0
        self.overflowing = 0
        self.errors = 0
        self._server = None
        self._next_key = 0

    async def start(self) -> "ApiServer":
        prepare_socket_path(self.path)
        old = os.umask(0o117)  # the socket is created 0660
        try:
            self._server = await asyncio.start_unix_server(self._client, path=self.path, limit=rpc.MAX_LINE_BYTES)
        finally:
            os.umask(old)
        try:
            os.chown(self.path, -1, grp.getgrnam(SOCKET_GROUP).gr_gid)
        except (KeyError, PermissionError, OSError):
            pass  # no such group here (or not ours to give): 0660, the service's own group
        os.chmod(self.path, 0o660)
        self.log.info("api listening", socket=self.path, api=rpc.API_VERSION)
        return self

    def close(self) -> None:
        if self._server is not None:
            self._server.close()
        try:
            os.unlink(self.path)
        except OSError:
            pass

    async def wait_closed(self) -> None:
        if self._server is not None:
            try:
                await asyncio.wait_for(self._server.wait_closed(), 1.0)
            except asyncio.TimeoutError:
                pass

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self.clients >= MAX_CLIENTS:
            await self._overflow(reader, writer)
            return
        self.clients += 1
        self._next_key += 1
        key = self._next_key
        try:
            while True:
                try:
                    subscribed = key in self.service.hub.subscribers
                    line = await asyncio.wait_for(reader.readuntil(b"\n"), None if subscribed else self.idle_timeout)
                except asyncio.TimeoutError:
                    return  # a silent connection gives its place back
                except asyncio.IncompleteReadError as exc:
                    if exc.partial.strip():  # a last line without its newline: answer it too
                        await self._answer(exc.partial, key, writer)
                    return
                except asyncio.LimitOverrunError:
                    writer.write(rpc.error_response(None, rpc.RpcError(
                        rpc.INVALID_REQUEST, f"invalid request: line longer than {rpc.MAX_LINE_BYTES} bytes")))
                    self.errors += 1
                    return
                if not line.strip():
                    continue
                await self._answer(line, key, writer)
                if writer.transport.get_write_buffer_size() > 4 * rpc.MAX_LINE_BYTES:
                    await writer.drain()  # a client that sends but never reads waits (only it)
        except (ConnectionError, asyncio.CancelledError):
            return
        finally:
            self.clients -= 1
            self.service.hub.unsubscribe(key)
            await self._close(writer)

    async def _overflow(self, reader, writer) -> None:
        """A connection beyond :data:`MAX_CLIENTS`: its first line is still answered if it
        is ``estop``, ``stop`` or ``status`` (a full house must never block an emergency
        stop), anything else gets -32000; then it is closed. At most
        :data:`MAX_OVERFLOW` such connections are read at once; beyond, each gets the
        error at once."""
        self.refused_connections += 1
        full = rpc.error_response(None, rpc.RpcError(rpc.REFUSED, f"refused: {MAX_CLIENTS} connections already"))
        if self.overflowing >= MAX_OVERFLOW:
            writer.write(full)
            await self._close(writer)
            return
        self.overflowing += 1
        try:
            try:
                line = await asyncio.wait_for(reader.readuntil(b"\n"), OVERFLOW_READ_TIMEOUT)
                rid, method, params, answer = rpc.parse_request(line)
            except (asyncio.TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, rpc.RpcError,
                    ConnectionError):
                writer.write(full)
                return
            if method in CONTROL_METHODS:
                await self._answer(line, -1, writer)
            elif answer:
                writer.write(rpc.error_response(rid, rpc.RpcError(
                    rpc.REFUSED, f"refused: {MAX_CLIENTS} connections already (only "
                                 f"{', '.join(CONTROL_METHODS)} are answered beyond them)")))
        finally:
            self.overflowing -= 1
            await self._close(writer)

    async def _answer(self, line: bytes, key: int, writer) -> None:
        rid, answer = None, True  # a line that is not even a request is answered (id null)
        try:
            rid, method, params, answer = rpc.parse_request(line)
            result = await self._call(method, params, key, writer)
            if answer:
                writer.write(rpc.response(rid, result))
        except rpc.RpcError as exc:
            self.errors += 1
            if answer:
                writer.write(rpc.error_response(getattr(exc, "id", rid), exc))
        except Exception as exc:  # noqa: BLE001 - a bug answers -32603 and the service stays up
            self.errors += 1
            self.log.error("api internal error", detail=f"{type(exc).__name__}: {exc}")
            if answer:
                writer.write(rpc.error_response(rid, rpc.RpcError(rpc.INTERNAL_ERROR,
                                                                  f"internal error: {type(exc).__name__}")))

    async def _call(self, method: str, params: dict, key: int, writer):
        service = self.service
        if method == "run":
            return await service.submit(params, now=True)
        if method == "queue":
            return await service.submit(params, now=False)
        if method == "stop":
            return service.stop(params)
        if method == "estop":
            rpc.take(params, {})
            return service.estop()
        if method == "status":
            rpc.take(params, {})
            return service.status()
        if method == "history":
            return service.history(params)
        if method == "clear_fault":
            rpc.take(params, {})
            return await service.clear_fault()
        if method == "reload":
            return service.reload(params)
        if method == "commission":
            return service.commission(params)
        if method == "subscribe":
            args = rpc.take(params, {"telemetry_hz": ((int,), 100), "events": ((bool,), True),
                                     "telemetry": ((bool,), True)})
            if args["telemetry_hz"] not in RATES:
                raise rpc.RpcError(rpc.INVALID_PARAMS, "invalid params: telemetry_hz must be one of "
                                                       + ", ".join(map(str, RATES)))
            if key < 0:
                raise rpc.RpcError(rpc.REFUSED, "refused: no subscriptions beyond the connection bound")
            service.hub.subscribe(key, writer, args["telemetry_hz"], args["events"], args["telemetry"])
            return {"subscribed": True, **args}
        if method == "unsubscribe":
            rpc.take(params, {})
            service.hub.unsubscribe(key)
            return {"subscribed": False}
        raise rpc.RpcError(rpc.METHOD_NOT_FOUND, f"method not found: {method[:64]!r}")

    @staticmethod
    async def _close(writer) -> None:
        """Send what is buffered, then close: a write-side shutdown first, so the
        client reads our last line instead of a reset."""
        try:
            if writer.can_write_eof():
                writer.write_eof()
            writer.close()
            await asyncio.wait_for(writer.wait_closed(), 1.0)
        except (ConnectionError, asyncio.TimeoutError, OSError):
            pass
