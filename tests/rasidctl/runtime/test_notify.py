"""sd_notify over real AF_UNIX datagram sockets: addresses, messages, rate limit, failures."""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
import uuid

import pytest

from rasidctl.runtime.notify import Notifier, SystemdNotifier, notifier_from_environment


@pytest.fixture(autouse=True)
def notifiers_closed(monkeypatch):
    """Every SystemdNotifier a test makes is closed after it (its socket is the daemon's to close)."""
    made = []
    opened = SystemdNotifier.__init__

    def tracked(self, *args, **kwargs):
        opened(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(SystemdNotifier, "__init__", tracked)
    yield
    for notifier in made:
        notifier.close()


@pytest.fixture
def path_socket(tmp_path):
    """A bound datagram socket at a filesystem path, as systemd's /run/systemd/notify."""
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    yield path, sock
    sock.close()


@pytest.fixture
def abstract_socket():
    """A bound datagram socket in the abstract namespace, addressed as ``@name``."""
    name = f"rasidctl-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    yield "@" + name, sock
    sock.close()


def drain(sock) -> list:
    sock.settimeout(0.05)
    out = []
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except (TimeoutError, BlockingIOError):
        return out


def test_without_notify_socket_the_notifier_is_a_silent_no_op():
    env = {"PATH": "/bin"}
    notifier = notifier_from_environment(env)
    assert type(notifier) is Notifier and not notifier.enabled and notifier.problem is None
    notifier.ready("x")
    notifier.status("x")
    notifier.watchdog()
    notifier.stopping("x")
    assert notifier.sent == 0


def test_messages_reach_a_socket_at_a_filesystem_path_exactly_as_the_protocol_spells_them(path_socket):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    assert notifier.enabled and notifier.address == path
    notifier.status("handshake with /dev/rasid")
    notifier.ready("phase settle: holding")
    notifier.stopping("phase stopping: SIGTERM")
    assert [sock.recv(4096) for _ in range(3)] == [
        b"STATUS=handshake with /dev/rasid",
        b"READY=1\nSTATUS=phase settle: holding",
        b"STOPPING=1\nSTATUS=phase stopping: SIGTERM",
    ]


def test_an_at_name_is_sent_to_the_abstract_namespace(abstract_socket):
    address, sock = abstract_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": address})
    notifier.ready()
    assert sock.recv(4096) == b"READY=1"


def test_a_status_text_is_kept_on_one_line():
    # a newline would start a new KEY=VALUE assignment in the datagram
    sender = SystemdNotifier("@unused")
    assert sender._line("link lost:\n no SENSOR\tframe") == "STATUS=link lost: no SENSOR frame"


def test_watchdog_pings_are_rate_limited_to_half_of_watchdog_usec(path_socket):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
    assert notifier.watchdog_interval == pytest.approx(0.05)
    start = time.monotonic()
    while time.monotonic() - start < 0.16:  # the daemon's timer calls it every 5 ms
        notifier.watchdog()
        time.sleep(0.001)
    pings = drain(sock)
    assert set(pings) == {"WATCHDOG=1"}
    assert 3 <= len(pings) <= 4  # t = 0, 50, 100, 150 ms


def test_no_watchdog_pings_without_watchdog_usec(path_socket):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    notifier.watchdog()
    notifier.status("alive")
    assert drain(sock) == ["STATUS=alive"]


def test_a_watchdog_meant_for_another_process_is_not_pinged(path_socket):
    path, sock = path_socket
    other = str(os.getpid() + 1)
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000", "WATCHDOG_PID": other})
    notifier.watchdog()
    notifier.ready()
    assert drain(sock) == ["READY=1"]


def test_a_watchdog_for_this_process_is_pinged(path_socket):
    path, sock = path_socket
    mine = str(os.getpid())
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000", "WATCHDOG_PID": mine})
    notifier.watchdog()
    assert drain(sock) == ["WATCHDOG=1"]


@pytest.mark.parametrize("usec", ["abc", "-5", "0"])
def test_a_malformed_watchdog_usec_turns_pings_off_and_says_why(path_socket, usec):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": usec})
    assert notifier.enabled and notifier.watchdog_interval is None
    assert "WATCHDOG_USEC" in notifier.problem
    notifier.watchdog()
    assert drain(sock) == []


@pytest.mark.parametrize("address", ["relative/path", "vsock:2:1234"])
def test_an_unsupported_address_disables_notifications_with_a_reason(address):
    notifier = notifier_from_environment({"NOTIFY_SOCKET": address})
    assert not notifier.enabled
    assert "unsupported NOTIFY_SOCKET address" in notifier.problem


def test_the_variables_are_removed_so_children_do_not_notify_for_us(path_socket):
    path, _ = path_socket
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": str(os.getpid()), "HOME": "/"}
    notifier_from_environment(env)
    assert env == {"HOME": "/"}
    kept = {"NOTIFY_SOCKET": path}
    notifier_from_environment(kept, unset=False)
    assert kept == {"NOTIFY_SOCKET": path}


def test_stopping_is_sent_once_and_later_texts_become_status_lines(path_socket):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    notifier.stopping("phase stopping: drive fault")
    notifier.stopping()
    notifier.stopping("exit: drive fault (code 21)")
    assert drain(sock) == ["STOPPING=1\nSTATUS=phase stopping: drive fault", "STATUS=exit: drive fault (code 21)"]


def test_a_vanished_socket_is_counted_never_raised(tmp_path):
    path = str(tmp_path / "gone")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    sock.close()
    os.unlink(path)
    notifier.ready()
    notifier.status("still running")
    assert notifier.sent == 0 and notifier.errors == 2
    assert notifier.last_error  # e.g. "No such file or directory"


def test_a_full_socket_buffer_drops_the_message_instead_of_blocking(path_socket):
    path, _ = path_socket  # bound, but nobody reads it
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    start = time.monotonic()
    for _ in range(5000):
        notifier.status("x" * 200)
    assert time.monotonic() - start < 2.0
    assert notifier.errors > 0 and notifier.sent > 0



def _manager(sock, close: bool, out: list):
    """systemd's side of BARRIER=1: take the passed fd, close it (or keep it)."""
    data, ancillary, _, _ = sock.recvmsg(4096, socket.CMSG_SPACE(4))
    ((level, kind, payload),) = ancillary
    fd = int.from_bytes(payload[:4], sys.byteorder)
    out.append((data, level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS, fd))
    if close:
        os.close(fd)


def test_the_barrier_returns_once_the_manager_has_processed_the_earlier_messages(path_socket):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    notifier.status("exit: trajectory complete (code 0)")
    assert sock.recv(4096) == b"STATUS=exit: trajectory complete (code 0)"
    seen: list = []
    thread = threading.Thread(target=_manager, args=(sock, True, seen))
    thread.start()
    start = time.monotonic()
    assert notifier.barrier(timeout=5.0) is True
    assert time.monotonic() - start < 4.0
    thread.join(5)
    assert [(data, rights) for data, rights, _ in seen] == [(b"BARRIER=1", True)]


def test_a_barrier_nobody_confirms_times_out_instead_of_hanging(path_socket):
    path, sock = path_socket
    notifier = notifier_from_environment({"NOTIFY_SOCKET": path})
    seen: list = []
    thread = threading.Thread(target=_manager, args=(sock, False, seen))
    thread.start()
    start = time.monotonic()
    assert notifier.barrier(timeout=0.3) is False
    assert 0.25 < time.monotonic() - start < 3.0
    thread.join(5)
    os.close(seen[0][2])


def test_without_a_socket_the_barrier_is_immediate():
    assert notifier_from_environment({}).barrier() is True
