"""The host's targets for each tick: SETPOINTs, scheduled or not, and (protocol 1.1) the plan.

docs/protocol.md §9: a tick's target is, in order, the SETPOINT scheduled for
it (``apply_tick``), the newest unscheduled SETPOINT, the plan's entry
(ON_PLAN), else none (the previous target is held: SETPOINT_MISSED, and the
watchdog counts, :mod:`sim_device.watchdog`). A SETPOINT older than the
watchdog, for a tick that has started, or not newer than the last one is
late (counted, dropped); one from the future or scheduled too far ahead is
refused. Memory is bounded: :data:`MAX_SCHEDULED` scheduled setpoints, the
plan's ring (:class:`sim_device.plan.DrivePlan`).
"""

from __future__ import annotations

from typing import NamedTuple

from firmware_protocol import Plan, Setpoint, tick_delta

from .drive_counts import DriveCounts
from .plan import DrivePlan

__all__ = ["MAX_SCHEDULED", "MAX_SCHEDULE_AHEAD", "Target", "Targets"]

#: Scheduled setpoints kept at most, and how far ahead one may be (ticks).
MAX_SCHEDULED = 16
MAX_SCHEDULE_AHEAD = 16


class Target(NamedTuple):
    """A SETPOINT accepted: the tick it was computed for and its position [counts]."""

    for_tick: int
    counts: int


class Targets:
    """The targets the host sent, until their tick.

    Parameters
    ----------
    counts : DriveCounts
        Where late, refused and applied targets are counted (the drive's).
    late_after : int
        ``watchdog_ticks``: a SETPOINT whose ``for_tick`` is older is late.
    plan : DrivePlan
        The plan's entries (used once a session negotiates 1.1).

    Attributes
    ----------
    valid : bool
        A SETPOINT has been applied since ENABLE (SETPOINT_VALID).
    applied_tick, for_tick : int
        The tick the last applied SETPOINT was first used at, and its ``for_tick``
        (SENSOR's ``sp_applied_tick`` / ``sp_for_tick``; 0 until one is).
    plan_on : bool
        This session negotiated the plan.
    on_plan : bool
        The last tick's target was the plan's entry (its running dry trips the watchdog).
    """

    __slots__ = ("counts", "late_after", "plan", "plan_on", "on_plan", "pending", "scheduled",
                 "last_for_tick", "valid", "applied_tick", "for_tick")

    def __init__(self, counts: DriveCounts, late_after: int, plan: DrivePlan) -> None:
        self.counts = counts
        self.late_after = late_after
        self.plan = plan
        self.plan_on = False
        self.on_plan = False
        self.pending: Target | None = None
        self.scheduled: dict[int, Target] = {}  # apply tick -> target
        self.last_for_tick: int | None = None
        self.valid = False
        self.applied_tick = 0
        self.for_tick = 0

    # -- what the host sends (effective from the next tick) -------------------

    def setpoint(self, msg: Setpoint, now: int) -> None:
        """Take a SETPOINT that arrived before tick ``now`` (the drive is ENABLED)."""
        counts = self.counts
        age = tick_delta(now, msg.for_tick)
        if age < 0:
            counts.rejected_commands += 1
            return
        if age > self.late_after:
            counts.late_setpoints += 1
            return
        target = Target(msg.for_tick, msg.position_counts)
        if msg.apply_tick:
            # scheduled: the target of exactly the interval starting at apply_tick
            ahead = tick_delta(msg.apply_tick, now)
            if ahead < 0:
                counts.late_setpoints += 1
            elif ahead > MAX_SCHEDULE_AHEAD or (len(self.scheduled) >= MAX_SCHEDULED
                                                 and msg.apply_tick not in self.scheduled):
                counts.rejected_commands += 1
            else:
                self.scheduled[msg.apply_tick] = target
            return
        ref = self.pending.for_tick if self.pending is not None else self.last_for_tick
        if ref is not None and tick_delta(msg.for_tick, ref) <= 0:
            counts.late_setpoints += 1
            return
        self.pending = target

    def load_plan(self, msg: Plan, now: int) -> bool:
        """Load a PLAN frame (1.1), all or nothing (:meth:`DrivePlan.load`); ``False``: refused."""
        return self.plan_on and self.plan.load(msg, now, self.scheduled)

    def fill(self, now: int) -> int:
        """Ticks after ``now`` the targets cover without a gap (STATUS.plan_fill)."""
        return self.plan.fill(now, self.scheduled) if self.plan_on else 0

    # -- the drive's state changes ------------------------------------------------

    def clear_plan(self) -> None:
        self.plan.clear()
        self.on_plan = False

    def new_session(self, plan_on: bool) -> None:
        """A HELLO accepted: the plan as negotiated, nothing pending."""
        self.pending = None
        self.plan_on = plan_on
        self.clear_plan()

    def arm(self) -> None:
        """ENABLE: nothing applied yet, nothing pending, scheduled or planned."""
        self.valid = False
        self.applied_tick = self.for_tick = 0
        self.last_for_tick = None
        self.forget()

    def forget(self) -> None:
        """A stop: every target not yet applied is dropped."""
        self.scheduled.clear()
        self.pending = None
        self.clear_plan()

    # -- the tick ---------------------------------------------------------------

    def setpoint_for(self, k: int) -> int | None:
        """Tick ``k``'s SETPOINT [counts] (scheduled for it, else the newest unscheduled one),
        or ``None``; scheduled ones whose tick has passed are dropped as late."""
        scheduled = self.scheduled
        target = scheduled.pop(k, None) if scheduled else None
        if target is None:
            target = self.pending
        self.pending = None  # a scheduled target wins over an unscheduled one
        if scheduled:  # targets for ticks that have passed can never apply
            for stale in [t for t in scheduled if tick_delta(t, k) < 0]:
                del scheduled[stale]
                self.counts.late_setpoints += 1
        if target is None:
            return None
        self.applied_tick = k
        self.for_tick = self.last_for_tick = target.for_tick
        self.valid = True
        self.counts.setpoints_applied += 1
        self.on_plan = False
        return target.counts

    def planned(self, k: int) -> int | None:
        """Tick ``k``'s plan entry [counts] when there is no SETPOINT for it, or ``None``."""
        if not self.plan_on:
            return None
        counts = self.plan.target(k)
        if counts is None:
            return None
        self.counts.ticks_on_plan += 1
        self.on_plan = True
        return counts
