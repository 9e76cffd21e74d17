"""Opening a session with the drive: handshake, constants check, enable, disable.

These steps are not time-critical; they run as coroutines that wait for
frames on a queue (fed by the link) with timeouts.  The 1 kHz loop takes the
link over once the drive is enabled.
"""

from __future__ import annotations

import asyncio
import math
import random

from firmware_protocol import (
    ClearFault,
    Disable,
    DriveState,
    Enable,
    FaultFlag,
    HandshakeError,
    HelloAck,
    IncompatibleVersion,
    Sensor,
    check_hello_ack,
    describe_code,
    hello_ack_problems,
    make_hello,
)

from rasidctl.errors import ExitCode
from rasidctl.config import Config
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.link import SerialLink

HELLO_PERIOD = 0.1  # s (docs/protocol.md §8)


class FrameQueue:
    """Collects frames from the link for the coroutines of this module."""

    def __init__(self) -> None:
        self.queue: asyncio.Queue = asyncio.Queue()
        self.lost: str | None = None

    def on_frame(self, frames, t_rx: float) -> None:
        for frame in frames:
            self.queue.put_nowait(frame.message)

    def on_lost(self, reason: str) -> None:
        self.lost = reason
        self.queue.put_nowait(None)

    async def next(self, timeout: float):
        message = await asyncio.wait_for(self.queue.get(), timeout)
        if message is None:
            raise RuntimeStop("link lost", ExitCode.LINK_LOST, self.lost or "the device went away")
        return message


async def handshake(link: SerialLink, frames: FrameQueue, timeout: float) -> HelloAck:
    """Send HELLO every 100 ms until the drive answers; validate the answer."""
    hello = make_hello(session=random.getrandbits(32))
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        link.send(hello)
        next_hello = min(loop.time() + HELLO_PERIOD, deadline)
        while loop.time() < next_hello:
            try:
                message = await frames.next(max(next_hello - loop.time(), 0.0))
            except asyncio.TimeoutError:
                break
            if not isinstance(message, HelloAck):
                continue  # e.g. frames of an earlier session still streaming
            try:
                check_hello_ack(message, hello)
            except IncompatibleVersion as exc:
                raise RuntimeStop("incompatible drive", ExitCode.INCOMPATIBLE, str(exc)) from None
            except HandshakeError:
                continue  # stale answer to an earlier session
            return message
        if loop.time() >= deadline:
            raise RuntimeStop(
                "handshake timeout", ExitCode.HANDSHAKE_TIMEOUT,
                f"no HELLO_ACK from {link.path} within {timeout:g} s (is it a RASID drive, powered and connected?)",
            )


def check_constants(ack: HelloAck, config: Config) -> None:
    """Refuse a drive whose HELLO_ACK breaks a documented range
    (:func:`firmware_protocol.hello_ack_problems`, docs/protocol.md §11) or
    whose announced constants differ from the configuration (exit 12)."""
    invalid = hello_ack_problems(ack)
    problems = []

    def differ(name: str, announced: float, configured: float, unit: str, rel: float = 1e-6) -> None:
        if not math.isclose(announced, configured, rel_tol=rel, abs_tol=1e-12):
            problems.append(f"{name}: drive announces {announced:g} {unit}, configuration says {configured:g} {unit}")

    differ("tick rate", ack.tick_rate_hz, config.rates.control_hz, "Hz")
    differ("PD rate", ack.pd_rate_hz, config.rates.pd_hz, "Hz")
    differ("force limit", ack.force_limit_mn * 1e-3, config.actuator.force_limit, "N")
    differ("kp", ack.kp_n_per_m, config.pd.kp, "N/m", rel=1e-6)  # float32 on the wire
    differ("kd", ack.kd_ns_per_m, config.pd.kd, "N s/m", rel=1e-6)
    resolution = config.control.setpoint_resolution
    if resolution:
        differ("encoder resolution", ack.encoder_nm_per_count * 1e-9, resolution, "m")
    if ack.camera_rate_mhz:
        differ("camera rate", ack.camera_rate_mhz * 1e-3, config.estimator.camera_hz, "Hz", rel=1e-3)
        delay_ticks = ack.camera_delay_us * 1e-6 * ack.tick_rate_hz
        if delay_ticks >= config.estimator.window - 2:
            problems.append(f"camera_delay_us: the drive announces {ack.camera_delay_us} us "
                            f"({delay_ticks:g} ticks), beyond the estimator's history of "
                            f"{config.estimator.window} ticks (estimator.window)")
    if invalid:  # and what differs from the configuration too: every reason in one line
        problems = ["HELLO_ACK out of its documented range: " + "; ".join(invalid)] + problems
    if problems:
        raise RuntimeStop("incompatible drive", ExitCode.INCOMPATIBLE, "; ".join(problems))


