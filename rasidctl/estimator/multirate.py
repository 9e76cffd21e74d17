"""The multirate estimator: 1 kHz encoder and accelerometer, delayed camera.

Why this design
---------------
A camera frame arrives ``d`` ≈ 25 ticks after its capture tick ``s`` and must
be fused *exactly* as if it had been available at ``s``.  The candidates:

* state augmentation with a lag window: exact, but the state grows to
  4 (d + 1) ≈ 104 and every tick costs O(10⁶) flops — far beyond 1 kHz in
  Python;
* buffer and replay: keep the last ``W`` ticks, and when a frame arrives
  rewind to ``s`` and re-run the filter — exact and robust to anything
  (out of order, duplicates, drops), but O(d) filter steps on every arrival
  tick (≈ 25 × 20 µs here, the p99 of the whole loop);
* Larsen et al. (1998): update the *covariance* at ``s`` as if the frame
  were there, carry the 4-vector ``M(s→k) K_s`` with
  ``M = Π (I − K_i H_i) Φ`` forward, and at arrival correct the state by
  ``M K_s (z − H x̂(s))`` — O(1) per tick, and exactly the oracle filter's
  estimate *and* covariance, but only if every expected frame comes.

We use Larsen's method on the normal path and buffer-and-replay as the
exact fallback: capture ticks are predicted from the camera rate (the
phase is learnt from the frames received); at a predicted capture the
covariance is updated speculatively; a frame that arrives for it is fused in
O(1).  Anything else — a frame at an unpredicted tick, a frame later than
the expiry, an expected frame that never comes, a frame rejected by the
innovation gate — rewinds to its capture tick and replays the stored
history, which is exact by construction.  Cost per tick: one predict, two
scalar updates and one 4×4 product per pending capture (normally 0 or 1);
a camera arrival adds O(1); a replay O(ticks since capture).  Optimality:
identical to a Kalman filter that receives every frame without delay (the
oracle test in ``tests/rasidctl/estimator/test_estimator.py`` checks ≤ 1e-9), except
that the 1 kHz soft gates are evaluated before a pending camera correction
is known (it moves their innovations by far less than a standard deviation).

Ticks and forces
----------------
``step(tick, encoder, accel, force)`` takes one SENSOR sample: the drive's
tick counter, base position [m], tip acceleration [m/s²] and the force the
drive applied at that instant [N].  Missing ticks are predicted through
with the force interpolated; repeated or older ticks are ignored.
``state`` is the estimate at the last sample's tick; :meth:`predict`
carries it forward over the loop delay with the forces that will act.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple
from enum import Enum

import numpy as np

from rasidctl.estimator.kalman import kernels, model_kernel, pack, unpack
from rasidctl.estimator.model import FilterModel

#: State indices.
_X1, _X2 = 0, 1
#: Initial variance of the accelerometer's state ``y_a`` [(m/s²)²] (``drive.accel_lag`` > 0): a
#: reading at rest is within about 1 m/s² of 0 once its bias is taken off; the first sample settles it.
ACCEL_STATE_VARIANCE = 1.0


class CameraOutcome(str, Enum):
    """What :meth:`MultirateEstimator.add_camera` did with a frame."""

    FUSED = "fused"  # applied in O(1) at arrival (predicted capture)
    REPLAYED = "replayed"  # applied by rewinding to its capture tick
    DEFERRED = "deferred"  # waits for an earlier outstanding capture
    GATED = "gated"  # rejected by the innovation gate (outlier)
    DUPLICATE = "duplicate"  # a frame for that capture tick was already received
    LATE = "late"  # older than the history window: dropped
    FUTURE = "future"  # capture tick after the latest sensor tick: dropped
    INVALID = "invalid"  # not a finite number: dropped


class CameraSchedule:
    """Predicts capture ticks of a camera running at ``period`` ticks per frame.

    The drive captures at ``ceil(φ + m P)``; each received capture tick ``c``
    (frame number ``m``) bounds ``φ ∈ (c − m P − 1, c − m P]``.  The
    intersection of those bounds converges to the phase after a few frames
    (each mispredicted frame narrows it; the middle is used);
    if it becomes empty (a drifting camera clock) it restarts from the latest
    frame.
    """

    def __init__(self, period: float) -> None:
        self.period = float(period)
        self.origin: int | None = None
        self.lo = -math.inf
        self.hi = math.inf
        self.absent = False
        # ticks [_quiet_from, _next) hold no capture (cache of expects(); exact)
        self._quiet_from = 0
        self._next = 0

    def observe(self, capture: int) -> None:
        self.absent = False
        self._quiet_from = self._next = 0  # the phase may move: forget the cache
        if self.origin is None:
            self.origin = capture
        m = round((capture - self.origin) / self.period)
        base = capture - self.origin - m * self.period
        lo, hi = max(self.lo, base - 1.0), min(self.hi, base)
        if lo >= hi:  # inconsistent: restart from this frame
            self.origin, lo, hi = capture, -1.0, 0.0
        self.lo, self.hi = lo, hi

    def expects(self, tick: int) -> bool:
        """Whether a frame is captured at ``tick``: ``tick = ceil(φ + m P)``
        for some frame number ``m`` (the nearest one: captures are ``P > 2``
        ticks apart)."""
        if self.origin is None or self.absent:
            return False
        if self._quiet_from <= tick < self._next:  # asked every tick: O(1) between captures
            return False
        # The middle of the feasible interval: a phase at its (inclusive) top
        # would round later captures up a tick too often.
        period = self.period
        phase = self.origin + 0.5 * (self.lo + self.hi)
        m = round((tick - phase) / period)
        capture = math.ceil(phase + m * period - 1e-9)
        if capture <= tick:
            capture = math.ceil(phase + (m + 1) * period - 1e-9)
        self._quiet_from, self._next = tick + 1, capture  # none strictly between
        return math.ceil(phase + m * period - 1e-9) == tick


@dataclass(eq=False, slots=True)
class _Pending:
    """A predicted capture whose covariance update is done, state update not."""

    tick: int
    tip: float  # our x2 estimate at the capture tick (after the 1 kHz updates)
    variance: float  # innovation variance h P hᵀ + r_c at the capture tick
    v: tuple  # M(s→now) k_c, starting as the camera gain k_c
    offsets: dict  # tick of each earlier pending → h_c v_earlier at this capture
    nu: float | None = None  # accepted innovation once resolved


class _Record(NamedTuple):
    """One tick of history: inputs and the (uncorrected) posterior (immutable: a tuple's cost)."""

    tick: int
    encoder: float
    accel: float
    force: float
    x: tuple
    P: tuple
    snapshots: tuple = ()  # (pending, v at this tick)
    force_mean: float | None = None

    def corrected_x(self, add_scaled) -> tuple:
        x = self.x
        for pending, v in self.snapshots:
            if pending.nu is not None:
                x = add_scaled(x, v, pending.nu)
        return x


class MultirateEstimator:
    """Kalman filter over the pendulum model with exact delayed-camera fusion.

    Parameters
    ----------
    model : FilterModel
        Discrete model and covariances (:func:`rasidctl.estimator.filter_model`).
    camera_period : float
        Ticks per camera frame (control rate / camera rate), for predicting
        capture ticks.
    camera_delay : int
        Nominal delay of a frame after its capture [ticks].
    window : int
        Ticks of history kept; frames older than that are dropped.
    gate_sigma : float
        Innovation gate in standard deviations.  Camera frames beyond it are
        rejected (outliers); encoder and accelerometer samples beyond it are
        soft-gated (down-weighted onto the gate, counted as outliers), so a
        model error can never lock the filter out of its best sensors.
    accel_range : float
        Accelerometer readings with ``|a| ≥`` this [m/s²] are clipped and
        not used.
    """

    #: Consecutive expected-but-missing frames after which capture ticks
    #: are no longer predicted (until a frame arrives again).
    MISSING_BEFORE_ABSENT = 3

    def __init__(
        self,
        model: FilterModel,
        camera_period: float,
        camera_delay: int,
        window: int = 64,
        gate_sigma: float = 5.0,
        accel_range: float = math.inf,
    ) -> None:
        self.model = model
        self.window = int(window)
        self.expiry = min(int(camera_delay) + max(4, int(camera_delay) // 4), self.window - 2)
        self.gate_sq = float(gate_sigma) ** 2
        self.accel_range = float(accel_range)
        self._camera_period = float(camera_period)
        self._h_accel = tuple(float(v) for v in model.h_accel)
        self.n = model.n
        self._k = kernels(self.n)
        # the model in the code: its prediction and its accelerometer update
        self._kernel = model_kernel(model.phi, model.q, model.g0, model.g1, self._h_accel, model.r_accel,
                                    model.r_encoder)
        self.reset(np.zeros(4))

    # ------------------------------------------------------------------ state

    def reset(self, x0, P0=None, tick: int = 0, force: float = 0.0) -> None:
        """Start at tick ``tick`` with estimate ``x0`` [m, m, m/s, m/s] (and, with the
        disturbance state, ``d`` [N]; with the accelerometer's, ``y_a`` [m/s²] last: 0 unless
        given) and covariance ``P0`` (a smaller one is extended with the states' own variances)."""
        x = tuple(float(v) for v in x0)
        diagonal = [1e-12, 1e-8, 1e-8, 1e-6]
        if self.model.has_disturbance and not self.model.accel_state:
            x = x[:5] if len(x) >= 5 else x + (0.0,)
            diagonal.append(self.model.disturbance_variance)
            if P0 is not None and np.shape(P0) == (4, 4):
                P0 = np.block([[np.asarray(P0, dtype=float), np.zeros((4, 1))],
                               [np.zeros((1, 4)), np.full((1, 1), self.model.disturbance_variance)]])
        elif self.n > 4:  # the accelerometer's state (and d): its own variances, d 0 and y_a at rest unless given
            extra = self._extra_variances()
            d = (x[4] if len(x) > 4 else 0.0,) if self.model.has_disturbance else ()
            x = x[:4] + d + ((x[self.n - 1] if len(x) >= self.n else 0.0),)
            diagonal += extra
            if P0 is not None and np.shape(P0) != (self.n, self.n):
                given = np.asarray(P0, dtype=float)
                P0 = np.diag(diagonal)
                P0[:given.shape[0], :given.shape[1]] = given
        self.x = x
        self.P = pack(np.diag(diagonal) if P0 is None else P0)
        self._prior: tuple | None = None  # (P it was computed from, Φ P Φᵀ + Q)
        self.tick = int(tick)
        self.force = float(force)
        self._pending: list[_Pending] = []
        self._frames: dict[int, list] = {}  # capture tick → [tip, status]
        self._missing_in_a_row = 0
        self.schedule = CameraSchedule(self._camera_period)
        self.history: deque[_Record] = deque(maxlen=self.window)
        self.history.append(_Record(self.tick, math.nan, math.nan, self.force, self.x, self.P))
        self.stats = dict.fromkeys(
            (
                "ticks", "missing_ticks", "stale_sensor", "encoder_outliers", "accel_outliers",
                "accel_clipped", "camera_fused", "camera_replayed", "camera_deferred", "camera_gated",
                "camera_duplicate", "camera_late", "camera_future", "camera_invalid", "camera_missing",
                "replays", "replayed_ticks", "reinitialised",
            ),
            0,
        )
        self.last_nis = {"encoder": 0.0, "accel": 0.0, "camera": 0.0}

    def _extra_variances(self) -> list:
        """Initial variances of the states after the beam's: ``d`` [N²], then ``y_a`` [(m/s²)²]."""
        return (([self.model.disturbance_variance] if self.model.has_disturbance else [])
                + ([ACCEL_STATE_VARIANCE] if self.model.accel_state else []))

    @property
    def has_disturbance(self) -> bool:
        """The estimate carries the disturbance force (state 4)."""
        return self.model.has_disturbance

    @property
    def state(self) -> tuple:
        """``x̂(k|k)`` at the latest sensor tick [m, m, m/s, m/s]."""
        x = self.x
        return x if self.n == 4 else x[:4]

    @property
    def disturbance(self) -> float:
        """``d̂(k|k)`` [N]: the force on the base the drive does not report (0 without that state)."""
        return self.x[4] if self.model.has_disturbance else 0.0

    @property
    def covariance(self) -> np.ndarray:
        """``P(k|k)`` as an n×n array."""
        return unpack(self.P)

    @property
    def healthy(self) -> bool:
        """Finite estimate and a covariance with a positive diagonal."""
        # a sum is NaN or ±inf if any term is, and then ``s - s`` is NaN
        # (checked per tick: unrolled kernels, no generators)
        return self._k.healthy(self.x, self.P)

    # ----------------------------------------------------------------- 1 kHz

    def step(self, tick: int, encoder: float, accel: float, force: float, force_mean: float | None = None) -> None:
        """Fuse one SENSOR sample taken at ``tick`` (see the module docstring).

        ``force`` is the force at the sample instant [N] (accelerometer
        feedthrough, except with the accelerometer's state, whose pole
        low-passes the force the model is driven with instead; with no
        ``force_mean`` also the end point of the linear force model);
        ``force_mean`` the mean force over the tick that ended
        at ``tick``, when the drive reports it — the better process input
        when the force varies inside a tick (a 10 kHz PD on a quantised
        encoder).
        """
        tick = int(tick)
        if tick <= self.tick:
            self.stats["stale_sensor"] += 1
            return
        if force - force != 0.0:  # (math.isfinite, without the call: NaN or ±inf)
            force = self.force
        if force_mean is not None and force_mean - force_mean != 0.0:
            force_mean = None
        gap = tick - self.tick
        if gap >= self.window - 1:
            # more ticks missing than the history holds: predicting through
            # them tick by tick would cost O(gap) for a number the drive sent
            self._reinitialise(tick, encoder, force)
            return
        if gap > 1:
            start = self.force
            for i in range(1, gap):
                self.stats["missing_ticks"] += 1
                self._advance(self.tick + 1, math.nan, math.nan, start + (force - start) * i / gap, tick)
        self._advance(tick, float(encoder), float(accel), float(force), tick, force_mean)
        self.stats["ticks"] += 1
        pending = self._pending
        if pending and tick - pending[0].tick > self.expiry:  # (:meth:`_expire`'s test, without its call)
            self._expire()

    def _advance(
        self, tick: int, encoder: float, accel: float, force: float, now: int, force_mean: float | None = None
    ) -> None:
        m = self.model
        gate_sq = self.gate_sq
        kernel = self._kernel
        kk = self._k
        remove_along = kk.remove_along
        if force_mean is None:
            x = kernel.predict_state(self.x, self.force, force)
        else:
            x = kernel.predict_state(self.x, force_mean, force_mean)  # the mean force held over the tick
        prior = self._prior
        if prior is not None and prior[0] is self.P:  # computed ahead by prepare_next()
            P = prior[1]
        else:
            P = kernel.predict_covariance(self.P)
        pending = self._pending
        k_encoder = k_accel = None
        if encoder == encoder and accel == accel and -self.accel_range < accel < self.accel_range:
            # both fused (every tick): the two updates in one kernel call, as below, one after the other
            x, P, k_encoder, nis_encoder, k_accel, nis_accel = kernel.measure(
                x, P, encoder, accel - m.d_accel * force, gate_sq)
            last_nis = self.last_nis
            last_nis["encoder"], last_nis["accel"] = nis_encoder, nis_accel
            if nis_encoder > gate_sq:
                self.stats["encoder_outliers"] += 1
            if nis_accel > gate_sq:
                self.stats["accel_outliers"] += 1
        else:
            if encoder == encoder:  # not NaN
                x, P, k_encoder, nis = kk.update_first_soft(x, P, encoder, m.r_encoder, gate_sq)
                self.last_nis["encoder"] = nis
                if nis > gate_sq:
                    self.stats["encoder_outliers"] += 1
            if accel == accel:
                if abs(accel) >= self.accel_range:
                    self.stats["accel_clipped"] += 1
                else:
                    x, P, k_accel, nis = kernel.update_row(x, P, accel - m.d_accel * force, gate_sq)  # soft, h and r
                    self.last_nis["accel"] = nis
                    if nis > gate_sq:
                        self.stats["accel_outliers"] += 1
        if pending:  # each pending correction through this tick: Φ, then the two updates' (I − k h)
            carry = kernel.carry
            for p in pending:
                p.v = carry(p.v, k_encoder, k_accel)
        frame = self._frames.get(tick)
        if frame is not None and frame[1] != CameraOutcome.GATED:
            x, P, k, nis = kk.update_state(x, P, _X2, frame[0], m.r_camera, gate_sq)
            self.last_nis["camera"] = nis
            if k is None:
                frame[1] = CameraOutcome.GATED
            else:
                if frame[1] is None:
                    frame[1] = CameraOutcome.REPLAYED
                for p in pending:
                    p.v = remove_along(p.v, k, p.v[_X2])
        elif frame is None and now - tick <= self.expiry and self.schedule.expects(tick):
            ph = kk.covariance_column(P, _X2)
            variance = ph[_X2] + m.r_camera
            inv = 1.0 / variance
            k = tuple([c * inv for c in ph])
            P = kk.downdate(P, ph, variance)
            offsets = {q.tick: q.v[_X2] for q in pending}
            for q in pending:
                q.v = remove_along(q.v, k, q.v[_X2])
            pending.append(_Pending(tick, x[_X2], variance, k, offsets))
        self.x, self.P, self.force, self.tick = x, P, force, tick
        self.history.append(
            _Record(tick, encoder, accel, force, x, P, tuple([(p, p.v) for p in pending]) if pending else (), force_mean)
        )

    def _reinitialise(self, tick: int, encoder: float, force: float) -> None:
        """Start again at ``tick`` from this sample alone (O(1)): the base at
        the encoder (else the last estimate), the beam straight and at rest,
        with a covariance wide enough for the filter to reconverge."""
        x1 = float(encoder) if math.isfinite(encoder) else self.x[_X1]
        stats = self.stats
        diagonal = [1e-10, 1e-6, 1e-2, 1e-2] + self._extra_variances()
        self.reset((x1, x1, 0.0, 0.0), np.diag(diagonal), tick=tick, force=force)
        for key, value in stats.items():  # keep the counters of the run
            self.stats[key] += value
        self.stats["reinitialised"] += 1

    def prepare_next(self) -> None:
        """Compute the next tick's prior covariance ``Φ P Φᵀ + Q`` now.

        It needs no measurement, so the daemon calls this after its write,
        off the sample → setpoint path; :meth:`step` uses it if ``P`` has not
        changed since (a camera frame or replay in between makes a new ``P``,
        and the prior is then computed as usual).  The result is the same to
        the last bit either way.
        """
        if self._prior is None or self._prior[0] is not self.P:
            self._prior = (self.P, self._kernel.predict_covariance(self.P))

    # ---------------------------------------------------------------- camera

    def add_camera(self, capture_tick: int, tip: float) -> CameraOutcome:
        """Fuse a camera frame: tip position ``tip`` [m] captured at ``capture_tick``."""
        capture = int(capture_tick)
        if not math.isfinite(tip):
            return self._count(CameraOutcome.INVALID)
        if capture > self.tick:
            return self._count(CameraOutcome.FUTURE)
        if capture <= self.history[0].tick:
            return self._count(CameraOutcome.LATE)
        if capture in self._frames:
            return self._count(CameraOutcome.DUPLICATE)
        self.schedule.observe(capture)
        self._missing_in_a_row = 0
        self._frames[capture] = [float(tip), None]
        self._forget_old_frames()
        pending = next((p for p in self._pending if p.tick == capture), None)
        if pending is None:
            self._replay(capture)
            outcome = self._frames[capture][1] or CameraOutcome.REPLAYED
            return self._count(outcome)
        if pending is not self._pending[0]:
            return self._count(CameraOutcome.DEFERRED)
        outcome = self._resolve_front()
        self._resolve_ready()
        return self._count(outcome)

    def _resolve_front(self) -> CameraOutcome:
        """Resolve the earliest pending capture, whose frame has been received."""
        p = self._pending[0]
        frame = self._frames[p.tick]
        nu = frame[0] - p.tip
        oracle_nu = nu - sum(off * self._resolved_nu(t) for t, off in p.offsets.items())
        if oracle_nu * oracle_nu > self.gate_sq * p.variance:
            frame[1] = CameraOutcome.GATED
            self._replay(p.tick)
            return CameraOutcome.GATED
        p.nu = nu
        self.x = self._k.add_scaled(self.x, p.v, nu)
        self.last_nis["camera"] = oracle_nu * oracle_nu / p.variance
        frame[1] = CameraOutcome.FUSED
        self._pending.pop(0)
        return CameraOutcome.FUSED

    def _resolve_ready(self) -> None:
        while self._pending and self._frames.get(self._pending[0].tick) is not None:
            outcome = self._resolve_front()
            if outcome == CameraOutcome.FUSED:
                self.stats["camera_fused"] += 1
                self.stats["camera_deferred"] -= 1

    def _resolved_nu(self, tick: int) -> float:
        for record in self.history:
            for pending, _ in record.snapshots:
                if pending.tick == tick and pending.nu is not None:
                    return pending.nu
        return 0.0

    def _expire(self) -> None:
        if self._pending and self.tick - self._pending[0].tick > self.expiry:
            missing = self._pending[0].tick
            self.stats["camera_missing"] += 1
            self._missing_in_a_row += 1
            if self._missing_in_a_row >= self.MISSING_BEFORE_ABSENT:
                self.schedule.absent = True
            self._replay(missing)

    def _forget_old_frames(self) -> None:
        oldest = self.history[0].tick
        for tick in [t for t in self._frames if t <= oldest]:
            del self._frames[tick]

    # ---------------------------------------------------------------- replay

    def _replay(self, from_tick: int) -> None:
        """Rewind to just before ``from_tick`` and re-run the stored history."""
        records = list(self.history)
        start = next((i for i, r in enumerate(records) if r.tick == from_tick - 1), None)
        if start is None:  # the capture has left the history (a long gap): it can only be dropped
            self._pending = [p for p in self._pending if p.tick > records[0].tick]
            self.stats["camera_late"] += 1
            return
        base = records[start]
        now = self.tick
        self.x, self.P, self.force, self.tick = base.corrected_x(self._k.add_scaled), base.P, base.force, base.tick
        self._pending = []
        for pending, v in base.snapshots:
            if pending.nu is None:
                pending.v = v
                self._pending.append(pending)
        self.history = deque(records[: start + 1], maxlen=self.window)
        self.stats["replays"] += 1
        for record in records[start + 1 :]:
            self.stats["replayed_ticks"] += 1
            self._advance(record.tick, record.encoder, record.accel, record.force, now, record.force_mean)
        self._resolve_ready()

    def _count(self, outcome: CameraOutcome) -> CameraOutcome:
        self.stats["camera_" + outcome.value] += 1
        return outcome

    # ------------------------------------------------------------- prediction

    def predict(self, forces, mean: bool = False) -> tuple:
        """``x̂(k + n | k)`` (the four states) for the forces that will act over the next ``n`` ticks
        (and the disturbance estimate, held).

        ``forces`` are the forces at the sample instants ``F(k+1) … F(k+n)``
        (linear in between), or with ``mean=True`` the mean forces of the
        intervals ``(k, k+1] … (k+n−1, k+n]`` (held).
        """
        predict = self._kernel.predict
        x, P = self.x, self.P
        previous = self.force
        for f in forces:
            x, P = predict(x, P, f if mean else previous, f)
            previous = f
        return x if self.n == 4 else x[:4]
