"""Every message of the protocol: the one source of truth for payload layouts.

Each message is a frozen, slotted dataclass whose fields are declared with
:func:`~firmware_protocol.layout.wire` (struct code, unit, meaning) and whose
class is registered under its type id with :func:`register`. The registration
derives the struct, the size, the field table and the byte diagram (appended
to the class docstring); docs/protocol.md shows the same generated tables and
a test keeps them identical.

Type ids are codewords of the extended Hamming (8,4) code, so any two ids
differ in at least 4 of their 8 bits: no error of up to 3 bits in the TYPE
byte can turn one known message into another. Bit 7 is the direction
(0 host -> drive, 1 drive -> host). Spare codewords for future messages:
0x78 (host -> drive), 0xD2, 0xE1 (drive -> host).

Decoded integer codes stay plain ``int`` (see :mod:`firmware_protocol.codes`);
text fields are ``str`` (ASCII, at most the field size, no NUL); float fields
are IEEE binary32 on the wire, so only float32-representable values round-trip
exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .errors import EncodeError
from .layout import wire
from .message_base import REGISTRY, Message, message_class, register

__all__ = [
    "Message", "register", "REGISTRY", "message_class",
    "Hello", "Enable", "Disable", "ClearFault", "Setpoint", "Estop", "Plan",
    "HelloAck", "Sensor", "Camera", "Fault", "Status",
    "FAULT_DETAIL_SIZE", "DEVICE_NAME_SIZE", "PLAN_ENTRIES", "PLAN_BLOCK",
]

FAULT_DETAIL_SIZE = 32
DEVICE_NAME_SIZE = 8
#: Plan entries one PLAN frame carries at most (``base_counts`` + 27 deltas).
PLAN_ENTRIES = 28
#: HELLO_ACK.plan_blocks counts blocks of this many ticks.
PLAN_BLOCK = 16
_NO_DELTAS = (0,) * (PLAN_ENTRIES - 1)

# --------------------------------------------------------------------------
# host -> drive
# --------------------------------------------------------------------------

@register
@dataclass(frozen=True, slots=True)
class Hello(Message):
    """HELLO: open a session and announce the host's protocol version.

    Sent by the host until a HELLO_ACK with the same ``session`` arrives. Its
    type id and layout are frozen for all protocol versions, so any two
    versions can at least tell each other apart (docs/protocol.md §8).
    """

    TYPE_ID: ClassVar[int] = 0x1E
    NAME: ClassVar[str] = "HELLO"
    version_major: int = wire("B", "-", "host protocol major version")
    version_minor: int = wire("B", "-", "host protocol minor version")
    session: int = wire("xxI", "-", "host-chosen session id, echoed in HELLO_ACK")


@register
@dataclass(frozen=True, slots=True)
class Enable(Message):
    """ENABLE: close the drive's PD loop. Honoured only with the current session
    id, after a successful handshake and with no fault latched."""

    TYPE_ID: ClassVar[int] = 0x2D
    NAME: ClassVar[str] = "ENABLE"
    session: int = wire("I", "-", "session id of the current HELLO_ACK")


@register
@dataclass(frozen=True, slots=True)
class Disable(Message):
    """DISABLE: controlled stop, then power stage off. Always honoured."""

    TYPE_ID: ClassVar[int] = 0x33
    NAME: ClassVar[str] = "DISABLE"


@register
@dataclass(frozen=True, slots=True)
class ClearFault(Message):
    """CLEAR_FAULT: leave FAULT for DISABLED if no fault cause persists.
    Honoured only with the current session id."""

    TYPE_ID: ClassVar[int] = 0x4B
    NAME: ClassVar[str] = "CLEAR_FAULT"
    session: int = wire("I", "-", "session id of the current HELLO_ACK")


@register
@dataclass(frozen=True, slots=True)
class Setpoint(Message):
    """SETPOINT: next base-position setpoint for the drive's PD loop.

    ``for_tick`` is the tick of the SENSOR frame the setpoint was computed from;
    the drive echoes it in SENSOR.sp_for_tick once applied, which gives the
    host the true closed-loop delay. ``apply_tick`` schedules the setpoint:
    it becomes the PD target exactly for the interval starting at that tick
    (the drive buffers it until then), so USB jitter does not change *when*
    a setpoint acts; 0 means "from the next tick" (unscheduled).
    ``force_ff_mn`` is the force the host's law asked for (before Eq. 13);
    the drive does not apply it in protocol 1.x, it is for logs and
    diagnostics only.
    """

    TYPE_ID: ClassVar[int] = 0x55
    NAME: ClassVar[str] = "SETPOINT"
    for_tick: int = wire("I", "tick", "tick of the SENSOR frame this was computed from")
    position_counts: int = wire("i", "count", "base position setpoint, encoder counts",
                                valid="travel_min_counts … travel_max_counts of HELLO_ACK")
    force_ff_mn: int = wire("i", "mN", "host's commanded force (diagnostic, not applied)",
                            default=0)
    apply_tick: int = wire("I", "tick", "tick whose interval this target is for; 0 = the next tick",
                           default=0)


@register
@dataclass(frozen=True, slots=True)
class Estop(Message):
    """ESTOP: fastest controlled stop, power off, latch an ESTOP fault.
    Always honoured, in every state, with or without a session."""

    TYPE_ID: ClassVar[int] = 0x66
    NAME: ClassVar[str] = "ESTOP"


@register
@dataclass(frozen=True, slots=True)
class Plan(Message):
    """PLAN (1.1): open-loop PD targets for future ticks, several per frame.

    Entry ``j`` (0 ≤ j < ``count``) is the PD target for the interval of
    tick ``first_tick + j``: ``base_counts`` for j = 0, ``base_counts +
    deltas[j − 1]`` after (unused deltas are sent as 0). The drive follows
    a tick's plan entry when no SETPOINT is scheduled for it (SENSOR flag
    ON_PLAN): while the host is silent, the drive moves along the plan. A
    SETPOINT for a tick always replaces its plan entry; a plan entry never
    replaces a SETPOINT. ``flags`` are PlanFlag bits: REPLACE drops every
    target at and after ``first_tick`` first (``count`` 0: truncate).
    Sent only in a session that negotiated 1.1 or later with a drive whose
    HELLO_ACK announced a plan (``plan_blocks`` > 0); docs/protocol.md §9.
    """

    TYPE_ID: ClassVar[int] = 0x78
    NAME: ClassVar[str] = "PLAN"
    first_tick: int = wire("I", "tick", "tick whose interval entry 0 is for")
    base_counts: int = wire("i", "count", "entry 0: base position target, encoder counts",
                            valid="travel_min_counts … travel_max_counts of HELLO_ACK")
    count: int = wire("B", "-", "entries in this frame", valid=(0, PLAN_ENTRIES))
    flags: int = wire("B", "-", "PlanFlag bits")
    deltas: tuple = wire(f"{PLAN_ENTRIES - 1}h", "count",
                         "entry j ≥ 1 is base_counts + deltas[j − 1]",
                         valid="each entry within the travel")

    def targets(self) -> list[int]:
        """The frame's ``count`` targets [counts], entry 0 first (``count`` clamped to 28)."""
        base = self.base_counts
        n = min(self.count, PLAN_ENTRIES)
        return [base] + [base + d for d in self.deltas[:n - 1]] if n else []

    @staticmethod
    def values_of(first_tick: int, targets, flags: int = 0) -> tuple:
        """PLAN's wire values (``first_tick, base_counts, count, flags``, 27 deltas, flat as
        ``FrameEncoder.encode_values`` takes them) for ``targets`` [counts]: at most 28,
        each within ±32 767 counts of the first (else the encoder names the delta)."""
        n = len(targets)
        if n > PLAN_ENTRIES:
            raise EncodeError(f"PLAN: at most {PLAN_ENTRIES} entries, got {n}")
        base = targets[0] if n else 0
        return (first_tick, base, n, flags, *[t - base for t in targets[1:]], *_NO_DELTAS[:PLAN_ENTRIES - max(n, 1)])

    @classmethod
    def of_targets(cls, first_tick: int, targets, flags: int = 0) -> "Plan":
        """The PLAN for ``targets`` [counts] from ``first_tick`` (:meth:`values_of`)."""
        return cls.from_wire_values(cls.values_of(first_tick, list(targets), flags))


