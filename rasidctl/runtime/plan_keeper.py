"""The drive's plan, kept by the host: future Eq. 13 setpoints the drive follows while the host is silent.

Protocol 1.1 (a drive that announced a plan): :class:`PlanKeeper` keeps
``runtime.plan_ticks`` of the law's planned setpoints beyond the loop's lead
in the drive, topped up a PLAN frame (28 ticks) at a time once it is a frame
short, as Klipper's ``toolhead`` keeps its moves between a low and a high
buffer time ahead of the MCU; it truncates the plan when the loop stops,
enters the ticks the drive reports ON_PLAN into the schedule the predictor
reads, and counts the stalls they make up (docs/reliability.md §12). A 1.0
drive has no plan: the loop bridges with one provisional setpoint a tick
(``runtime.bridge_ticks``) instead, and this part only says so.
"""

from __future__ import annotations

from array import array

from firmware_protocol import PLAN_ENTRIES, Plan, PlanFlag, Sensor, SensorFlag

from rasidctl.runtime.records import PlanWritten

_ON_PLAN = int(SensorFlag.ON_PLAN)


class PlanKeeper:
    """The plan's counters, its top-up and its truncation.

    Parameters
    ----------
    plan_ticks : int
        How far beyond the lead the plan is kept [ticks] (0: no plan, a 1.0 drive).
    delay : int
        The loop's lead ``D`` [ticks].
    depth : int
        The drive's plan depth in this session [ticks] (0: a 1.0 drive).
    rate : float
        The tick rate [Hz] (for the report).
    pipeline : rasidctl.tick.pipeline.TickPipeline
        Its planned setpoints (the bridge's Eq. 13 along the reference) and
        its schedule (what the drive will apply).
    link
        ``send_values(Plan, *values) -> frames written whole``.
    metres_per_count : float
        The wire's position unit [m].
    travel : tuple of int
        The drive's plausible encoder range [counts]: no entry is planned beyond it.
    log_frames : callable, optional
        The frame log's writer (:class:`rasidctl.runtime.records.PlanWritten`).
    """

    __slots__ = ("plan_ticks", "depth", "end", "due", "truncated", "frames", "dropped", "ticks_on_plan", "stalls",
                 "longest_stall", "catch_up_reads", "contradictory_flags", "_on_plan_run", "_delay", "_rate", "_x0",
                 "_metres_per_count", "_travel", "_pipeline", "_send", "_log", "_counts", "_on_grid", "_clean",
                 "_first", "_ready", "prepare_at")

    def __init__(self, plan_ticks: int, delay: int, depth: int, rate: float, pipeline, link, metres_per_count: float,
                 travel: tuple, log_frames=None) -> None:
        self.plan_ticks, self.depth, self._delay, self._rate = plan_ticks, depth, delay, rate
        self._pipeline, self._send, self._log = pipeline, link.send_values, log_frames
        self._metres_per_count, self._travel = metres_per_count, travel
        self._x0 = 0.0
        self._counts, self._on_grid = array("q"), array("d")  # the plan's targets [counts], and [m]
        self._clean = False  # every frame sliced from them fits the travel and PLAN's deltas
        self._first: int | None = None  # the first tick a frame that left whole is for
        self._ready: tuple | None = None  # the next frame, prepared: (first, entries, wire values)
        #: the tick after a top-up, when the next frame is prepared (:meth:`prepare`: half the work
        #: of a frame on another tick than its send)
        self.prepare_at = -1
        self.end = 0  #: the last tick the plan has been sent for (unwrapped)
        #: the first tick whose sample may find the plan a frame short (:meth:`top_up` does
        #: nothing before it: the loop calls it from then on)
        self.due = PLAN_ENTRIES - delay - plan_ticks
        self.truncated = False
        self.frames = 0  #: PLAN frames that left whole
        self.dropped = 0  #: PLAN frames a write could not take
        self.ticks_on_plan = 0  #: SENSOR frames flagged ON_PLAN: the drive followed the plan
        self.stalls = 0  #: runs of such ticks
        self.longest_stall = 0  #: [ticks]
        self.catch_up_reads = 0  #: reads of a stall's backlog, fused and not answered
        self.contradictory_flags = 0  #: ON_PLAN on a frame that also reports a setpoint applied at its tick
        self._on_plan_run = 0

    @staticmethod
    def ticks_for(plan_ticks: int, depth: int, delay: int) -> int:
        """The plan kept beyond the lead [ticks]: ``runtime.plan_ticks`` within what the drive holds
        (the drive is a few ticks ahead of the newest sample the host holds)."""
        return max(0, min(plan_ticks, depth - delay - PLAN_ENTRIES))

    def start(self, x0: float) -> None:
        """The run starts at the base position ``x0`` [m] (the planned setpoints are offset to it):
        every planned setpoint on the wire's grid, once (a frame then slices them)."""
        self._x0 = x0
        if self.plan_ticks:
            metres_per_count = self._metres_per_count
            counts = [round(r / metres_per_count) for r in self._pipeline.plan]
            lo, hi = self._travel
            step = max((abs(b - a) for a, b in zip(counts, counts[1:])), default=0)
            # (a frame spans PLAN_ENTRIES − 1 steps: within ±32767 of its first entry if each step is small)
            self._clean = bool(counts) and lo <= min(counts) and max(counts) <= hi and (PLAN_ENTRIES - 1) * step <= 32767
            self._counts = array("q", counts)
            self._on_grid = array("d", [c * metres_per_count for c in counts])

    # ---------------------------------------------------------------- the tick

    def sensor_flags(self, tick: int, raw: int, msg: Sensor) -> None:
        """A fused SENSOR frame's word on the plan: ON_PLAN (the drive followed the plan at
        ``tick``: this process, or its link, stalled) or not (a stall, if any, ended)."""
        if msg.flags & _ON_PLAN:
            if msg.sp_applied_tick == raw:  # "a setpoint applied at this tick" and "on the plan": a lie
                self.contradictory_flags += 1
            else:
                self.ticks_on_plan += 1
                self._on_plan_run += 1
                # what acted at this tick was the plan's entry, not a setpoint that came late:
                # the predictor's schedule says so from now on
                self._pipeline.bridged(tick, self.target(tick))
        elif self._on_plan_run:
            self.end_of_stall()

    def end_of_stall(self) -> None:
        """A run of ON_PLAN ticks ended (or the run did): one stall, of that many ticks."""
        if not self._on_plan_run:
            return
        self.stalls += 1
        self.longest_stall = max(self.longest_stall, self._on_plan_run)
        self._on_plan_run = 0

    def planned(self, tick: int) -> float | None:
        """The plan's entry the drive has for ``tick`` [m] (:meth:`target`), if a frame that left
        whole covers it and the plan was not truncated before it; else ``None``. The schedule's
        fallback (:attr:`rasidctl.tick.schedule.TargetSchedule.fallback`): what the drive applies
        at a tick no closed-loop setpoint reached."""
        first = self._first
        if first is None or not first <= tick <= self.end:
            return None
        return self.target(tick)

    def target(self, tick: int) -> float:
        """The plan's target for ``tick`` [m], as it was sent (on the wire's grid): what
        the drive applied at a tick it reports ON_PLAN."""
        lo = tick - self._pipeline.run_start
        if 0 <= lo < len(self._on_grid):
            return self._on_grid[lo]  # (computed once, the same numbers)
        metres_per_count = self._metres_per_count
        return round(self._pipeline.planned_setpoint(tick, self._x0) / metres_per_count) * metres_per_count

    def top_up(self, k: int, raw: int) -> None:
        """Keep the drive's plan ``plan_ticks`` beyond the lead after the sample of tick ``k``
        (device tick ``raw``).

        The plan's targets are the law's Eq. 13 along the planned reference
        (:meth:`TickPipeline.planned_setpoint`, the bridge's), sent in full
        frames of 28 once the plan is a frame short (one frame every 28
        ticks), at most two frames a tick after a stall or at the start; the
        closed-loop setpoint of each tick replaces its entry in time. Only
        frames that left whole are what the schedule the predictor reads
        answers with (:meth:`planned`, its fallback). Nothing
        to do before :attr:`due` (``want − end ≥ 28`` needs ``k ≥ end + 28 − D − plan_ticks``).
        """
        D = self._delay
        want = k + D + self.plan_ticks
        end = max(self.end, k + D)
        if want - end < PLAN_ENTRIES:
            return
        batches, values = [], []
        while len(batches) < 2 and want - end >= PLAN_ENTRIES:
            first = end + 1
            ready = self._ready
            frame = ready[1:] if ready is not None and ready[0] == first else self._frame(first, k, raw)
            if frame is None:
                break
            batches.append((first, frame[0]))
            values.append(frame[1])
            end = first + frame[0] - 1
        self._ready = None
        if not values:
            return
        written = self._send(Plan, *values)
        if self._log is not None:
            self._log(PlanWritten(written, values))
        self.dropped += len(values) - written
        for first, entries in batches[:written]:  # (the schedule asks :meth:`planned` for them)
            if self._first is None:
                self._first = first
            self.end = first + entries - 1
            self.frames += 1
        self.due = self.end + PLAN_ENTRIES - D - self.plan_ticks
        self.prepare_at = k + 1

    def prepare(self, k: int, raw: int) -> None:
        """The next frame's entries and wire values, ahead of its send (the tick after a top-up)."""
        first = self.end + 1
        frame = self._frame(first, k, raw)
        self._ready = None if frame is None else (first, *frame)

    def _frame(self, first: int, k: int, raw: int) -> tuple | None:
        """The frame from ``first`` (tick ``k``'s sample at device tick ``raw`` gives the wire's tick):
        ``(entries, wire values)``, or ``None`` if not one entry fits."""
        targets, clean = self._targets(first)
        base = targets[0]
        if not clean:
            lo, hi = self._travel
            if min(targets) < lo or max(targets) > hi or max(targets) - base > 32767 or base - min(targets) > 32767:
                # (the motion check keeps the plan inside the travel; a fast move: a shorter frame)
                n = 0
                while n < PLAN_ENTRIES and lo <= targets[n] <= hi and -32767 <= targets[n] - base <= 32767:
                    n += 1
                targets = targets[:n]
                if not targets:
                    return None
        return len(targets), Plan.values_of((raw + first - k) & 0xFFFFFFFF, targets)  # flat: no message object

    def _targets(self, first: int) -> tuple:
        """The plan's targets of the frame from ``first`` [counts], and whether they are known to fit
        (the travel, PLAN's deltas): sliced from those :meth:`start` computed, or (before the run,
        after its end) computed."""
        lo = first - self._pipeline.run_start
        counts = self._counts
        if lo >= 0 and lo + PLAN_ENTRIES <= len(counts):
            return counts[lo:lo + PLAN_ENTRIES], self._clean
        metres_per_count = self._metres_per_count
        planned = self._pipeline.planned_setpoints(first, PLAN_ENTRIES, self._x0)
        return [round(r / metres_per_count) for r in planned], False

    def truncate(self, k: int, raw: int) -> None:
        """Stopping: drop the plan beyond this tick's setpoint (PLAN REPLACE, no entries),
        so a host that dies in its controlled stop leaves the drive no trajectory to
        follow: the drive's own watchdog stops it. Sent until it leaves whole."""
        first = k + self._delay + 1
        values = Plan.values_of((raw + first - k) & 0xFFFFFFFF, [], flags=PlanFlag.REPLACE)
        written = self._send(Plan, values)
        if self._log is not None:
            self._log(PlanWritten(written, (values,)))
        if written:
            self.truncated = True
            self._pipeline.unplanned(first, max(self.end, first))
            self.end = first - 1
            self.due = self.end + PLAN_ENTRIES - self._delay - self.plan_ticks
        else:
            self.dropped += 1

    # -------------------------------------------------------------- the report

    def report(self) -> dict:
        """The drive's plan in this run (protocol 1.1; the summary's ``plan``).

        ``stalls`` are the runs of ticks the drive followed the plan (no
        closed-loop setpoint had arrived for them: this process, or its link,
        stalled); ``longest_stall_ms`` the longest, in the drive's ticks.
        """
        ms_per_tick = 1000.0 / self._rate
        return {
            "drive_depth_ticks": self.depth,
            "ahead_ticks": self.plan_ticks,
            "frames": self.frames,
            "frames_dropped": self.dropped,
            "ticks_on_plan": self.ticks_on_plan,
            "stalls": self.stalls,
            "longest_stall_ms": round(self.longest_stall * ms_per_tick, 3),
            "catch_up_reads": self.catch_up_reads,
            "contradictory_flags": self.contradictory_flags,
        }
