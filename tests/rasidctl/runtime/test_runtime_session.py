"""The enable hand-over in-process: what the host answers to which frames."""

from __future__ import annotations

import asyncio

from firmware_protocol import ClearFault, DriveState, Enable, Frame, Sensor, SensorFlag, Status

from rasidctl.runtime.session import FrameQueue, enable
from drive_doubles import ACK


class RecordingLink:
    def __init__(self):
        self.sent = []
        self.on_frame = None

    def send(self, message):
        self.sent.append(message)
        return True

    def route(self, on_frame, on_lost=None):  # as SerialLink.route
        self.on_frame = on_frame


def sensor(tick, state):
    return Sensor(tick=tick, encoder_counts=0, accel_raw=0, state=state, flags=SensorFlag(0), fault_flags=0,
                  sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0)


def status(tick):
    return Status(tick=tick, rx_frames=0, rx_bytes_invalid=0, rx_crc_errors=0, rx_unknown_types=0, rx_seq_gaps=0,
                  late_setpoints=0, missed_setpoints=0, watchdog_trips=0, rejected_commands=0, faults_total=0)


def enable_with_reads(reads):
    """Run ``enable`` and deliver ``reads`` (lists of messages), one read each."""
    link = RecordingLink()
    handed_over = []

    async def scenario():
        task = asyncio.ensure_future(enable(link, FrameQueue(), ACK, 1.0, lambda batch, t: handed_over.append(batch)))
        await asyncio.sleep(0)
        for read in reads:
            link.on_frame([Frame(seq=i, message=m) for i, m in enumerate(read)], 0.0)
            await asyncio.sleep(0)
        await task

    asyncio.run(scenario())
    return link.sent, handed_over


def test_enable_answers_each_sensor_frame_not_each_read():
    """A lockstep drive advances on every host command, so the answers must
    not depend on how reads chunk the frames (a lone STATUS read got an
    extra ENABLE before)."""
    D, E = DriveState.DISABLED, DriveState.ENABLED
    one_read = [[status(1), sensor(1, D), sensor(2, D), status(2), sensor(3, E)]]
    many_reads = [[status(1)], [sensor(1, D)], [sensor(2, D)], [status(2)], [sensor(3, E)]]
    sent_one, handed_one = enable_with_reads(one_read)
    sent_many, handed_many = enable_with_reads(many_reads)
    assert sent_one == sent_many
    assert [type(m) for m in sent_one] == [Enable, Enable, Enable]  # the first, then one per DISABLED SENSOR
    assert handed_one[0][0].message.tick == handed_many[0][0].message.tick == 3


def test_a_latched_fault_is_cleared_before_enable_is_repeated():
    F, D, E = DriveState.FAULT, DriveState.DISABLED, DriveState.ENABLED
    sent, handed = enable_with_reads([[sensor(1, F)], [sensor(2, D)], [sensor(3, E)]])
    assert [type(m) for m in sent] == [Enable, ClearFault, Enable]
    assert handed and handed[0][0].message.tick == 3


def test_a_hello_ack_out_of_its_documented_range_is_refused_with_12_naming_the_field(default_config):
    import dataclasses

    import pytest

    from rasidctl.errors import ExitCode
    from rasidctl.runtime.errors import RuntimeStop
    from rasidctl.runtime.session import check_constants

    check_constants(ACK, default_config)  # the good one passes
    for change, field in (({"watchdog_ticks": 0}, "watchdog_ticks"), ({"accel_range_mg": 0}, "accel_range_mg"),
                          ({"travel_min_counts": 10 ** 6}, "travel"),
                          ({"camera_delay_us": 900_000}, "camera_delay_us")):
        with pytest.raises(RuntimeStop) as info:
            check_constants(dataclasses.replace(ACK, **change), default_config)
        assert info.value.code == ExitCode.INCOMPATIBLE and field in info.value.detail


def test_an_unknown_state_during_enable_times_out_28_naming_it_not_a_crash():
    import pytest

    from rasidctl.errors import ExitCode
    from rasidctl.runtime.errors import RuntimeStop
    from rasidctl.runtime.session import FrameQueue, enable

    link = RecordingLink()

    async def scenario():
        task = asyncio.ensure_future(enable(link, FrameQueue(), ACK, 0.2, lambda batch, t: None))
        await asyncio.sleep(0)
        link.on_frame([Frame(seq=0, message=sensor(1, 9))], 0.0)
        return await task

    with pytest.raises(RuntimeStop) as info:
        asyncio.run(scenario())
    assert info.value.code == ExitCode.DRIVE_STATE and "still DriveState(9)" in info.value.detail
