"""The live Foxglove stream: a real ``serve --foxglove``, its bridge process and real WebSocket viewers."""

from __future__ import annotations

import contextlib
import json
import os
import struct
import subprocess
import sys
import time

import pytest
from service_host import until
from websockets.sync.client import connect

from rasidctl.errors import InputError
from rasidctl.runtime import channels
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

    def close(self) -> None:
        self._stack.close()


@pytest.mark.parametrize("subprotocol", ["foxglove.websocket.v1", "foxglove.sdk.v1"])
def test_a_viewer_gets_server_info_the_mcap_channels_and_the_live_ticks_of_a_job(service, subprotocol):
    s = service(["--foxglove", "127.0.0.1:0"])
    viewer = Viewer(bridge_port(s), subprotocol)
    assert viewer.subprotocol == subprotocol
    assert viewer.info["op"] == "serverInfo" and viewer.info["name"] == "rasidctl"
    for topic in channels.LIVE_TOPICS:  # the same channels as a recording's, so one layout serves both
        advertised = viewer.channels[topic]
        assert advertised["encoding"] == "json" and advertised["schemaEncoding"] == "jsonschema"
        assert advertised["schemaName"] == channels.SCHEMAS[topic][0]
        assert json.loads(advertised["schema"]) == channels.SCHEMAS[topic][1]
    time.sleep(0.3)  # the subscription is through before the job starts
    job = s.call("queue", trajectory="10mm", cycles=1)["job"]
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


def test_a_viewer_that_never_reads_delays_neither_the_job_nor_another_viewer(service):
    s = service(["--foxglove", "127.0.0.1:0"])
    port = bridge_port(s)
    stuck = Viewer(port, "foxglove.websocket.v1")  # subscribed, and from now on never reads
    viewer = Viewer(port, "foxglove.sdk.v1")
    time.sleep(0.3)
    # three jobs of two cycles: about 1400 tick messages, more than the SDK keeps for one viewer (1000)
    jobs = [s.call("queue", cycles=2)["job"] for _ in range(3)]
    ticks, _events = viewer.messages(f"job {jobs[-1]} done", timeout=300)
    for job in jobs:
        record = s.wait_job(job)
        assert record["state"] == "done", record
        summary = s.call("history", job=job)["jobs"][0]["summary"]
        assert summary["missed_ticks"] == 0
    assert {t["job"] for t in ticks} == set(jobs) and ticks[-1]["phase"] == "hold"  # to the end of the last job
    stuck.close()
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


def test_the_control_process_keeps_no_network_listener_and_its_bridge_ends_with_it(service):
    s = service(["--foxglove", "127.0.0.1:0"])
    bridge_port(s)
    bridge = s.events("foxglove bridge started")[0]["pid"]
    listening = listening_inet_sockets()
    assert not process_sockets(s.proc.pid) & listening  # the service: AF_UNIX only
    assert process_sockets(bridge) & listening  # the bridge listens
    assert s.stop() == 0
    until(lambda: not os.path.exists(f"/proc/{bridge}") or open(f"/proc/{bridge}/stat").read().split()[2] == "Z",
          timeout=10)


@pytest.mark.parametrize("text, expected", [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
                                            ("[::1]:8765", ("::1", 8765)), ("localhost:0", ("localhost", 0))])
def test_a_port_alone_is_loopback_and_any_other_host_only_when_given(text, expected):
    assert parse_listen(text) == expected


@pytest.mark.parametrize("text", ["", "x", "70000", ":8765", "host:", "1:-1"])
def test_a_malformed_address_is_refused_before_the_service_starts(text, tmp_path):
    with pytest.raises(InputError):
        parse_listen(text)
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "serve", "--emulator", "--socket",
                           str(tmp_path / "s.sock"), "--foxglove", text], capture_output=True, text=True,
                          timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and "--foxglove" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "s.sock").exists()
