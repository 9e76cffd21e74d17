"""The drive: state machine, watchdog, limits and the per-tick function.

Pure: no I/O, no clock. A clock (:mod:`sim_device.clocks`) calls
:meth:`Drive.receive` for every host message that arrived before tick ``k``
and then :meth:`Drive.tick`, which advances the drive and the plant by one
tick and appends the frames of tick ``k`` to a list as ``(message class,
wire values)`` pairs, in the order docs/protocol.md §9 prescribes: FAULT
frames of tick k, SENSOR(k), CAMERA frames completed in tick k, STATUS every
``status_every`` ticks.

Semantics of SENSOR(k) (sampled at the start of tick k)
-------------------------------------------------------
* ``encoder_counts`` = ``floor(x1 / res + 0.5)`` (round to nearest).
* ``accel_raw`` = tip along-track acceleration at the tick start under the
  force being applied (``x2''`` from the equations of motion) + noise,
  clipped to the range, in ADC counts.
* ``force_mn`` = ``F_1``: the PD force of the first sub-step of tick k,
  after clamping, i.e. the force applied from that instant.
* ``sp_applied_tick`` / ``sp_for_tick``: tick at which the last accepted
  setpoint was first used and its ``for_tick`` (0 until SETPOINT_VALID).
* ``flags``: SETPOINT_VALID, SETPOINT_MISSED (no new setpoint for tick k
  while ENABLED, and no plan entry), FORCE_SATURATED (the clamp acted in
  (k-1, k]), ON_PLAN (1.1: tick k's target is the plan's entry).

The plan (protocol 1.1)
-----------------------
In a session that negotiated 1.1 (and ``drive.plan_depth`` > 0) the drive
holds up to ``plan_depth`` ticks of PLAN entries, in a ring indexed by tick
(bounded memory, O(1) per tick). A tick's target is, in order: the SETPOINT
scheduled for it, an unscheduled SETPOINT, the plan's entry (ON_PLAN), or
the previous target held (SETPOINT_MISSED). The watchdog then fires when
the plan runs dry (the previous tick was on the plan and this one has no
target) or when no host frame has arrived for ``drive.host_silence``; the
1.0 rule (``watchdog_ticks`` ticks without a target) still covers a host
that sends no plan.

Stopping
--------
DISABLE, any fault latched while ENABLED (WATCHDOG, LIMIT, COMMS -- also
when the host closes the port --, OVERCURRENT, ...), ESTOP, a new session and
:meth:`Drive.shutdown` enter STOPPING; the tick then runs the drive's own
safe stop (:mod:`sim_device.stop`: jerk-limited deceleration from its own
estimate, hold until at rest, power off) and ends in DISABLED, or FAULT if a
fault is latched. Per tick the only cost of it while not stopping is one
encoder count written into the estimator's ring.
"""

from __future__ import annotations

import math
import random

from firmware_protocol import (PLAN_BLOCK, PROTOCOL_VERSION, Camera as CameraMsg, ClearFault, Disable,
                               DriveState, Enable, Estop, Fault, FaultCode, FaultFlag, Hello, HelloAck,
                               Plan, SensorFlag, Sensor, Setpoint, Status, answer_hello, plan_depth,
                               tick_delta)

from .config import SimConfig
from .flexplant import Effects, FlexPlant
from .flexservo import FlexServo
from .pd import Servo
from .plan import DrivePlan
from .plant import Plant
from .profile import EFFECTS, effect_values
from .sensor_errors import BiasedAccelerometer, JitterCamera
from .sensors import Accelerometer, Camera, Encoder
from .stop import RING, Estimator, SafeStop

_RMASK = RING - 1

__all__ = ["Drive"]

ENABLED = int(DriveState.ENABLED)
DISABLED = int(DriveState.DISABLED)
FAULT = int(DriveState.FAULT)
STOPPING = int(DriveState.STOPPING)
F_VALID = int(SensorFlag.SETPOINT_VALID)
F_MISSED = int(SensorFlag.SETPOINT_MISSED)
F_SAT = int(SensorFlag.FORCE_SATURATED)
F_ON_PLAN = int(SensorFlag.ON_PLAN)
LIMIT_BIT = int(FaultFlag.LIMIT)
_U32 = 0xFFFFFFFF
_U16 = 0xFFFF



