"""The tick pipeline: everything between a sample and a setpoint, one object.

``shared/DESIGN.md``'s rule is one controller, the same object offline and in
the daemon. :class:`TickPipeline` is that object: the level-3 simulation
(:func:`rasidctl.sim.loop.simulate_estimated`), the daemon
(:class:`rasidctl.runtime.loop.ControlLoop`) and ``rasidctl replay`` each feed
it samples and camera frames and ask it for the command of a tick; the
simulation keeps only its plant and sensors, the daemon only the wire, the
phases and the safety monitors. Per tick, for the sample of tick ``k``::

    fuse(k, x1, a, F, F̄)            estimator.step                (Eq. 14–17, Table 2)
    fuse_camera(j, x2)               the camera frame captured at j (delayed, fused at j)
    X = predict(k)                   x̂(k + D | k): through the drive's PD with the targets
                                     scheduled for k … k+D−1, or with the forces in flight
    u, r = command(X, X_d, F_ff)     the law (Eq. 9–12 / LQR / PD) and Eq. 13, F_ff − d̂
    sent(k + D, r_sent, u)           what actually left: the schedule the next predictions use
    prepare_next()                   the next prior covariance, off the sample → setpoint path

``D`` is the loop delay in ticks: the setpoint computed from the sample of
tick ``k`` acts in the interval of tick ``k + D``. The daemon schedules every
setpoint for exactly that tick (``runtime.setpoint_lead``); the simulation's
``D`` is its sensor delay. With ``D = 0`` there is nothing to predict over:
the law acts on ``x̂(k|k)`` and Eq. 13 on the encoder reading itself.

Nothing here does I/O, logs, or allocates beyond a few tuples per tick.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, NamedTuple

from firmware_protocol import PLAN_ENTRIES

from rasidctl.tick.schedule import TargetSchedule

class Calls(NamedTuple):
    """The pipeline's calls of one tick, as a caller that runs every tick binds them once
    (:meth:`TickPipeline.calls`): each does what the method of its name does."""

    predict: Callable
    command: Callable
    sent: Callable
    prepare_next: Callable


class TickPipeline:
    """Estimator, delay prediction, target schedule, law, reference and the planned setpoints
    (the drive's plan, or the 1.0 bridge).

    Parameters
    ----------
    law : rasidctl.method.laws.Law
        Controller and reference rows ``((x1d, x2d, v1d, v2d), F_ff)`` (relative
        to the start position; :meth:`reference_at`).
    estimator : rasidctl.estimator.MultirateEstimator
    delay : int
        Loop delay ``D`` [ticks] (≥ 0).
    predictor : rasidctl.estimator.pd_predictor.PDPredictor, optional
        Carries ``x̂`` through the drive's PD loop with the scheduled targets
        (the RASID drive, the daemon). Without it the estimate is carried with
        the forces commanded meanwhile (the paper's PD model, which applies
        ``u(j−1)`` at tick ``j``: :meth:`MultirateEstimator.predict`).
    bridge_ticks : int
        How far beyond ``D`` the daemon schedules the plan's own setpoint
        (the stall bridge for a 1.0 drive, ``runtime.bridge_ticks``) [ticks].
    plan_ticks : int
        How far beyond ``D`` the daemon keeps the drive's plan (protocol 1.1,
        ``runtime.plan_ticks``; 0: none) [ticks]; the schedule then holds the
        plan's targets too.
    run_start : int
        The tick at which the reference's first row acts (the daemon settles
        first) [ticks].
    """

    __slots__ = ("law", "controller", "estimator", "delay", "predictor", "rejects_disturbance", "schedule",
                 "held_target", "encoder", "run_start", "reference", "bridge_ticks", "plan_ticks", "_forces", "_plan",
                 "_x1_drive", "_next_command", "_last_command", "_anchor", "reanchored", "_predict_d", "_predicts_estimate", "_step", "_upcoming", "fuser")

    def __init__(self, law, estimator, delay: int, predictor=None, bridge_ticks: int = 0, run_start: int = 0,
                 plan_ticks: int = 0) -> None:
        self.law = law
        self.controller = law.controller
        self.estimator = estimator
        self.delay = int(delay)
        self.predictor = predictor
        #: ``x̂`` is exactly ``(x1, x2, ẋ1, ẋ2, d̂)``: the prediction reads it as it is (else its four
        #: states and ``d̂`` apart, as with the accelerometer's state after them)
        self._predicts_estimate = estimator.n == 5 and estimator.has_disturbance
        #: the prediction over D ticks, bound once (the tick asks for it every time)
        self._predict_d = (predictor.horizon(self.delay, estimate=self._predicts_estimate)
                           if predictor is not None and self.delay else None)
        self._step = estimator.step
        #: what a caller fusing every tick's sample calls, bound once: :meth:`fuse` itself, or with a
        #: loop delay (whose prediction never reads the raw encoder) the estimator's step directly
        self.fuser = estimator.step if self.delay else self.fuse
        # the closed-loop laws cancel the estimated disturbance force (estimator.disturbance_noise > 0)
        self.rejects_disturbance = law.rejects_disturbance and estimator.has_disturbance
        self.bridge_ticks = bridge_ticks
        self.plan_ticks = plan_ticks
        # a plan is topped up a frame at a time: up to two frames beyond its depth
        self.schedule = TargetSchedule(self.delay + max(bridge_ticks, plan_ticks + 2 * PLAN_ENTRIES))
        self._upcoming = self.schedule.upcoming_for(self.delay)  # the targets of the D ticks ahead, bound once
        self.reference = law.reference.rows()
        self.run_start = run_start
        self._forces: deque = deque(maxlen=max(self.delay, 1))
        self._plan: list = []
        self.held_target = 0.0
        self.encoder = 0.0
        self._x1_drive = 0.0
        self._next_command = None  # the tick the next command() is for
        self._last_command = None  # the tick the last one was for
        self._anchor = None  # (r, x1) the drive will have the tick before the next command, after a gap
        self.reanchored = 0  # commands after a gap whose Eq. 13 history was re-anchored

    def reset(self, x0, tick: int = -1, force: float = 0.0, start: float | None = None) -> None:
        """Start from the state ``x0`` [m, m, m/s, m/s] at ``tick`` with ``force`` [N] acting.

        ``start`` is the base position the reference is offset to (the
        daemon's start position; default ``x0[0]``): the plan of the stall
        bridge is made from it.
        """
        start = x0[0] if start is None else start
        self.estimator.reset(x0, tick=tick, force=force)
        self.controller.reset(start)
        self.held_target = start  # the drive holds its enable position until a setpoint
        self.encoder = x0[0]
        self.schedule.clear()
        self._next_command = self._last_command = None
        self._forces.clear()
        self._forces.extend([0.0] * max(self.delay, 1))
        # the planned setpoints of the drive's plan or the 1.0 bridge (only the daemon sends them)
        self._plan = (self.controller.planned_setpoints(self.reference, start)
                      if self.bridge_ticks or self.plan_ticks else [])

    # ---------------------------------------------------------------- inputs

    def fuse(self, tick: int, encoder: float, accel: float, force: float, force_mean: float | None = None) -> None:
        """Fuse the SENSOR sample of ``tick`` (SI units; NaN: the reading was rejected)."""
        self._step(tick, encoder, accel, force, force_mean)
        self.encoder = encoder

    def fuse_camera(self, capture_tick: int, tip: float):
        """Fuse a camera frame: tip position ``tip`` [m] captured at ``capture_tick``."""
        return self.estimator.add_camera(capture_tick, tip)

    # --------------------------------------------------------------- command

    def predict(self, tick: int) -> tuple:
        """``x̂(tick + D | tick)`` [m, m, m/s, m/s], from the estimate at the sample of ``tick``.

        Through the drive's PD loop with the targets scheduled for the
        intervals ``tick … tick + D − 1`` (a tick with none holds the one
        before, as the drive does), or with the forces commanded meanwhile;
        with ``D = 0``, ``x̂(tick|tick)`` itself.
        """
        D = self.delay
        est = self.estimator
        if not D:
            self._x1_drive = self.encoder
            return est.state
        if self.predictor is not None:
            r_prev, targets = self._upcoming(tick, self.held_target)
            self.held_target = r_prev
            state = (self._predict_d(est.x, targets, r_prev) if self._predicts_estimate else
                     self._predict_d(est.state, targets, r_prev, est.disturbance))
            last = self._last_command
            if last is not None and last != tick + D - 1:
                # a gap: the last command was not for the tick before this one
                self._anchor = (targets[-1], self.predictor.predict(est.state, targets[:-1], r_prev,
                                                                    est.disturbance)[0])
            self._next_command = tick + D
        else:
            state = est.predict(list(self._forces))
        self._x1_drive = state[0]
        return state

    def command(self, state: tuple, ref: tuple, f_ff: float) -> tuple:
        """The law's ``(u [N], r [m])`` for the predicted ``state`` and the reference
        ``X_d = ref`` with feed-forward ``f_ff`` [N] (Eq. 9–13).

        With the disturbance state, ``d̂`` is subtracted from the feed-forward:
        the drive's force then makes the base's total the law's. Eq. 13 acts
        on the predicted base position (on the encoder reading with ``D = 0``).
        """
        if self.rejects_disturbance:  # (the estimator has the disturbance state: d̂ = x̂[4])
            f_ff -= self.estimator.x[4]
        self._last_command = self._next_command
        anchor = self._anchor
        if anchor is not None:
            # after a gap (samples skipped, lost or not answered), Eq. 13's history is
            # what the drive will have the tick before, not the last command's: the
            # target scheduled there (a plan entry, a held target) and the base
            # predicted there. Otherwise its derivative term Kd [r(k−1) − x1(k−1)]
            # (Kd = kd/T = 1.2·10⁶ N/m) acts on a stale difference: measured, the first
            # setpoint after a 150 ms stall was 0.3 mm off and the law answered with 100 N.
            self._anchor = None
            self.controller.reanchor(anchor[0], anchor[1], ref)
            self.reanchored += 1
        return self.controller.step(state, ref, f_ff, self._x1_drive)

    def sent(self, tick: int, target: float, force: float = 0.0) -> None:
        """The setpoint that left for ``tick``: PD target ``target`` [m] (as the drive
        will hold it: on the wire's grid), commanded force ``force`` [N]."""
        self.schedule.put(tick, target)
        if self.predictor is None:  # only the prediction with the forces in flight reads them
            self._forces.append(force)

    def bridged(self, tick: int, target: float) -> None:
        """A provisional PD target ``target`` [m] left for ``tick`` (the stall bridge's;
        the closed-loop setpoint for that tick replaces it in time)."""
        self.schedule.put(tick, target)

    def unplanned(self, first: int, last: int) -> None:
        """The plan's targets for ticks ``first … last`` were dropped (a truncated plan:
        the drive holds the last target it has there)."""
        self.schedule.forget(first, last)

    def calls(self) -> Calls:
        """The tick's calls, each the quickest that does what its method does: the estimator's own
        where the method only forwards to it (``fuse`` with a loop delay, ``prepare_next``)."""
        return Calls(self.predict, self.command, self.sent, self.estimator.prepare_next)

    def prepare_next(self) -> None:
        """Work that needs no measurement, done after the write (the next prior covariance)."""
        self.estimator.prepare_next()

    # ------------------------------------------------------------- reference

    def reference_at(self, tick: int) -> tuple:
        """The reference row ``((x1d, x2d, v1d, v2d), F_ff)`` of ``tick`` (relative to
        the start position): the first row before :attr:`run_start`, the last
        one after the trajectory."""
        index = tick - self.run_start
        reference = self.reference
        if index < 0:
            return reference[0]
        if index >= len(reference):
            return reference[-1]
        return reference[index]

    def rows_by_tick(self, ticks: int) -> list:
        """The reference rows of ticks ``0 … ticks − 1`` as one list indexed by the tick
        (:meth:`reference_at` of each, the same tuples): the first row repeated before
        :attr:`run_start`, the last after the trajectory. A caller indexes it directly and
        asks :meth:`reference_at` beyond it (an ``IndexError``)."""
        reference = self.reference
        before = [reference[0]] * max(self.run_start, 0)
        return (before + reference)[:ticks] + [reference[-1]] * max(0, ticks - len(before) - len(reference))

    @property
    def plan(self) -> list:
        """The planned setpoints [m], one per reference row from :attr:`run_start` on (the plan's
        or the bridge's; empty in a simulation)."""
        return self._plan

    def planned_setpoints(self, first: int, count: int, start: float) -> list:
        """The plan's setpoints for ticks ``first … first + count − 1`` [m] (as
        :meth:`planned_setpoint` of each, by slicing)."""
        plan = self._plan
        lo = first - self.run_start
        hi = lo + count
        if lo >= 0 and hi <= len(plan):
            return plan[lo:hi]
        return [self.planned_setpoint(first + j, start) for j in range(count)]

    def planned_setpoint(self, tick: int, start: float) -> float:
        """The plan's setpoint for ``tick`` [m]: the law's Eq. 13 along its reference
        (the stall bridge), ``start`` before the run."""
        index = tick - self.run_start
        if index < 0:
            return start
        plan = self._plan
        return plan[min(index, len(plan) - 1)]