# --------------------------------------------------------------------------
# drive -> host
# --------------------------------------------------------------------------

@register
@dataclass(frozen=True, slots=True)
class HelloAck(Message):
    """HELLO_ACK: the drive's answer to HELLO -- its version and constants.

    Type id, size and the 1.0 fields are frozen for all protocol versions
    (1.1 gave the reserved byte 3 a meaning a 1.0 host ignores: ``plan_blocks``). ``accepted`` is 1
    when the drive accepts the host's version (same major) and has opened the
    session, 0 otherwise. Conversions to SI on the host::

        x_base [m]   = counts * encoder_nm_per_count * 1e-9
        a_tip [m/s2] = accel_raw * accel_ng_per_lsb * 1e-9 * 9.80665
        F [N]        = mN * 1e-3
        x_tip [m]    = tip_um * 1e-6
    """

    TYPE_ID: ClassVar[int] = 0x87
    NAME: ClassVar[str] = "HELLO_ACK"
    version_major: int = wire("B", "-", "drive protocol major version")
    version_minor: int = wire("B", "-", "drive protocol minor version")
    accepted: int = wire("B", "-", "1 = host version accepted, session open; 0 = refused",
                         valid=(0, 1))
    plan_blocks: int = wire("B", "16 ticks", "(1.1) plan depth: targets the drive holds ahead, "
                            "in blocks of 16 ticks; 0 = no plan (1.0: reserved, 0)",
                            default=0, kw_only=True)
    session: int = wire("I", "-", "echo of HELLO.session")
    device_serial: int = wire("I", "-", "drive serial number")
    device_name: str = wire(f"{DEVICE_NAME_SIZE}s", "-",
                            "drive model name, ASCII, NUL-padded")
    tick_rate_hz: int = wire("H", "Hz", "sensor tick rate (SENSOR frames per second)",
                             valid=(100, 20000))
    pd_rate_hz: int = wire("H", "Hz", "internal PD loop rate",
                           valid="a whole multiple of tick_rate_hz, at most 65535")
    encoder_nm_per_count: int = wire("I", "nm/count", "encoder resolution", valid=(1, 100000))
    accel_ng_per_lsb: int = wire("I", "ng/LSB", "accelerometer scale, 1 g = 9.80665 m/s2",
                                 valid="full scale accel_range_mg·10⁶ / accel_ng_per_lsb "
                                       "between 2⁷ and 2³¹ LSB")
    accel_range_mg: int = wire("H", "mg", "accelerometer full scale (+/-)", valid=(500, 65535))
    watchdog_ticks: int = wire("H", "tick", "ticks without a new setpoint before WATCHDOG",
                               valid=(1, 1000))
    force_limit_mn: int = wire("I", "mN", "force clamp of the current amplifier (+/-)",
                               valid=(1, 10000000))
    kp_n_per_m: float = wire("f", "N/m", "PD proportional gain", valid=(1e-3, 1e10))
    kd_ns_per_m: float = wire("f", "N*s/m", "PD derivative gain (continuous time)",
                              valid=(0, 1e8))
    travel_min_counts: int = wire("i", "count", "lower travel limit",
                                  valid="< travel_max_counts")
    travel_max_counts: int = wire("i", "count", "upper travel limit",
                                  valid="> travel_min_counts")
    camera_rate_mhz: int = wire("I", "mHz", "camera frame rate (0 = no camera)",
                                valid="0, or 1000 … 1000000")
    camera_delay_us: int = wire("I", "us", "nominal capture-to-CAMERA-frame delay",
                                valid=(0, 1000000))


