"""The serial link to the drive: pyserial for the port, asyncio for the reads.

The port is opened with pyserial (exclusive, raw, non-blocking); its file
descriptor is watched by the event loop (``loop.add_reader``), so a read
happens exactly when bytes arrive and the arrival of a SENSOR frame *is* the
tick — no timer paces the loop.  Each read is fed to the protocol's
:class:`~firmware_protocol.FrameDecoder` (which never raises) and every
decoded frame is handed to ``on_frame`` with its receive time.  Writes go
straight to the descriptor; a write that would block is counted and dropped
(a setpoint that cannot leave now is useless next tick).

The link keeps the statistics the once-a-second log line reports and a
post-mortem ring of the last frames in each direction, dumped decoded on a
fault.
"""

from __future__ import annotations

import errno
import fcntl
import os
import termios
import time
from collections import deque
from typing import Callable

import serial

from firmware_protocol import Direction, FrameDecoder, FrameEncoder

from rasidctl.runtime.device_holders import other_holders
from rasidctl.runtime.errors import device_error

#: Frames (received) and writes (sent: a tick's setpoints are one) kept for the post-mortem dump.
RING_FRAMES = 64


class SerialLink:
    """One open connection to a drive.

    Parameters
    ----------
    path : str
        The tty (``/dev/rasid``, ``/dev/ttyACM0``, a pty slave …).
    baudrate : int
        Ignored by USB-CDC devices and ptys; kept for real UARTs.
    """

    def __init__(self, path: str, baudrate: int = 3_000_000) -> None:
        self.path = path
        self.baudrate = baudrate
        self.decoder = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
        self.encoder = FrameEncoder()
        self.on_frame: Callable | None = None
        self.on_lost: Callable[[str], None] | None = None
        self.rx_ring: deque = deque(maxlen=RING_FRAMES)
        self.tx_ring: deque = deque(maxlen=RING_FRAMES)
        self.bytes_in = 0
        self.frames_out = 0
        self.tx_dropped = 0
        self.lost_reason: str | None = None
        self._serial: serial.Serial | None = None
        self._fd: int | None = None
        self._loop = None

    # ------------------------------------------------------------ open/close

    def open(self) -> None:
        """Open the port; raise :class:`RuntimeStop` (device) naming the cause."""
        if not os.path.exists(self.path):
            raise device_error(f"{self.path}: no such device")
        try:
            import stat

            mode = os.stat(self.path).st_mode
            if not stat.S_ISCHR(mode):
                raise device_error(f"{self.path}: not a character device (a tty is expected)")
            self._serial = serial.Serial(
                self.path, baudrate=self.baudrate, timeout=0, write_timeout=0, exclusive=True
            )
        except PermissionError:
            raise device_error(f"{self.path}: permission denied (is the user in group dialout?)") from None
        except serial.SerialException as exc:
            text = str(exc)
            if "exclusively lock" in text or "Resource temporarily unavailable" in text or "Device or resource busy" in text:
                holders = other_holders(path=self.path)
                who = f": held by {', '.join(holders)}" if holders else " (another process has it open)"
                raise device_error(f"{self.path}: busy{who}") from None
            if "Inappropriate ioctl" in text or "Errno 25" in text:
                raise device_error(f"{self.path}: not a tty") from None
            raise device_error(f"{self.path}: cannot open: {text}") from None
        except OSError as exc:
            raise device_error(f"{self.path}: cannot open: {exc.strerror or exc}") from None
        self._fd = self._serial.fileno()
        os.set_blocking(self._fd, False)
        # the lock above is advisory (only lockers see it): TIOCEXCL makes the
        # kernel refuse every later open of the tty (EBUSY, but for
        # CAP_SYS_ADMIN); a process that had it open before us is found here
        try:
            fcntl.ioctl(self._fd, termios.TIOCEXCL)
        except OSError:
            pass  # not a real tty driver (some USB bridges): the lock and the check below remain
        holders = other_holders(fd=self._fd)
        if holders:
            self.close()
            raise device_error(f"{self.path}: busy: also open by {', '.join(holders)}; "
                               "nothing was sent (close it, or stop ModemManager from probing the port)")

    def attach(self, loop, on_frame: Callable, on_lost: Callable[[str], None]) -> None:
        """Start delivering frames from the event loop ``loop``."""
        self.on_frame, self.on_lost, self._loop = on_frame, on_lost, loop
        loop.add_reader(self._fd, self._readable)

    def route(self, on_frame: Callable, on_lost: Callable[[str], None] | None = None) -> None:
        """Deliver the following reads to ``on_frame`` (and a loss to ``on_lost``, if
        given), the reader staying attached: the hand-over from the session to the
        control loop inside one reader callback, without a gap."""
        self.on_frame = on_frame
        if on_lost is not None:
            self.on_lost = on_lost

    def detach(self) -> None:
        if self._loop is not None and self._fd is not None:
            try:
                self._loop.remove_reader(self._fd)
            except (ValueError, OSError):
                pass
        self._loop = None

    def close(self) -> None:
        self.detach()
        if self._serial is not None:
            try:
                self._serial.close()
            except (OSError, serial.SerialException):
                pass
        self._serial = None
        self._fd = None

    def intruders(self) -> list[str]:
        """Other processes that have our device open now (a stolen device)."""
        return other_holders(fd=self._fd) if self._fd is not None else other_holders(path=self.path)

    @property
    def is_open(self) -> bool:
        return self._fd is not None and self.lost_reason is None

    # ------------------------------------------------------------------ I/O

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(f"read failed: {exc.strerror or exc}")
            return
        if not data:
            self._lost("the device closed the connection")
            return
        now = time.monotonic()
        self.bytes_in += len(data)
        frames = self.decoder.feed(data)
        if frames:
            ring = self.rx_ring
            for frame in frames:
                ring.append((now, frame))
            self.on_frame(frames, now)

    def _lost(self, reason: str) -> None:
        if self.lost_reason is None:
            self.lost_reason = reason
            self.detach()
            if self.on_lost is not None:
                self.on_lost(reason)

    def send(self, message) -> bool:
        """Encode and write ``message``; ``False`` if it could not be sent now."""
        if self._fd is None or self.lost_reason is not None:
            return False
        if not self._write(self.encoder.encode(message), 1):
            return False
        self.tx_ring.append((time.monotonic(), message))
        return True

    def send_values(self, cls, *values) -> int:
        """Frame one or more messages of class ``cls``, given as wire-value
        tuples, and write them in *one* ``write`` (the 1 kHz path: no message
        objects, one system call for the tick's setpoints).

        Returns
        -------
        int
            How many of the frames, from the first, left whole (0 if the
            write failed; the rest are counted in ``tx_dropped``).  A frame
            cut short by a partial write is lost: the drive's decoder drops
            its bytes and resynchronises on the next frame.
        """
        if self._fd is None or self.lost_reason is not None:
            return 0
        encode = self.encoder.encode_values
        if len(values) == 1:  # the tick's one setpoint (with the drive's plan)
            whole = self._write(encode(cls, values[0]), 1)
        else:
            whole = self._write(b"".join([encode(cls, v) for v in values]), len(values))
        if whole:
            self.tx_ring.append((time.monotonic(), (cls, values[:whole])))  # decoded only for the post-mortem
        return whole

    def _write(self, data: bytes, frames: int) -> int:
        """Write ``frames`` equal-sized frames in one call; how many left whole.

        A write that would block drops them (a setpoint that cannot leave now
        is useless next tick); a vanished device ends the link. Either way
        the frames not written whole are counted in ``tx_dropped``.
        """
        try:
            written = os.write(self._fd, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.ENXIO, errno.EBADF, errno.EPIPE):
                self._lost(f"write failed: {exc.strerror or exc}")
            written = 0
        whole = frames if written == len(data) else written // (len(data) // frames)
        self.tx_dropped += frames - whole
        self.frames_out += whole
        return whole

    # --------------------------------------------------------- diagnostics

    def stats(self) -> dict:
        d = self.decoder.stats().as_dict()
        d.update(bytes_in=self.bytes_in, frames_out=self.frames_out, tx_dropped=self.tx_dropped)
        return d

    def post_mortem(self) -> list[str]:
        """The last frames each way, decoded, oldest first."""
        lines = []
        for t, frame in self.rx_ring:
            lines.append(f"{t:.6f} rx seq={frame.seq} {frame.message.describe()}")
        for t, message in self.tx_ring:
            if isinstance(message, tuple):  # (cls, the wire values of one write) from send_values
                cls, written = message
                lines += [f"{t:.6f} tx {cls.from_wire_values(v).describe()}" for v in written]
            else:
                lines.append(f"{t:.6f} tx {message.describe()}")
        return sorted(lines)
