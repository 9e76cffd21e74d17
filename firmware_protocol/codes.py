"""Enumerations shared by host and drive: directions, states, faults, flags.

On the wire every code is a plain unsigned integer. Decoded messages keep the
raw integer (a newer minor protocol version may add members, and an old
receiver must not fail on them); these enums compare equal to those integers
(``msg.state == DriveState.ENABLED``) and turn them into names for logs.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag

__all__ = [
    "Direction",
    "DriveState",
    "FaultCode",
    "FaultFlag",
    "SensorFlag",
    "PlanFlag",
    "fault_flag",
    "describe_code",
    "MEANING",
]


class Direction(IntEnum):
    """Who sends a message; bit 7 of its type id.

    ``HOST_TO_DRIVE`` ids have bit 7 clear, ``DRIVE_TO_HOST`` ids have it set.
    """

    HOST_TO_DRIVE = 0
    DRIVE_TO_HOST = 1

    @classmethod
    def of_type_id(cls, type_id: int) -> "Direction":
        """Direction of a message type id (bit 7)."""
        return cls.DRIVE_TO_HOST if type_id & 0x80 else cls.HOST_TO_DRIVE


class DriveState(IntEnum):
    """Drive state machine (SENSOR.state, uint8). See docs/protocol.md §9."""

    DISABLED = 0
    ENABLED = 1
    FAULT = 2
    STOPPING = 3


class FaultCode(IntEnum):
    """Cause of a fault (FAULT.code, uint16)."""

    NONE = 0
    WATCHDOG = 1
    LIMIT = 2
    ESTOP = 3
    COMMS = 4
    OVERCURRENT = 5
    INTERNAL = 6


class FaultFlag(IntFlag):
    """Latched-fault bitfield (SENSOR.fault_flags, FAULT.fault_flags, uint16).

    Bit ``n`` is set while :class:`FaultCode` ``n + 1`` is latched.
    """

    WATCHDOG = 1 << 0
    LIMIT = 1 << 1
    ESTOP = 1 << 2
    COMMS = 1 << 3
    OVERCURRENT = 1 << 4
    INTERNAL = 1 << 5


class SensorFlag(IntFlag):
    """Per-tick status bits (SENSOR.flags, uint8)."""

    SETPOINT_VALID = 1 << 0
    SETPOINT_MISSED = 1 << 1
    FORCE_SATURATED = 1 << 2
    ON_PLAN = 1 << 3  # 1.1


class PlanFlag(IntFlag):
    """How a PLAN frame is loaded (PLAN.flags, uint8; protocol 1.1)."""

    REPLACE = 1 << 0


MEANING: dict[type, dict[str, str]] = {
    DriveState: {
        "DISABLED": "Power stage off; the motor is free. Start-up state.",
        "ENABLED": "PD loop closed on the host's position setpoints.",
        "FAULT": "A fault is latched; power stage off; only CLEAR_FAULT leaves it.",
        "STOPPING": "Controlled stop in progress (after DISABLE, ESTOP or a fault).",
    },
    FaultCode: {
        "NONE": "No fault (never sent in FAULT).",
        "WATCHDOG": "No new valid SETPOINT for `watchdog_ticks` ticks while ENABLED; "
                    "in 1.1 with a plan: the plan ran dry, or no host frame for the host-silence limit.",
        "LIMIT": "Encoder outside [travel_min_counts, travel_max_counts].",
        "ESTOP": "ESTOP received from the host (or a hardware e-stop input).",
        "COMMS": "The drive judged the link unusable (drive-defined threshold).",
        "OVERCURRENT": "Power stage over-current / amplifier fault.",
        "INTERNAL": "Firmware assertion, sensor failure or any other internal error.",
    },
    FaultFlag: {flag.name: f"FaultCode.{flag.name} ({FaultCode[flag.name].value}) is latched"
                for flag in FaultFlag},
    SensorFlag: {
        "SETPOINT_VALID": "At least one SETPOINT has been applied since the last ENABLE.",
        "SETPOINT_MISSED": "ENABLED and no new SETPOINT was accepted for this tick "
                           "(the previous one is held).",
        "FORCE_SATURATED": "The PD force was clamped at the force limit during this tick.",
        "ON_PLAN": "(1.1) No SETPOINT for this tick: its PD target is the plan's entry (PLAN).",
    },
    PlanFlag: {
        "REPLACE": "Drop every target at and after `first_tick` (plan entries and scheduled "
                   "setpoints) before loading this frame's entries; with `count` 0 it truncates the plan.",
    },
}
"""Enum class -> member name -> one-line meaning (used by the spec tables).
Keyed by name, not member: IntEnum members of different enums with the same
value compare (and hash) equal."""


def fault_flag(code: int) -> FaultFlag:
    """Flag bit that latches with a fault code.

    Parameters
    ----------
    code : int
        A :class:`FaultCode` value, 1 ... 16.

    Returns
    -------
    FaultFlag
        ``1 << (code - 1)``; ``FaultFlag(0)`` for ``FaultCode.NONE``.
    """
    if code <= 0:
        return FaultFlag(0)
    return FaultFlag(1 << (code - 1))


def describe_code(enum: type[IntEnum] | type[IntFlag], value: int) -> str:
    """Name of an enumerated wire value, tolerant of unknown values.

    >>> describe_code(DriveState, 1)
    'ENABLED'
    >>> describe_code(DriveState, 9)
    'DriveState(9)'
    >>> describe_code(FaultFlag, 0x45)
    'WATCHDOG|ESTOP|0x40'
    >>> describe_code(FaultFlag, 0)
    '0'
    """
    if issubclass(enum, IntFlag):
        names = [m.name for m in enum if value & m.value]
        rest = value & ~sum(m.value for m in enum)
        if rest:
            names.append(f"0x{rest:X}")
        return "|".join(names) or "0"
    try:
        return enum(value).name
    except ValueError:
        return f"{enum.__name__}({value})"
