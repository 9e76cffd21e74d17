"""The live Foxglove stream: a real ``serve --foxglove``, its bridge process and real WebSocket viewers."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import struct
import subprocess
import sys
import time

import pytest
from service_host import until
from websockets.sync.client import connect

from rasidctl.errors import InputError
from rasidctl.runtime import channels
from rasidctl.tick.row import TickRow
from rasidctl.service.foxglove_bridge import parse_listen


def bridge_port(service) -> int:
    until(lambda: service.events("foxglove bridge subscribed"), timeout=60)
    return service.events("foxglove bridge listening")[0]["port"]


class Viewer:
    """A WebSocket client of the Foxglove protocol: the handshake, the channels, a subscription."""

    def __init__(self, port: int, subprotocol: str) -> None:
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol],
                                                    open_timeout=10))
        self.subprotocol = self.ws.subprotocol
        self.info = json.loads(self.ws.recv(timeout=10))
        self.channels = {}
        while len(self.channels) < len(channels.LIVE_TOPICS):
            message = json.loads(self.ws.recv(timeout=10))
            if message["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in message["channels"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": self.channels[topic]["id"]} for i, topic in enumerate(channels.LIVE_TOPICS)]}))

    def messages(self, until_event: str, timeout: float = 120.0) -> tuple[list, list]:
        """(ticks, events) received until an event whose message contains ``until_event``."""
        ticks, events = [], []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data = self.ws.recv(timeout=1)
            except TimeoutError:
                continue
            if not isinstance(data, bytes):
                continue
            opcode, subscription, _time = struct.unpack_from("<BIQ", data)
            assert opcode == 1
            message = json.loads(data[13:])
            (ticks if subscription == 0 else events).append(message)
            if subscription == 1 and until_event in message["message"]:
                return ticks, events
        raise AssertionError(f"no event {until_event!r} within {timeout} s: {[e['message'] for e in events]}")

    def close(self, abort: bool = False) -> None:
        """Close (``abort``: drop the connection at once, as a viewer that went away does,
        without the closing handshake behind the frames it never read)."""
        if abort:
            self.ws.socket.close()
        try:
            self._stack.close()
        except OSError:
            pass


def test_viewers_of_either_subprotocol_get_server_info_the_mcap_channels_and_the_live_ticks_of_a_job(service):
    s = service(["--foxglove", "127.0.0.1:0"])
    port = bridge_port(s)
    viewers = {name: Viewer(port, name) for name in ("foxglove.websocket.v1", "foxglove.sdk.v1")}
    time.sleep(0.3)  # the subscriptions are through before the job starts
    job = s.call("queue", trajectory="10mm", cycles=1)["job"]
    for subprotocol, viewer in viewers.items():
        assert viewer.subprotocol == subprotocol
        assert viewer.info["op"] == "serverInfo" and viewer.info["name"] == "rasidctl"
        for topic in channels.LIVE_TOPICS:  # the same channels as a recording's, so one layout serves both
            advertised = viewer.channels[topic]
            assert advertised["encoding"] == "json" and advertised["schemaEncoding"] == "jsonschema"
            assert advertised["schemaName"] == channels.SCHEMAS[topic][0]
            assert json.loads(advertised["schema"]) == channels.SCHEMAS[topic][1]
        ticks, events = viewer.messages(f"job {job} done")
        viewer.close()
        assert len(ticks) > 100
        assert all(set(t) == set(channels.TICK_FIELDS) | {"job"} and t["job"] == job for t in ticks)
        numbers = [t["tick"] for t in ticks]
        assert all(b - a == 10 for a, b in zip(numbers, numbers[1:]))  # 100 Hz of the 1 kHz tick, none lost
        assert {t["phase"] for t in ticks} >= {"settle", "run", "hold"}
        assert [e["message"] for e in events if e["kind"] == "phase"] == [
            f"job {job}: phase {p}" for p in ("settle", "run", "hold")]
        assert events[-1]["level"] == channels.INFO
    bridge = s.events("foxglove bridge started")[0]["pid"]
    assert s.stop() == 0  # SIGTERM: the service stops its bridge
    until(lambda: not os.path.exists(f"/proc/{bridge}") or open(f"/proc/{bridge}/stat").read().split()[2] == "Z",
          timeout=10)


def test_a_viewer_that_never_reads_delays_neither_the_job_nor_another_viewer(service):
    s = service(["--foxglove", "127.0.0.1:0"])
    port = bridge_port(s)
    stuck = Viewer(port, "foxglove.websocket.v1")  # subscribed, and from now on never reads
    viewer = Viewer(port, "foxglove.sdk.v1")
    time.sleep(0.3)
    jobs = [s.call("queue", cycles=1)["job"] for _ in range(2)]
    ticks, _events = viewer.messages(f"job {jobs[-1]} done", timeout=300)
    for job in jobs:
        record = s.wait_job(job)
        assert record["state"] == "done", record
        summary = s.call("history", job=job)["jobs"][0]["summary"]
        assert summary["missed_ticks"] == 0
    assert {t["job"] for t in ticks} == set(jobs) and ticks[-1]["phase"] == "hold"  # to the end of the last job
    for job in jobs:  # every tick of both (100 Hz: every tenth), none lost for the stuck viewer's sake
        numbers = [t["tick"] for t in ticks if t["job"] == job]
        assert all(b - a == 10 for a, b in zip(numbers, numbers[1:])), job
    stuck.close(abort=True)
    viewer.close()


def process_sockets(pid: int) -> set[int]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def listening_inet_sockets() -> set[int]:
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as handle:
            for line in list(handle)[1:]:
                fields = line.split()
                if fields[3] == "0A":  # LISTEN
                    out.add(int(fields[9]))
    return out


def test_the_control_process_keeps_no_network_listener_and_a_killed_service_takes_its_bridge_along(service):
    s = service(["--foxglove", "127.0.0.1:0"])
    port = bridge_port(s)
    bridge = s.events("foxglove bridge started")[0]["pid"]
    listening = listening_inet_sockets()
    assert not process_sockets(s.proc.pid) & listening  # the service: AF_UNIX only
    assert process_sockets(bridge) & listening  # the bridge listens
    s.proc.kill()  # SIGKILL: the service cannot stop its child; the child sees it gone
    s.proc.wait(30)
    until(lambda: not os.path.exists(f"/proc/{bridge}") or open(f"/proc/{bridge}/stat").read().split()[2] == "Z",
          timeout=15)
    with socket.socket() as probe:  # the port is free again
        probe.bind(("127.0.0.1", port))


@pytest.mark.parametrize("text, expected", [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
                                            ("[::1]:8765", ("::1", 8765)), ("localhost:0", ("localhost", 0))])
def test_a_port_alone_is_loopback_and_any_other_host_only_when_given(text, expected):
    assert parse_listen(text) == expected


@pytest.mark.parametrize("text", ["", "x", "70000", ":8765", "host:", "1:-1"])
def test_a_malformed_address_is_refused(text):
    with pytest.raises(InputError, match="expected PORT or HOST:PORT"):
        parse_listen(text)


def test_serve_refuses_a_malformed_address_before_it_starts(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "serve", "--emulator", "--socket",
                           str(tmp_path / "s.sock"), "--foxglove", "localhost:99999"], capture_output=True, text=True,
                          timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and "--foxglove" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "s.sock").exists()


def test_lines_that_are_not_the_services_are_counted_and_the_stream_goes_on(tmp_path):
    """A fake service: it answers the subscription, and in the same write sends what no
    service sends (nested beyond reason, NaN, not objects, not JSON) around real ticks."""
    path = str(tmp_path / "fake.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(path)
    server.listen(1)
    tick = {"jsonrpc": "2.0", "method": "telemetry", "params": {"job": 9, **channels.tick_message(
        TickRow(1.0, 1000, 1, 1, 0.01, 0.0, 0.0, 0.0101, 0.0, 0.0, 1.5, 1.5, 0.0, 3, 1, 1006, 0.01, 2.0, 1e-6, 6, 50.0,
         0.5, 1.0, 2.0), 100.0)}}
    garbage = [b"[" * 20_000 + b"]" * 20_000, b'{"jsonrpc":"2.0","method":"telemetry","params":{"x":NaN}}',
               b'"a string"', b'{"method":"telemetry","params":5}', b"not json"]
    stderr = (tmp_path / "bridge.stderr").open("wb")
    bridge = subprocess.Popen([sys.executable, "-m", "rasidctl", "foxglove-bridge", "--socket", path, "--listen",
                               "127.0.0.1:0"], stdin=subprocess.DEVNULL, stderr=stderr)
    try:
        def listening():
            for line in (tmp_path / "bridge.stderr").read_text().splitlines():
                if '"foxglove bridge listening"' in line:
                    return json.loads(line)["port"]
        port = until(listening, timeout=60)
        viewer = Viewer(port, "foxglove.websocket.v1")
        time.sleep(0.3)
        connection, _ = server.accept()  # only now: the viewer is subscribed before anything comes
        connection.settimeout(10)
        request = json.loads(connection.recv(65536).split(b"\n")[0])
        assert request["method"] == "subscribe"
        answer = {"jsonrpc": "2.0", "id": request["id"], "result": {"subscribed": True}}
        lines = [json.dumps(answer).encode(), json.dumps(tick).encode(), *garbage,
                 json.dumps({**tick, "params": {**tick["params"], "tick": 1010}}).encode()]
        connection.sendall(b"\n".join(lines) + b"\n")
        connection.sendall(json.dumps({"jsonrpc": "2.0", "method": "event", "params": {
            "kind": "job", "job": 9, "state": "done", "exit_code": 0, "exit_reason": "trajectory complete"}}).encode()
            + b"\n")
        ticks, events = viewer.messages("job 9 done", timeout=30)
        assert [t["tick"] for t in ticks] == [1000, 1010]  # the one sent with the answer too
        assert bridge.poll() is None
        viewer.close()
    finally:
        bridge.terminate()
        bridge.wait(30)
        stderr.close()
        server.close()
    stopped = [json.loads(line) for line in (tmp_path / "bridge.stderr").read_text().splitlines()
               if '"foxglove bridge stopped"' in line]
    assert stopped and stopped[0]["malformed"] == len(garbage) and stopped[0]["ticks"] == 2
    assert bridge.returncode == 0
