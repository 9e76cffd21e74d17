"""The PD targets the drive will apply, tick by tick, as the host sent them.

Every setpoint the daemon sends is scheduled for one tick (``apply_tick``);
the drive buffers it and makes it its PD target for exactly that tick's
interval, and a tick with no setpoint holds the previous target
(docs/protocol.md, SETPOINT).  A later setpoint for the same tick replaces
an earlier one: the closed-loop setpoint for tick ``j`` (sent at ``j − D``)
replaces the provisional "bridge" setpoint for ``j`` (sent at
``j − D − B``).  :class:`TargetSchedule` is the host's copy of that buffer,
which the PD-loop predictor needs to know what acts between a sample and
the moment its own setpoint takes effect.

It is a ring indexed by ``tick mod size``, each slot tagged with its tick,
so writing, looking up and forgetting old ticks cost nothing per tick (no
dictionary growth, no pruning loop in the 1 kHz path). A tick the ring has
nothing for is asked of its :attr:`~TargetSchedule.fallback`, when there is
one: the drive's plan (:meth:`rasidctl.runtime.plan_keeper.PlanKeeper.planned`),
which keeps its own entries rather than copying 28 of them into the ring with
every frame.
"""

from __future__ import annotations

#: Tag of a slot that holds no target.
_EMPTY = -(1 << 62)


class TargetSchedule:
    """Ring buffer of scheduled PD targets [m] by (unwrapped) tick.

    Parameters
    ----------
    horizon : int
        The furthest ahead of the current tick a target is ever scheduled
        (``setpoint_lead + bridge_ticks``) [ticks].  The ring holds at least
        twice that plus the tick behind, so a slot is never reused while its
        tick can still be asked for.
    """

    __slots__ = ("fallback", "_mask", "_targets", "_ticks")  # (lists changed in place: :meth:`upcoming_for` binds them)

    def __init__(self, horizon: int) -> None:
        size = 64
        while size < 2 * (horizon + 2):
            size *= 2
        self._mask = size - 1
        #: ``fallback(tick) -> target or None``: what the drive has for a tick nothing was put for
        #: (the plan's entry), asked before the held target
        self.fallback = None
        self._targets = [0.0] * size
        self._ticks = [_EMPTY] * size

    def clear(self) -> None:
        """Forget every scheduled target."""
        self._ticks[:] = [_EMPTY] * len(self._ticks)

    def put(self, tick: int, target: float) -> None:
        """The drive will apply ``target`` [m] in the interval of ``tick``
        (replacing whatever was scheduled for that tick)."""
        i = tick & self._mask
        self._targets[i] = target
        self._ticks[i] = tick

    def forget(self, first: int, last: int) -> None:
        """Forget the targets of ticks ``first … last`` (a truncated plan; at most
        the ring's size of work)."""
        mask, ticks = self._mask, self._ticks
        for tick in range(first, min(last, first + mask) + 1):
            if ticks[tick & mask] == tick:
                ticks[tick & mask] = _EMPTY

    def get(self, tick: int, held: float) -> float:
        """The target scheduled for ``tick``, else ``held`` (none scheduled:
        the drive keeps its previous target)."""
        i = tick & self._mask
        if self._ticks[i] == tick:
            return self._targets[i]
        fallback = self.fallback
        if fallback is not None:
            target = fallback(tick)
            if target is not None:
                return target
        return held

    def upcoming(self, k: int, count: int, held: float) -> tuple[float, list]:
        """The target in force at tick ``k − 1`` and those of ticks
        ``k … k + count − 1``.

        Parameters
        ----------
        k : int
            The tick of the newest sample.
        count : int
            How many ticks ahead (the loop delay ``D``).
        held : float
            The target in force before ``k − 1`` if none was scheduled for it [m].

        Returns
        -------
        r_prev : float
            Target of the interval of tick ``k − 1`` [m].
        targets : list of float
            Target of each interval ``k … k + count − 1`` [m]; a tick with
            none scheduled takes its :attr:`fallback`'s, or holds the one before.
        """
        return self.upcoming_for(count)(k, held)

    def upcoming_for(self, count: int):
        """:meth:`upcoming` over ``count`` ticks as one function ``(k, held) -> (r_prev, targets)``,
        written out (no loop: the tick pipeline binds the one of its loop delay)."""
        source = ["def upcoming(k, held):", "    i = (k - 1) & mask",
                  "    current = values[i] if ticks[i] == k - 1 else get(k - 1, held)", "    r_prev = current"]
        for j in range(count):
            source += [f"    i = (k + {j}) & mask", f"    if ticks[i] == k + {j}:", "        current = values[i]",
                       "    else:", f"        current = get(k + {j}, current)", f"    t{j} = current"]
        source.append(f"    return r_prev, [{', '.join(f't{j}' for j in range(count))}]")
        # (the ring's own lists; a tick without a target asks :meth:`get`, with its fallback)
        namespace = {"mask": self._mask, "values": self._targets, "ticks": self._ticks, "get": self.get}
        exec(compile("\n".join(source) + "\n", f"<rasidctl.tick.schedule upcoming {count}>", "exec"),  # noqa: S102
             namespace)
        return namespace["upcoming"]
