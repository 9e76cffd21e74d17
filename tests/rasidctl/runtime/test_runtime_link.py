"""SerialLink on a real pty: one write per tick, whole frames, post-mortem."""

from __future__ import annotations

import os
import pty
import tty

import pytest
from firmware_protocol import Direction, FrameDecoder, Setpoint

from rasidctl.runtime import link as link_module
from rasidctl.runtime.link import SerialLink

CLOSED_LOOP = (1000, 12345, -2500, 1006)
BRIDGE = (1000, 12400, 0, 1015)


@pytest.fixture
def pty_link():
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    link = SerialLink(os.ttyname(slave))
    link.open()
    os.set_blocking(master, False)
    yield link, master
    link.close()
    os.close(master)
    os.close(slave)


def drive_reads(master) -> list:
    decoder = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
    data = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except BlockingIOError:
            break
        if not chunk:
            break
        data += chunk
    return [f.message for f in decoder.feed(data)]


def test_the_ticks_setpoints_arrive_whole_and_in_order(pty_link):
    link, master = pty_link
    assert link.send_values(Setpoint, CLOSED_LOOP, BRIDGE) == 2
    received = drive_reads(master)
    assert [m.wire_values() for m in received] == [CLOSED_LOOP, BRIDGE]
    assert link.frames_out == 2 and link.tx_dropped == 0


def test_the_post_mortem_decodes_frames_sent_as_values(pty_link):
    link, _ = pty_link
    link.send_values(Setpoint, CLOSED_LOOP)
    (line,) = link.post_mortem()
    assert "tx SETPOINT(" in line and "position_counts=12345" in line and "apply_tick=1006" in line


def test_a_partial_write_counts_only_the_whole_frames(pty_link, monkeypatch):
    """A kernel may accept part of a write; the frame cut short is lost."""
    link, _ = pty_link
    real_write = os.write
    monkeypatch.setattr(link_module.os, "write", lambda fd, data: real_write(fd, data[:30]))  # 1.25 frames
    assert link.send_values(Setpoint, CLOSED_LOOP, BRIDGE) == 1
    assert link.frames_out == 1 and link.tx_dropped == 1
    assert len(link.post_mortem()) == 1


def test_a_full_output_buffer_drops_the_ticks_frames_without_blocking(pty_link):
    link, master = pty_link
    sent = 0
    for _ in range(100_000):  # nobody reads the master: the pty fills up
        if link.send_values(Setpoint, CLOSED_LOOP, BRIDGE) < 2:
            break
        sent += 1
    else:
        pytest.fail("the pty never filled")
    assert link.tx_dropped >= 1 and link.is_open  # dropped, counted, link still usable
    assert link.frames_out == 2 * sent + (2 - link.tx_dropped)