@register
@dataclass(frozen=True, slots=True)
class Sensor(Message):
    """SENSOR: one per device tick -- the tick *is* the host's clock.

    Encoder and accelerometer are sampled together at ``tick``. ``force_mn`` is
    the force the amplifier applies at that instant (the PD output after
    clamping, held for the PD sub-step that starts at ``tick``): the host's
    estimator needs it for the accelerometer's force feedthrough.
    ``force_mean_mn`` is the mean of the PD sub-step forces over the interval
    that ended at ``tick``: the input of the host's process model, which the
    instantaneous force represents badly when the PD's derivative term
    varies from sub-step to sub-step. ``sp_applied_tick`` / ``sp_for_tick`` identify the last applied
    SETPOINT (the tick it was first used, and its ``for_tick``); both are 0
    until SensorFlag.SETPOINT_VALID is set.
    """

    TYPE_ID: ClassVar[int] = 0x99
    NAME: ClassVar[str] = "SENSOR"
    tick: int = wire("I", "tick", "device tick of the sample")
    encoder_counts: int = wire("i", "count", "base position",
                               valid="travel_min_counts − 1 mm … travel_max_counts + 1 mm")
    accel_raw: int = wire("i", "LSB", "tip accelerometer, ADC counts",
                          valid="|v| ≤ full scale (§10 Plausibility); at full scale: clipped")
    state: int = wire("B", "-", "DriveState", valid=(0, 3))
    flags: int = wire("B", "-", "SensorFlag bits")
    fault_flags: int = wire("H", "-", "FaultFlag bits latched")
    sp_applied_tick: int = wire("I", "tick", "tick at which the last setpoint was first applied")
    sp_for_tick: int = wire("I", "tick", "for_tick of that setpoint")
    force_mn: int = wire("i", "mN", "force applied at the sample instant",
                         valid="|v| ≤ 1.01 force_limit_mn + 1000")
    force_mean_mn: int = wire("i", "mN", "mean force applied over the interval (tick-1, tick]",
                              default=0, valid="|v| ≤ 1.01 force_limit_mn + 1000")


