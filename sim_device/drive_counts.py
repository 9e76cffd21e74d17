"""The drive's event counters: what STATUS reports and the exit report sums up.

One record the drive's parts share (:class:`sim_device.targets.Targets` counts
late and refused targets, the drive its faults and trips); each counter only
grows, wrapped to its wire width where a frame carries it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DriveCounts"]


@dataclass(slots=True)
class DriveCounts:
    """Counters since the emulator started.

    Attributes
    ----------
    setpoints_applied : int
        SETPOINTs that became a tick's target.
    missed_setpoints : int
        ENABLED ticks with no target (neither a SETPOINT nor the plan): the previous one held.
    late_setpoints : int
        SETPOINTs that came too late (older than the watchdog, for a tick that had started,
        not newer than the last one).
    rejected_commands : int
        Commands refused (wrong session or state, a PLAN that does not fit, a drive frame looped back).
    watchdog_trips, faults_total : int
        WATCHDOG faults latched; faults latched.
    ticks_on_plan, plan_underruns, host_silent_trips : int
        (1.1) Ticks whose target was the plan's entry; the plan running dry; the host silent too long.
    """

    setpoints_applied: int = 0
    missed_setpoints: int = 0
    late_setpoints: int = 0
    rejected_commands: int = 0
    watchdog_trips: int = 0
    faults_total: int = 0
    ticks_on_plan: int = 0
    plan_underruns: int = 0
    host_silent_trips: int = 0
