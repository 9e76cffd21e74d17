"""What a job runs on: a drive's tty, the built-in emulator, or a drive someone else holds open.

:func:`rasidctl.runtime.job.execute` takes one of these:

* :class:`Device` — a tty the run opens, handshakes and closes (``rasidctl run --device``);
* :class:`Emulated` — the built-in ``rasid-sim`` started on a pty for the run, its settings
  checked by its own parsers, the run scored on its ground truth (no ``--device``);
* a :class:`DriveLink` — a drive connected and handshaken already, which the run borrows and
  gives back disabled (the motion service's :class:`rasidctl.service.drive.DriveConnection`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from firmware_protocol import HelloAck

from rasidctl.runtime.link import SerialLink


@dataclass(frozen=True)
class Device:
    """A drive's tty (``/dev/rasid``, a udev symlink, a pty)."""

    path: str


@dataclass(frozen=True)
class Emulated:
    """The built-in emulator (``rasid-sim``) as the drive, and how it is set up.

    Attributes
    ----------
    clock : str
        ``realtime`` or ``lockstep`` (``rasid-sim --clock``).
    true_params : tuple of (str, float)
        The true plant's parameters that differ from the nominal (``--true``).
    faults : tuple of str
        Fault specs (``--sim-fault``).
    profile : str
        The drive profile (``--sim-profile``: ``ideal``, ``realistic``, …).
    seed : int or None
        The emulator's master seed (``--sim-seed``; ``None``: its own).
    """

    clock: str = "realtime"
    true_params: tuple = field(default_factory=tuple)
    faults: tuple = field(default_factory=tuple)
    profile: str = "ideal"
    seed: int | None = None

    def emulator(self, drive_gains: tuple[float, float], truth: bool = True):
        """A :class:`rasidctl.runtime.emulator.EmbeddedEmulator` set up so (not started yet),
        its drive's PD gains ``drive_gains`` ``(kp, kd)``; ``truth``: it writes its ground truth."""
        from rasidctl.runtime.emulator import EmbeddedEmulator

        return EmbeddedEmulator(self.clock, self.true_params, self.faults, profile=self.profile,
                                drive_gains=drive_gains, truth=truth, seed=self.seed)


class DriveLink(Protocol):
    """A drive connected and handshaken by someone else (the service): a run borrows it."""

    device: str | None
    link: SerialLink | None
    ack: HelloAck | None

    @property
    def lockstep(self) -> bool:
        """The drive is an emulator on its lockstep clock (it ticks on the host's answers)."""


Connection = Device | Emulated | DriveLink
