"""The drive's plan (protocol 1.1): PD targets by tick, held ahead of the host.

A ring of ``2^m`` slots indexed by the wire tick (a power of two divides
2^32, so the tick indexes it directly across the wrap), each tagged with its
tick: storing, looking up and forgetting cost O(1) a tick and the memory is
bounded by the depth, whatever the host sends. A PLAN frame is checked whole
before any entry changes (docs/protocol.md §9 "The plan").
"""

from __future__ import annotations

from firmware_protocol import PLAN_ENTRIES, Plan, PlanFlag, tick_delta

__all__ = ["DrivePlan"]

_U32 = 0xFFFFFFFF
_REPLACE = int(PlanFlag.REPLACE)


def _ring_size(depth: int) -> int:
    """A power of two above the depth plus one frame."""
    size = 64
    while size < depth + PLAN_ENTRIES + 1:
        size *= 2
    return size


class DrivePlan:
    """Plan entries by wire tick.

    Parameters
    ----------
    depth : int
        Ticks ahead of the current one an entry may lie (``drive.plan_depth``).
    tmin, tmax : int
        The travel limits [counts]: a frame with a target outside is refused.

    Attributes
    ----------
    end : int
        Ticks after the current one the farthest entry lies at (0: none ahead).
    frames, entries_late : int
        PLAN frames loaded; entries skipped because their tick had started.
    """

    def __init__(self, depth: int, tmin: int, tmax: int) -> None:
        self.depth = depth
        self.tmin, self.tmax = tmin, tmax
        self.mask = _ring_size(depth) - 1
        self.tags = [-1] * (self.mask + 1)
        self.counts = [0] * (self.mask + 1)
        self.end = 0
        self.frames = 0
        self.entries_late = 0

    def clear(self) -> None:
        """Forget every entry (a stop, ENABLE, a new session)."""
        if self.end:
            self.tags = [-1] * (self.mask + 1)
        self.end = 0

    def load(self, msg: Plan, now: int, scheduled: dict) -> bool:
        """Load ``msg`` at the current tick ``now`` (REPLACE also drops the scheduled
        setpoints from its first tick on); ``False``: refused whole, nothing changed."""
        n = msg.count
        if n > PLAN_ENTRIES:
            return False
        ahead = tick_delta(msg.first_tick, now)
        if ahead + n > self.depth or ahead < -PLAN_ENTRIES:
            return False  # beyond the depth, or from long ago: not a plan of this session
        targets = msg.targets()
        lo, hi = self.tmin, self.tmax
        for t in targets:
            if t < lo or t > hi:
                return False
        self.frames += 1
        tags, counts, mask = self.tags, self.counts, self.mask
        if msg.flags & _REPLACE:
            first = max(ahead, 0)
            for j in range(first, self.end + 1):  # at most the depth: bounded by the drive's own number
                tags[(now + j) & mask] = -1
            self.end = min(self.end, max(first - 1, 0))
            for t in [t for t in scheduled if tick_delta(t, now) >= first]:
                del scheduled[t]
        for j, target in enumerate(targets):
            at = ahead + j
            if at < 0:
                self.entries_late += 1
                continue
            tick = (now + at) & _U32
            tags[tick & mask] = tick
            counts[tick & mask] = target
            if at > self.end:
                self.end = at
        return True

    def target(self, tick: int) -> int | None:
        """The entry for wire tick ``tick`` [counts], or ``None``."""
        i = tick & self.mask
        return self.counts[i] if self.tags[i] == tick else None

    def passed(self) -> None:
        """A tick went by: the farthest entry is one tick less ahead."""
        if self.end:
            self.end -= 1

    def fill(self, now: int, scheduled: dict) -> int:
        """Ticks after ``now`` the entries and scheduled setpoints cover without a gap."""
        tags, mask = self.tags, self.mask
        fill = 0
        for j in range(1, self.end + 1):
            tick = (now + j) & _U32
            if tags[tick & mask] != tick and tick not in scheduled:
                break
            fill = j
        return min(fill, 0xFFFF)