@register
@dataclass(frozen=True, slots=True)
class Camera(Message):
    """CAMERA: one tip-position measurement, sent when the image is processed
    (nominally ``camera_delay_us`` after capture). ``tip_um`` is on the same
    axis, origin and sign as the encoder. ``quality`` 0 means no detection
    (``tip_um`` is then meaningless), 1 ... 255 increasing confidence."""

    TYPE_ID: ClassVar[int] = 0xAA
    NAME: ClassVar[str] = "CAMERA"
    capture_tick: int = wire("I", "tick", "device tick at image capture (strobe)")
    tip_um: int = wire("i", "um", "tip position",
                       valid="within the host's beam length of the base position")
    quality: int = wire("B", "-", "0 = no detection, 1-255 confidence")
    frame_index: int = wire("xH", "-", "camera frame counter, wraps")


@register
@dataclass(frozen=True, slots=True)
class Fault(Message):
    """FAULT: a fault has latched (sent once per event, before the SENSOR frame
    of the tick it latched in)."""

    TYPE_ID: ClassVar[int] = 0xB4
    NAME: ClassVar[str] = "FAULT"
    tick: int = wire("I", "tick", "tick at which the fault latched")
    code: int = wire("H", "-", "FaultCode", valid="1 … 6 (others: named by number)")
    fault_flags: int = wire("H", "-", "all FaultFlag bits latched now")
    detail: str = wire(f"{FAULT_DETAIL_SIZE}s", "-", "ASCII detail, NUL-padded")


@register
@dataclass(frozen=True, slots=True)
class Status(Message):
    """STATUS: periodic drive health (10 Hz recommended; counters wrap).

    The ``rx_*`` counters describe what the drive received from the host.
    """

    TYPE_ID: ClassVar[int] = 0xCC
    NAME: ClassVar[str] = "STATUS"
    tick: int = wire("I", "tick", "device tick when sent")
    rx_frames: int = wire("I", "frame", "valid frames received")
    rx_bytes_invalid: int = wire("I", "byte", "bytes discarded by the receiver")
    rx_crc_errors: int = wire("I", "frame", "candidate frames with a bad CRC")
    rx_unknown_types: int = wire("I", "frame", "valid frames of unknown type")
    rx_seq_gaps: int = wire("I", "event", "gaps in the host's sequence numbers")
    late_setpoints: int = wire("I", "frame", "setpoints discarded as late or stale")
    missed_setpoints: int = wire("I", "tick", "ENABLED ticks without a new setpoint")
    watchdog_trips: int = wire("H", "event", "WATCHDOG faults since boot")
    rejected_commands: int = wire("H", "frame", "commands refused (session, state)")
    faults_total: int = wire("H", "event", "faults latched since boot")
    plan_fill: int = wire("H", "tick", "(1.1) ticks after `tick` the plan covers without a gap "
                          "(1.0: reserved, 0)", default=0)