#: Scheduled setpoints kept at most, and how far ahead one may be (ticks).
MAX_SCHEDULED = 16
MAX_SCHEDULE_AHEAD = 16

class Drive:
    """Emulated RASID drive (no I/O).

    Parameters
    ----------
    cfg : SimConfig
        Validated configuration.
    rng : random.Random, optional
        Parent of the noise streams (default: seeded from ``cfg.seed``).
    status_source : callable, optional
        Returns ``(rx_frames, rx_bytes_invalid, rx_crc_errors,
        rx_unknown_types, rx_seq_gaps)`` of the link's decoder for STATUS.

    Attributes
    ----------
    state : int
        DriveState.
    fault_flags : int
        FaultFlag bits latched.
    tick_no : int
        Wire tick of the next tick to run.
    n : int
        Ticks run so far.
    session_open : bool
        A HELLO has been accepted (the drive streams only then).
    suspended : bool
        Set by the clock during an injected stall: no frames out, watchdog
        paused.
    row : tuple
        Ground truth of the last tick: ``(tick, t, x1, x2, v1, v2, theta,
        force, state, setpoint)``.
    """

    def __init__(self, cfg: SimConfig, rng: random.Random | None = None,
                 status_source=None) -> None:
        self.cfg = cfg
        d = cfg.drive
        rng = rng or random.Random(cfg.seed)
        self.rate = d.tick_rate
        self.period = 1.0 / d.tick_rate
        pc = cfg.plant
        # the profile's model errors (sim_device/profile.py); ideal: none, and
        # then exactly the classes (and arithmetic) of the paper's model
        self.effects = fx = Effects.from_profile(cfg.profile, cfg.realistic, d.tick_rate)
        servo_cls = Servo
        if fx.moves_the_plant():
            self.plant = FlexPlant(pc.params, fx, self.period / d.pd_substeps, pc.substeps,
                                   pc.small_angle, x1=pc.x1_0, theta=pc.theta_0)
            servo_cls = FlexServo
        else:
            self.plant = Plant(pc.params, self.period / d.pd_substeps, pc.substeps,
                               pc.small_angle, x1=pc.x1_0, theta=pc.theta_0)
        self.servo = servo_cls(d.kp, d.kd, d.force_limit, d.pd_substeps, self.period,
                               d.encoder_resolution)
        self.servo.reset_reading(self.plant)
        self.encoder = Encoder(d.encoder_resolution)
        self.res = d.encoder_resolution
        a = cfg.accelerometer
        accel_rng = random.Random(rng.getrandbits(64))
        if fx.bias:
            self.accel = BiasedAccelerometer(a.noise_std, a.range_g, a.bits, accel_rng, fx.bias)
        else:
            self.accel = Accelerometer(a.noise_std, a.range_g, a.bits, accel_rng)
        c = cfg.camera
        camera_rng = random.Random(rng.getrandbits(64))
        if fx.camera_jitter_ticks:
            # a stream of its own, drawn after the others: they stay as they were
            self.camera = JitterCamera(c.rate, d.tick_rate, cfg.camera_delay_ticks, c.noise_std,
                                       camera_rng, fx.camera_jitter_ticks,
                                       random.Random(rng.getrandbits(64)))
        else:
            self.camera = Camera(c.rate, d.tick_rate, cfg.camera_delay_ticks, c.noise_std,
                                 camera_rng)
        self.tmin = int(round(d.travel_min / d.encoder_resolution))
        self.tmax = int(round(d.travel_max / d.encoder_resolution))
        self.stop_lo = d.travel_min + d.stop_margin
        self.stop_hi = d.travel_max - d.stop_margin
        if self.stop_lo > self.stop_hi:
            self.stop_lo = self.stop_hi = 0.5 * (d.travel_min + d.travel_max)
        self.wd = d.watchdog_ticks
        self.status_every = d.status_every
        self.status_source = status_source
        self.nodetect = None   # callable(n) -> bool, set by the clock for fault injection
        self.template = HelloAck(
            version_major=PROTOCOL_VERSION.major, version_minor=PROTOCOL_VERSION.minor,
            accepted=0, session=0, device_serial=d.device_serial,
            device_name=d.device_name, tick_rate_hz=d.tick_rate,
            pd_rate_hz=d.tick_rate * d.pd_substeps,
            encoder_nm_per_count=self.encoder.nm_per_count,
            accel_ng_per_lsb=self.accel.ng_per_lsb, accel_range_mg=self.accel.range_mg,
            watchdog_ticks=d.watchdog_ticks, force_limit_mn=int(round(d.force_limit * 1000)),
            kp_n_per_m=float(d.kp), kd_ns_per_m=float(d.kd),
            travel_min_counts=self.tmin, travel_max_counts=self.tmax,
            camera_rate_mhz=self.camera.rate_mhz,
            camera_delay_us=int(round(cfg.camera_delay_ticks * 1e6 / d.tick_rate)),
            plan_blocks=d.plan_depth // PLAN_BLOCK)
        # the plan (1.1, sim_device.plan)
        self.plan_depth = d.plan_depth
        self.host_silence_ticks = max(1, int(round(d.host_silence * d.tick_rate)))
        self.plan = DrivePlan(d.plan_depth, self.tmin, self.tmax)
        self.plan_on = False  # this session negotiated the plan
        self.last_on_plan = False
        self.ticks_on_plan = 0
        self.plan_underruns = 0
        self.host_silent_trips = 0
        self.last_rx_n = 0
        # state machine
        self.n = 0
        self.tick_no = d.start_tick
        self.state = DISABLED
        self.fault_flags = 0
        self.session: int | None = None
        self.session_open = False
        self.suspended = False
        self.new_faults: list[tuple[int, int, str]] = []
        self.pending_sp: tuple[int, int] | None = None
        self.scheduled: dict[int, tuple[int, int]] = {}  # apply tick -> (for_tick, counts)
        self.enable_grace = max(50, 10 * d.watchdog_ticks)
        self.last_for_tick: int | None = None
        self.sp_valid = False
        self.sp_applied = 0
        self.sp_for = 0
        self.missed_consec = 0
        self.just_enabled = False
        # the safe stop (sim_device.stop): encoder history, profile, hold
        self.estimator = Estimator(self.res, self.period, self.servo.count)
        self.ring = self.estimator.ring
        self.stop = SafeStop(d, self.period, self.stop_lo, self.stop_hi, d.kp, d.force_limit)
        self.stop_request: tuple[str, bool] | None = None   # (cause, emergency) until it starts
        # counters (STATUS and the exit report)
        self.missed_setpoints = 0
        self.late_setpoints = 0
        self.rejected_commands = 0
        self.watchdog_trips = 0
        self.faults_total = 0
        self.setpoints_applied = 0
        self.last_rx_tick: int | None = None   # tick before which the last host frame came
        self.row: tuple = ()

    # ------------------------------------------------------------------
    # host messages (effective from the next tick)
    # ------------------------------------------------------------------

    def receive(self, msg) -> HelloAck | None:
        """Handle one host message that arrived before tick :attr:`tick_no`.

        Returns
        -------
        HelloAck or None
            The answer to a HELLO (to be sent at once), else None.
        """
        self.last_rx_tick = self.tick_no
        self.last_rx_n = self.n
        t = type(msg)
        if t is Setpoint:
            self._setpoint(msg)
        elif t is Plan:
            self._plan(msg)
        elif t is Hello:
            return self._hello(msg)
        elif t is Enable:
            self._enable(msg)
        elif t is Disable:
            if self.state == ENABLED:
                self._begin_stop("DISABLE")
        elif t is Estop:
            self.latch(int(FaultCode.ESTOP), "ESTOP received")
        elif t is ClearFault:
            self._clear_fault(msg)
        else:  # a drive -> host message looped back: not a command
            self.rejected_commands += 1
        return None

    def _hello(self, msg: Hello) -> HelloAck:
        ack = answer_hello(msg, self.template)
        if ack.accepted:
            self.session = msg.session
            self.session_open = True
            self.pending_sp = None
            # the lower minor is used: a 1.0 host gets the 1.0 drive (the host's own rule)
            self.plan_on = plan_depth(ack, (msg.version_major, msg.version_minor)) > 0
            self._clear_plan()
            if self.state == ENABLED:
                self._begin_stop("HELLO")
        return ack

    def _enable(self, msg: Enable) -> None:
        if not self.session_open or msg.session != self.session:
            self.rejected_commands += 1
            return
        if self.state == ENABLED:
            return
        if self.state != DISABLED or self.fault_flags:
            self.rejected_commands += 1
            return
        self.state = ENABLED
        self.just_enabled = True
        self.sp_valid = False
        self.sp_applied = self.sp_for = 0
        self.last_for_tick = None
        self.pending_sp = None
        self.scheduled.clear()
        self.missed_consec = 0
        self.last_rx_n = self.n
        self._clear_plan()

    def _clear_fault(self, msg: ClearFault) -> None:
        if not self.session_open or msg.session != self.session or self.state != FAULT:
            self.rejected_commands += 1
            return
        if self.fault_flags & LIMIT_BIT and not self.tmin <= self.servo.count <= self.tmax:
            self.rejected_commands += 1   # the cause persists
            return
        self.fault_flags = 0
        self.state = DISABLED

    def _setpoint(self, msg: Setpoint) -> None:
        if self.state != ENABLED:
            self.rejected_commands += 1
            return
        ft = msg.for_tick
        age = tick_delta(self.tick_no, ft)
        if age < 0:
            self.rejected_commands += 1
            return
        if age > self.wd:
            self.late_setpoints += 1
            return
        if msg.apply_tick:
            # scheduled: the target of exactly the interval starting at apply_tick
            ahead = tick_delta(msg.apply_tick, self.tick_no)
            if ahead < 0:
                self.late_setpoints += 1
            elif ahead > MAX_SCHEDULE_AHEAD or (len(self.scheduled) >= MAX_SCHEDULED
                                                 and msg.apply_tick not in self.scheduled):
                self.rejected_commands += 1
            else:
                self.scheduled[msg.apply_tick] = (ft, msg.position_counts)
            return
        ref = self.pending_sp[0] if self.pending_sp is not None else self.last_for_tick
        if ref is not None and tick_delta(ft, ref) <= 0:
            self.late_setpoints += 1
            return
        self.pending_sp = (ft, msg.position_counts)

    def _clear_plan(self) -> None:
        self.plan.clear()
        self.last_on_plan = False

    def _plan(self, msg: Plan) -> None:
        """Load a PLAN frame (1.1), all or nothing (:meth:`DrivePlan.load`)."""
        if not self.plan_on or self.state != ENABLED or not self.plan.load(msg, self.tick_no, self.scheduled):
            self.rejected_commands += 1

    def plan_fill(self) -> int:
        """Ticks after the current one the targets cover without a gap (STATUS.plan_fill)."""
        return self.plan.fill(self.tick_no, self.scheduled) if self.plan_on else 0

    # ------------------------------------------------------------------
    # faults and the controlled stop
    # ------------------------------------------------------------------

    def latch(self, code: int, detail: str) -> None:
        """Latch fault ``code`` (once per event) and react (docs/protocol.md §9).

        ENABLED -> safe stop, then FAULT; DISABLED -> FAULT at once; STOPPING
        -> the stop goes on (ESTOP: with the ESTOP limits from now on).
        """
        bit = 1 << (code - 1)
        if self.fault_flags & bit:
            return
        self.fault_flags |= bit
        self.faults_total += 1
        if code == FaultCode.WATCHDOG:
            self.watchdog_trips += 1
        self.new_faults.append((self.tick_no, code, detail[:32]))
        estop = code == FaultCode.ESTOP
        if self.state == ENABLED:
            self._begin_stop(FaultCode(code).name, estop)
        elif self.state == STOPPING:
            if estop:
                if self.stop_request is not None:
                    self.stop_request = (self.stop_request[0], True)
                else:
                    self.stop.emergency()
        elif self.state == DISABLED:
            self.state = FAULT

    def inject_fault(self, code: int) -> None:
        """Fault injection: latch ``code`` as if the hardware reported it."""
        self.latch(code, f"injected {FaultCode(code).name}")

    def host_gone(self) -> None:
        """The host closed the port (USB CDC: DTR dropped) while ENABLED: latch
        COMMS, which starts the safe stop at once (instead of following what
        the dead host scheduled and then waiting out the watchdog). A stop
        already under way goes on as it is; unpowered, nothing happens."""
        if self.state == ENABLED:
            self.latch(int(FaultCode.COMMS), "host closed the port")

    def shutdown(self) -> None:
        """The drive is told to power down (SIGTERM to the emulator): an
        ENABLED drive makes its safe stop (like DISABLE), then DISABLED."""
        if self.state == ENABLED:
            self._begin_stop("SHUTDOWN")

    @property
    def powered(self) -> bool:
        """Power stage on (ENABLED or STOPPING)."""
        return self.state == ENABLED or self.state == STOPPING

    def note_freeze(self) -> None:
        """The emulator itself was frozen (realtime clock): restart the
        watchdog count so the host is not blamed for the emulator's pause.
        The host-silence count needs no restart: it counts ticks, and emulated
        time stood still during the freeze."""
        self.missed_consec = 0

    def end_stall(self) -> None:
        """An injected stall is over: the drive's ticks went on while it processed no
        host frame, so both watchdog counts restart (the host was not silent)."""
        self.missed_consec = 0
        self.last_rx_n = self.n

    def _begin_stop(self, cause: str, emergency: bool = False) -> None:
        """Enter STOPPING; the stop starts in the tick (from that tick's reading)."""
        self.state = STOPPING
        self.stop_request = (cause, emergency)
        self.scheduled.clear()
        self.pending_sp = None
        self._clear_plan()

    def _stop_target(self, n: int) -> float | None:
        """PD target of the safe stop for the end of this tick; None when it is over."""
        stop = self.stop
        req = self.stop_request
        if req is not None:
            self.stop_request = None
            stop.start(self.tick_no, req[0], self.estimator.estimate(n),
                       self.servo.r_end, req[1])
            # the target moves to the stop's start at once, not interpolated over
            # the tick (a no-op unless the old target was beyond the offset limit:
            # the PD's derivative term would see that jump as a target speed)
            self.servo.hold_at(stop.anchor)
        r = stop.target(self.estimator, n, self.servo.force_mean)
        if r is None:
            self.state = FAULT if self.fault_flags else DISABLED
            stop.record["end_tick"] = self.tick_no
            stop.record["end_x"] = self.servo.x1q
        return r

    # ------------------------------------------------------------------
    # the tick
    # ------------------------------------------------------------------

    def tick(self, out: list) -> None:
        """Run tick :attr:`tick_no`: sample, emit, then integrate to the next tick.

        Parameters
        ----------
        out : list
            Receives ``(message class, wire values tuple)`` for every frame
            of this tick (nothing before a session, nothing while suspended).
        """
        k = self.tick_no
        n = self.n
        plant = self.plant
        servo = self.servo
        cnt = servo.read_encoder(plant)
        self.ring[n & _RMASK] = cnt
        if self.just_enabled:
            self.just_enabled = False
            servo.hold_at(servo.x1q)
        if (cnt < self.tmin or cnt > self.tmax) and not self.fault_flags & LIMIT_BIT:
            if cnt > self.tmax:
                self.latch(2, f"encoder {cnt} > max {self.tmax}")
            else:
                self.latch(2, f"encoder {cnt} < min {self.tmin}")
        flags = 0
        r_new = None
        on_plan = 0
        if self.state == ENABLED:
            sp = self.scheduled.pop(k, None) if self.scheduled else None
            if sp is None:
                sp = self.pending_sp
                self.pending_sp = None
            elif self.pending_sp is not None:
                self.pending_sp = None  # a scheduled target wins over an unscheduled one
            if self.scheduled:  # targets for ticks that have passed can never apply
                for stale in [t for t in self.scheduled if tick_delta(t, k) < 0]:
                    del self.scheduled[stale]
                    self.late_setpoints += 1
            if sp is not None:
                r_new = sp[1] * self.res
                self.sp_applied = k
                self.sp_for = sp[0]
                self.last_for_tick = sp[0]
                self.sp_valid = True
                self.missed_consec = 0
                self.setpoints_applied += 1
                self.last_on_plan = False
            elif self.plan_on and (planned := self.plan.target(k)) is not None:
                r_new = planned * self.res
                flags = F_ON_PLAN
                on_plan = 1
                self.ticks_on_plan += 1
                self.missed_consec = 0
                self.last_on_plan = True
            else:
                self.missed_setpoints += 1
                flags = F_MISSED
                if self.last_on_plan and not self.suspended:
                    self.last_on_plan = False
                    self.plan_underruns += 1
                    self.latch(1, "plan ran dry")
                elif not self.suspended:
                    self.missed_consec += 1
                    # armed by the first applied setpoint; before it a grace
                    # covers the host's round trip (docs/protocol.md §9)
                    limit = self.wd if self.sp_valid else self.enable_grace
                    if self.missed_consec >= limit:
                        self.latch(1, f"no setpoint for {self.missed_consec} ticks")
            if self.plan_on:
                self.plan.passed()
                if (self.state == ENABLED and not self.suspended
                        and n - self.last_rx_n >= self.host_silence_ticks):
                    self.host_silent_trips += 1
                    self.latch(1, f"host silent {round((n - self.last_rx_n) * 1000 / self.rate)} ms")
        state = self.state
        if state == STOPPING:
            r_new = self._stop_target(n)
            state = self.state
        f = servo.command(r_new, state == ENABLED or state == STOPPING)
        a2, x1, x2, v1, v2 = plant.sample(f)
        raw = self.accel.sample(a2)
        th = plant.th
        cam = self.camera
        cam.maybe_capture(n, k, x2)
        if servo.sat:
            servo.sat = False
            flags |= F_SAT
        if self.sp_valid:
            flags |= F_VALID
        ff = self.fault_flags
        if self.session_open and not self.suspended:
            if self.new_faults:
                for at, code, detail in self.new_faults:
                    out.append((Fault, (at, code, ff, detail.encode("ascii", "replace"))))
                self.new_faults.clear()
            out.append((Sensor, (k, cnt, raw, state, flags, ff, self.sp_applied, self.sp_for,
                                 math.floor(f * 1000.0 + 0.5),
                                 math.floor(servo.force_mean * 1000.0 + 0.5))))
            if cam.queue and cam.queue[0][0] <= n:
                nodetect = self.nodetect
                for ck, tip, idx in cam.due(n):
                    if nodetect is not None and nodetect(n):
                        out.append((CameraMsg, (ck, 0, 0, idx)))
                    else:
                        out.append((CameraMsg, (ck, tip, 255, idx)))
            if k % self.status_every == 0:
                out.append((Status, self._status_values(k)))
        elif cam.queue and cam.queue[0][0] <= n:
            cam.due(n)   # frames completed with nobody to send them to
        self.row = (k, n * self.period, x1, x2, v1, v2, th, f, state, servo.r, on_plan)
        servo.integrate(plant)
        self.n = n + 1
        self.tick_no = (k + 1) & _U32

    def _status_values(self, k: int) -> tuple:
        src = self.status_source() if self.status_source is not None else (0, 0, 0, 0, 0)
        return (k, src[0] & _U32, src[1] & _U32, src[2] & _U32, src[3] & _U32, src[4] & _U32,
                self.late_setpoints & _U32, self.missed_setpoints & _U32,
                self.watchdog_trips & _U16, self.rejected_commands & _U16,
                self.faults_total & _U16, self.plan_fill())

    def counters(self) -> dict:
        """Drive counters for the exit report."""
        return {"ticks": self.n, "state": DriveState(self.state).name,
                "fault_flags": self.fault_flags, "setpoints_applied": self.setpoints_applied,
                "missed_setpoints": self.missed_setpoints,
                "late_setpoints": self.late_setpoints,
                "rejected_commands": self.rejected_commands,
                "watchdog_trips": self.watchdog_trips, "faults_total": self.faults_total,
                "camera_frames": self.camera.frames, "host_last_frame_tick": self.last_rx_tick,
                "plan": {"negotiated": self.plan_on, "depth_ticks": self.plan_depth if self.plan_on else 0,
                         "frames": self.plan.frames, "ticks_on_plan": self.ticks_on_plan,
                         "underruns": self.plan_underruns, "host_silent_trips": self.host_silent_trips,
                         "entries_late": self.plan.entries_late}}

    def profile_report(self) -> dict:
        """The profile, the values of its effects and what they did (exit report)."""
        cfg = self.cfg
        rep: dict = {"name": cfg.profile.name,
                     "effects": [e for e in EFFECTS if cfg.profile.has(e)]}
        if cfg.realistic is not None and rep["effects"]:
            rep["values"] = effect_values(cfg.profile, cfg.realistic)
        if isinstance(self.camera, JitterCamera) and self.camera.delays:
            ds = self.camera.delays
            rep["camera_delay_ticks"] = {"min": min(ds), "max": max(ds)}
        if isinstance(self.plant, FlexPlant) and self.effects.friction:
            rep["base_stuck_at_end"] = self.plant.stuck
        return rep
