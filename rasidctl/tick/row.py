"""The record one tick of the daemon leaves: its columns declared once, everything else generated.

:data:`COLUMNS` is the one table of the tick row's fields (name, kind, unit,
meaning), in their order, as :mod:`firmware_protocol.messages` declares the
wire's; from it come the row itself (:class:`TickRow`, a named tuple: a
tuple's speed, read by name), the CSV's header and formatting
(:mod:`rasidctl.runtime.telemetry`), the MCAP and live stream's JSON schema,
message and encoder (:mod:`rasidctl.runtime.channels`) and the MCAP table's
reader (:mod:`rasidctl.runtime.mcap_read`).

Every value of a row refers to the tick ``tick`` (the drive's counter), at
``t`` seconds after the first enabled sample, except the ``cmd_*`` columns,
which refer to ``cmd_tick``: the tick the command sent at ``tick`` acts
(``tick + delay_ticks``). On the emulator the ground truth at ``tick``
(:data:`TRUTH_COLUMNS`) is joined to the CSV at the end.

Kinds: :data:`TIME` (seconds, written to the microsecond), :data:`INTEGER`,
:data:`NUMBER` (a float; NaN where there is no value, ``null`` in JSON) and
:data:`PHASE` (the phase's code in the row and the CSV, its name in JSON).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

TIME, INTEGER, NUMBER, PHASE = "time", "integer", "number", "phase"


@dataclass(frozen=True)
class Column:
    """One field of the tick row."""

    name: str
    kind: str
    unit: str
    text: str

    @property
    def description(self) -> str:
        """The unit and the meaning, as the JSON schema and the docs give them."""
        return f"{self.unit}, {self.text}" if self.unit else self.text


COLUMNS: tuple[Column, ...] = (
    Column("t", TIME, "s", "since the run's first enabled tick"),
    Column("tick", INTEGER, "", "the drive's tick counter (wraps at 2^32)"),
    Column("phase", PHASE, "", "the run's phase"),
    Column("scored", INTEGER, "", "1 on the ticks the summary scores: the trajectory's, up to where a trip or a "
                                  "signal left it"),
    Column("x_d", NUMBER, "m", "tip reference (the controlled stop's while stopping)"),
    Column("v_d", NUMBER, "m/s", "tip reference velocity"),
    Column("x1", NUMBER, "m", "estimated base position"),
    Column("x2", NUMBER, "m", "estimated tip position"),
    Column("v1", NUMBER, "m/s", "estimated base velocity"),
    Column("v2", NUMBER, "m/s", "estimated tip velocity"),
    Column("force", NUMBER, "N", "force the drive applied at the tick (as reported)"),
    Column("force_mean", NUMBER, "N", "mean force over the tick before (as reported)"),
    Column("encoder", NUMBER, "m", "base position measured (NaN: rejected)"),
    Column("accel_raw", INTEGER, "LSB", "tip accelerometer"),
    Column("sensor_flags", INTEGER, "", "the SENSOR frame's flags"),
    Column("cmd_tick", INTEGER, "", "the tick the command sent at this tick acts"),
    Column("cmd_x_d", NUMBER, "m", "the tip reference the law was given"),
    Column("cmd_force", NUMBER, "N", "the law's force (clamped)"),
    Column("cmd_setpoint", NUMBER, "m", "the PD target sent"),
    Column("delay_ticks", INTEGER, "", "ticks from the sample to the command's action"),
    Column("reply_latency_us", NUMBER, "us", "from the SENSOR frame's arrival to the setpoint's write"),
    Column("nis_encoder", NUMBER, "", "normalised innovation squared of the encoder's last update "
                                      "(about 1 on average when the filter is consistent)"),
    Column("nis_accel", NUMBER, "", "normalised innovation squared of the accelerometer's last update"),
    Column("nis_camera", NUMBER, "", "normalised innovation squared of the last camera frame fused"),
)

#: The columns by name.
BY_NAME = {column.name: column for column in COLUMNS}
#: The CSV's header: the columns' names, in order.
HEADER: tuple[str, ...] = tuple(column.name for column in COLUMNS)
#: Ground-truth columns joined from the emulator's truth file at the end (CSV only).
TRUTH_COLUMNS = ("true_x1", "true_x2", "true_force")


def markdown_table() -> str:
    """The columns as the markdown table ``docs/recording.md`` shows (a test holds the page to it)."""
    lines = ["| column | kind | unit | meaning |", "|---|---|---|---|"]
    lines += [f"| `{c.name}` | {c.kind} | {c.unit or '—'} | {c.text} |" for c in COLUMNS]
    return "\n".join(lines)


def _docstring() -> str:
    lines = ["One tick of the daemon, a named tuple of :data:`COLUMNS` (generated from the table).", "",
             "Fields", "------"]
    for column in COLUMNS:
        lines += [f"{column.name} : {column.kind}" + (f" [{column.unit}]" if column.unit else ""),
                  f"    {column.text[0].upper()}{column.text[1:]}."]
    return "\n".join(lines)


TickRow = namedtuple("TickRow", HEADER)
TickRow.__doc__ = _docstring()
TickRow.__module__ = __name__
