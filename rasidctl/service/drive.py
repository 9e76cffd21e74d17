"""The service's drive: connected, handshaken and watched between jobs.

:class:`DriveConnection` opens the drive (or starts the built-in emulator
once and opens its pty), handshakes and checks the drive's constants, and
then keeps the link with the drive *disabled*: between jobs it reads every
frame only to know the drive's state (its last SENSOR frame's state and
fault flags, its FAULT frames), and sends nothing. A job borrows the link
(:class:`rasidctl.runtime.daemon.Daemon` with ``connection=``) and gives it
back with the drive disabled; the connection then reads again.

When the link is lost (the device unplugged, the emulator gone) the
connection says so; the service calls :meth:`DriveConnection.connect`
again until the drive is back. Connecting never enables anything.
"""

from __future__ import annotations

import asyncio
import time

from firmware_protocol import DriveState, Fault, FaultFlag, Sensor, describe_code

from rasidctl.config import Config
from rasidctl.runtime.connection import Emulated
from rasidctl.runtime.emulator import EmbeddedEmulator
from rasidctl.runtime.link import SerialLink
from rasidctl.runtime.session import FrameQueue, check_constants, handshake


class DriveConnection:
    """One drive, reconnected when it comes back.

    Parameters
    ----------
    device : str or None
        The drive's tty; ``None``: the built-in emulator, started once as ``emulator`` says.
    emulator : Emulated, optional
        The built-in emulator's settings (default: :class:`Emulated`'s, the ideal drive in real time).
    """

    def __init__(self, device: str | None, emulator: Emulated | None = None) -> None:
        self.configured_device = device
        self.emulated = emulator if emulator is not None else Emulated()
        self.emulator: EmbeddedEmulator | None = None
        self.device: str | None = device
        self.link: SerialLink | None = None
        self.ack = None
        self.lost: str | None = "not connected yet"
        #: the drive's last SENSOR state and fault flags, and when it came (monotonic s)
        self.state: int | None = None
        self.fault_flags = 0
        self.last_frame = 0.0
        self.faults: list[str] = []  # FAULT frames seen while idle (bounded)
        self.connects = 0

    @property
    def lockstep(self) -> bool:
        """The embedded emulator on its lockstep clock (it ticks on the host's answers)."""
        return self.configured_device is None and self.emulated.clock == "lockstep"

    @property
    def connected(self) -> bool:
        return self.link is not None and self.link.is_open and self.lost is None and self.ack is not None

    def emulator_gains_differ(self, gains: tuple) -> bool:
        """The built-in emulator was set up with other PD gains than ``gains`` ``(kp, kd)``
        (a user sets the drive up for the law that runs: the emulator is started again)."""
        return self.configured_device is None and self.emulator is not None and self.emulator.drive_gains != gains

    async def connect(self, config: Config, handshake_timeout: float) -> None:
        """Open, handshake, check constants, watch. Raises ``RuntimeStop`` / ``RasidctlError``.

        The built-in emulator is (re)started with ``config``'s PD gains if it is
        not running or runs with others."""
        loop = asyncio.get_running_loop()
        self.close_link()
        if self.configured_device is None:
            if self.emulator_gains_differ((config.pd.kp, config.pd.kd)):
                self.emulator.stop()
                self.emulator.cleanup()
                self.emulator = None
            if self.emulator is None or not self.emulator.running():
                if self.emulator is not None:
                    self.emulator.stop()
                    self.emulator.cleanup()
                self.emulator = self.emulated.emulator((config.pd.kp, config.pd.kd), truth=False)
                self.device = await loop.run_in_executor(None, self.emulator.start)
        link = SerialLink(self.device)
        link.open()
        self.link = link
        frames = FrameQueue()
        link.attach(loop, frames.on_frame, frames.on_lost)
        try:
            self.ack = await handshake(link, frames, handshake_timeout)
            check_constants(self.ack, config)
        except BaseException:
            self.close_link()
            raise
        self.lost = None
        self.state = None  # known from the first SENSOR frame on
        self.connects += 1
        self.watch()

    def watch(self) -> None:
        """Between jobs: read frames only to know the drive's state."""
        self.link.route(self._on_frames, self._on_lost)

    def _on_frames(self, frames, t_rx: float) -> None:
        for frame in frames:
            message = frame.message
            if type(message) is Sensor:
                self.state = message.state
                self.fault_flags = message.fault_flags
                self.last_frame = time.monotonic()
            elif type(message) is Fault:
                text = describe_code(FaultFlag, message.fault_flags)
                if len(self.faults) >= 32:
                    del self.faults[:16]
                self.faults.append(text)

    def _on_lost(self, reason: str) -> None:
        self.lost = reason

    def describe(self) -> dict:
        """The drive for ``status``."""
        ack = self.ack
        return {
            "connected": self.connected,
            "device": self.device,
            "emulator": self.configured_device is None,
            "lost": self.lost,
            "name": ack.device_name if ack is not None else None,
            "serial": ack.device_serial if ack is not None else None,
            "protocol": f"{ack.version_major}.{ack.version_minor}" if ack is not None else None,
            "state": describe_code(DriveState, self.state) if self.state is not None else None,
            "fault_flags": describe_code(FaultFlag, self.fault_flags) if self.fault_flags else None,
            "faults_seen": list(self.faults[-8:]),
            "connects": self.connects,
            "link": self.link.stats() if self.link is not None else None,
        }

    def close_link(self) -> None:
        if self.link is not None:
            self.link.close()
        self.link = None
        self.ack = None
        self.state = None

    def close(self) -> None:
        """The link closed and the emulator (if any) stopped."""
        self.close_link()
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator.cleanup()
            self.emulator = None