async def first_sensor(frames: FrameQueue, timeout: float) -> Sensor:
    """The first SENSOR frame of the session (the drive streams them from the handshake on).

    Raises
    ------
    RuntimeStop
        ``enable failed`` (28) if none arrives within ``timeout``.
    """
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        remaining = deadline - loop.time()
        try:
            if remaining <= 0:
                raise asyncio.TimeoutError
            message = await frames.next(remaining)
        except asyncio.TimeoutError:
            raise RuntimeStop("enable failed", ExitCode.DRIVE_STATE,
                              f"no SENSOR frame within {timeout:g} s of the handshake") from None
        if isinstance(message, Sensor):
            return message


async def enable(link: SerialLink, frames: FrameQueue, ack: HelloAck, timeout: float, on_enabled,
                 clear_faults: bool = True) -> list[str]:
    """Clear any latched fault, ENABLE, and hand over at the first ENABLED frame.

    Returns the faults that were latched before the start and cleared
    (their FaultFlag names, e.g. ``["LIMIT"]``), so the caller reports them:
    a start clears a latched fault, and that must never pass without a trace.
    With ``clear_faults=False`` (the service: only ``clear_fault`` clears) a
    FAULT frame ends the start instead: ``RuntimeStop`` "drive fault" (21).

    ``on_enabled(frames, t_rx)`` is called *synchronously inside the reader
    callback* with the frames of the read that first reports ENABLED (from
    that frame on), so the control loop answers that very SENSOR frame: the
    drive's watchdog (a few ticks) never sees a gap at the hand-over.
    """
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    state: list = []
    cleared: list = []

    def on_frame(batch, t_rx: float) -> None:
        # One answer per SENSOR frame that is not yet ENABLED, none to other
        # frames: the answers then depend only on the drive's frames, not on
        # how the reads chunked them (a lockstep drive advances on each, so
        # an extra ENABLE for a lone STATUS read shifted every later
        # setpoint by a tick and made "deterministic" runs differ).
        if done.done():
            return
        for i, frame in enumerate(batch):
            message = frame.message
            if not isinstance(message, Sensor):
                continue
            state.append(message.state)
            if message.state == DriveState.ENABLED:
                done.set_result(None)
                on_enabled(batch[i:], t_rx)
                return
            if message.state == DriveState.FAULT:
                flags = describe_code(FaultFlag, message.fault_flags)
                if not clear_faults:
                    done.set_exception(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT,
                                                   f"the drive has a fault latched ({flags}) at the start; "
                                                   "it is cleared only by clear_fault"))
                    return
                if flags not in cleared:
                    cleared.append(flags)
                link.send(ClearFault(session=ack.session))
            else:  # DISABLED or STOPPING: the ENABLE is not through yet (re-send)
                link.send(Enable(session=ack.session))

    link.route(on_frame)
    link.send(Enable(session=ack.session))  # a drive with a latched fault rejects it; the loop clears it
    try:
        await asyncio.wait_for(asyncio.shield(done), timeout)
    except asyncio.TimeoutError:
        name = "no SENSOR frame" if not state else f"still {describe_code(DriveState, state[-1])}"
        raise RuntimeStop(
            "enable failed", ExitCode.DRIVE_STATE, f"drive not ENABLED within {timeout:g} s ({name})"
        ) from None
    if frames.lost:
        raise RuntimeStop("link lost", ExitCode.LINK_LOST, frames.lost)
    return cleared


async def disable_drive(link: SerialLink, timeout: float = 1.0) -> bool:
    """The one disable sequence: take the link back from whoever reads it (the
    control loop), DISABLE and wait (best effort) for DISABLED or FAULT;
    ``True`` if seen. Nothing is sent over a closed link."""
    if not link.is_open:
        return False
    loop = asyncio.get_running_loop()
    link.detach()
    frames = FrameQueue()
    link.attach(loop, frames.on_frame, frames.on_lost)
    return await disable(link, frames, timeout)


async def disable(link: SerialLink, frames: FrameQueue, timeout: float = 1.0) -> bool:
    """DISABLE and wait (best effort) for DISABLED or FAULT; ``True`` if seen."""
    link.send(Disable())
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while loop.time() < deadline:
        try:
            message = await frames.next(max(deadline - loop.time(), 0.0))
        except (asyncio.TimeoutError, RuntimeStop):
            return False
        if isinstance(message, Sensor):
            if message.state in (DriveState.DISABLED, DriveState.FAULT):
                return True
            # DISABLE is idempotent; answering each frame also keeps a
            # lockstep drive ticking through its controlled stop
            link.send(Disable())
    return False
