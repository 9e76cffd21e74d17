"""The drive: state machine, limits and the per-tick function (its watchdog: :mod:`sim_device.watchdog`).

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
                               Plan, SensorFlag, Sensor, Setpoint, Status, answer_hello, plan_depth)

from .config import SimConfig
from .drive_counts import DriveCounts
from .flexmodel import Effects
from .flexplant import FlexPlant
from .flexservo import FlexServo
from .pd import Servo
from .plan import DrivePlan
from .plant import Plant
from .profile import EFFECTS, effect_values
from .sensor_errors import BiasedAccelerometer, JitterCamera
from .sensors import Accelerometer, Camera, Encoder
from .stop import RING, Estimator, SafeStop
from .targets import Targets
from .truth import TruthRow
from .watchdog import Watchdog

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
_truth_row = tuple.__new__  # TruthRow from a tuple: the tick's row without NamedTuple's call


def plant_and_servo(cfg: SimConfig, effects: Effects):
    """The true plant and the drive's PD servo on it: the paper's pendulum
    (:class:`sim_device.plant.Plant`) unless the profile's effects move the plant
    (then :class:`sim_device.flexplant.FlexPlant` and its fused servo)."""
    d, pc = cfg.drive, cfg.plant
    period = 1.0 / d.tick_rate
    if effects.moves_the_plant():
        plant = FlexPlant(pc.params, effects, period / d.pd_substeps, pc.substeps,
                          pc.small_angle, x1=pc.x1_0, theta=pc.theta_0)
        servo_cls = FlexServo
    else:
        plant = Plant(pc.params, period / d.pd_substeps, pc.substeps, pc.small_angle, x1=pc.x1_0,
                      theta=pc.theta_0)
        servo_cls = Servo
    servo = servo_cls(d.kp, d.kd, d.force_limit, d.pd_substeps, period, d.encoder_resolution)
    servo.reset_reading(plant)
    return plant, servo


def sensors(cfg: SimConfig, effects: Effects, rng: random.Random):
    """The accelerometer and the camera, each with its noise stream drawn from ``rng``
    in a fixed order (a profile's camera jitter takes a stream of its own, drawn last:
    the others stay as they were)."""
    a, c, d = cfg.accelerometer, cfg.camera, cfg.drive
    accel_rng = random.Random(rng.getrandbits(64))
    if effects.bias:
        accel = BiasedAccelerometer(a.noise_std, a.range_g, a.bits, accel_rng, effects.bias)
    else:
        accel = Accelerometer(a.noise_std, a.range_g, a.bits, accel_rng)
    camera_rng = random.Random(rng.getrandbits(64))
    if effects.camera_jitter_ticks:
        camera = JitterCamera(c.rate, d.tick_rate, cfg.camera_delay_ticks, c.noise_std, camera_rng,
                              effects.camera_jitter_ticks, random.Random(rng.getrandbits(64)))
    else:
        camera = Camera(c.rate, d.tick_rate, cfg.camera_delay_ticks, c.noise_std, camera_rng)
    return accel, camera


def hello_template(cfg: SimConfig, tmin: int, tmax: int, accel, camera) -> HelloAck:
    """The drive's HELLO_ACK before a session (its constants, docs/protocol.md §11)."""
    d = cfg.drive
    return HelloAck(
        version_major=PROTOCOL_VERSION.major, version_minor=PROTOCOL_VERSION.minor,
        accepted=0, session=0, device_serial=d.device_serial,
        device_name=d.device_name, tick_rate_hz=d.tick_rate,
        pd_rate_hz=d.tick_rate * d.pd_substeps,
        encoder_nm_per_count=Encoder(d.encoder_resolution).nm_per_count,
        accel_ng_per_lsb=accel.ng_per_lsb, accel_range_mg=accel.range_mg,
        watchdog_ticks=d.watchdog_ticks, force_limit_mn=int(round(d.force_limit * 1000)),
        kp_n_per_m=float(d.kp), kd_ns_per_m=float(d.kd),
        travel_min_counts=tmin, travel_max_counts=tmax,
        camera_rate_mhz=camera.rate_mhz,
        camera_delay_us=int(round(cfg.camera_delay_ticks * 1e6 / d.tick_rate)),
        plan_blocks=d.plan_depth // PLAN_BLOCK)


def _stop_band(d) -> tuple[float, float]:
    """Where the safe stop may bring the base: the travel less the stop margin [m]."""
    lo, hi = d.travel_min + d.stop_margin, d.travel_max - d.stop_margin
    if lo > hi:
        lo = hi = 0.5 * (d.travel_min + d.travel_max)
    return lo, hi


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
    targets : Targets
        The host's SETPOINTs and plan (:mod:`sim_device.targets`).
    watchdog : Watchdog
        Ticks without a target, a silent host (:mod:`sim_device.watchdog`).
    counts : DriveCounts
        Its event counters (STATUS, the exit report).
    row : TruthRow
        Ground truth of the last tick (:mod:`sim_device.truth`).
    """

    def __init__(self, cfg: SimConfig, rng: random.Random | None = None,
                 status_source=None) -> None:
        self.cfg = cfg
        d = cfg.drive
        rng = rng or random.Random(cfg.seed)
        self.period = 1.0 / d.tick_rate
        # the profile's model errors (sim_device/profile.py); ideal: none, and
        # then exactly the classes (and arithmetic) of the paper's model
        effects = Effects.from_profile(cfg.profile, cfg.realistic, d.tick_rate)
        self.plant, self.servo = plant_and_servo(cfg, effects)
        self.res = d.encoder_resolution
        self.accel, self.camera = sensors(cfg, effects, rng)
        self.tmin = int(round(d.travel_min / d.encoder_resolution))
        self.tmax = int(round(d.travel_max / d.encoder_resolution))
        self.status_every = d.status_every
        self.status_source = status_source
        self.nodetect = None   # callable(n) -> bool, set by the clock for fault injection
        self.template = hello_template(cfg, self.tmin, self.tmax, self.accel, self.camera)
        self.counts = DriveCounts()
        self.targets = Targets(self.counts, d.watchdog_ticks, DrivePlan(d.plan_depth, self.tmin, self.tmax))
        self.watchdog = Watchdog(d.watchdog_ticks, max(1, int(round(d.host_silence * d.tick_rate))), d.tick_rate)
        # state machine
        self.n = 0
        self.tick_no = d.start_tick
        self.state = DISABLED
        self.fault_flags = 0
        self.session: int | None = None
        self.session_open = False
        self.suspended = False
        self.new_faults: list[tuple[int, int, str]] = []
        self.just_enabled = False
        # the safe stop (sim_device.stop): encoder history, profile, hold
        self.estimator = Estimator(self.res, self.period, self.servo.count)
        stop_lo, stop_hi = _stop_band(d)
        self.stop = SafeStop(d, self.period, stop_lo, stop_hi, d.kp, d.force_limit)
        self.stop_request: tuple[str, bool] | None = None   # (cause, emergency) until it starts
        self.row: TruthRow | None = None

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
        self.watchdog.heard(self.n, self.tick_no)
        t = type(msg)
        if t is Setpoint:
            if self.state == ENABLED:
                self.targets.setpoint(msg, self.tick_no)
            else:
                self.counts.rejected_commands += 1
        elif t is Plan:
            if self.state != ENABLED or not self.targets.load_plan(msg, self.tick_no):
                self.counts.rejected_commands += 1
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
            self.counts.rejected_commands += 1
        return None

    def _hello(self, msg: Hello) -> HelloAck:
        ack = answer_hello(msg, self.template)
        if ack.accepted:
            self.session = msg.session
            self.session_open = True
            # the lower minor is used: a 1.0 host gets the 1.0 drive (the host's own rule)
            self.targets.new_session(plan_depth(ack, (msg.version_major, msg.version_minor)) > 0)
            if self.state == ENABLED:
                self._begin_stop("HELLO")
        return ack

    def _enable(self, msg: Enable) -> None:
        if not self.session_open or msg.session != self.session:
            self.counts.rejected_commands += 1
            return
        if self.state == ENABLED:
            return
        if self.state != DISABLED or self.fault_flags:
            self.counts.rejected_commands += 1
            return
        self.state = ENABLED
        self.just_enabled = True
        self.targets.arm()
        self.watchdog.missed = 0
        self.watchdog.last_rx_n = self.n

    def _clear_fault(self, msg: ClearFault) -> None:
        if not self.session_open or msg.session != self.session or self.state != FAULT:
            self.counts.rejected_commands += 1
            return
        if self.fault_flags & LIMIT_BIT and not self.tmin <= self.servo.count <= self.tmax:
            self.counts.rejected_commands += 1   # the cause persists
            return
        self.fault_flags = 0
        self.state = DISABLED

    def plan_fill(self) -> int:
        """Ticks after the current one the targets cover without a gap (STATUS.plan_fill)."""
        return self.targets.fill(self.tick_no)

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
        self.counts.faults_total += 1
        if code == FaultCode.WATCHDOG:
            self.counts.watchdog_trips += 1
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
        self.watchdog.missed = 0

    def end_stall(self) -> None:
        """An injected stall is over: the drive's ticks went on while it processed no
        host frame, so both watchdog counts restart (the host was not silent)."""
        self.watchdog.missed = 0
        self.watchdog.last_rx_n = self.n

    def _begin_stop(self, cause: str, emergency: bool = False) -> None:
        """Enter STOPPING; the stop starts in the tick (from that tick's reading)."""
        self.state = STOPPING
        self.stop_request = (cause, emergency)
        self.targets.forget()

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
        cnt = self._read_encoder(n)
        if self.state == ENABLED:
            r_new, flags, on_plan = self._target(k, n)
        else:
            r_new, flags, on_plan = None, 0, 0
        state = self.state
        if state == STOPPING:
            r_new = self._stop_target(n)
            state = self.state
        f = servo.command(r_new, state == ENABLED or state == STOPPING)
        a2, x1, x2, v1, v2 = plant.sample(f)
        raw = self.accel.sample(a2)
        cam = self.camera
        cam.maybe_capture(n, k, x2)
        if servo.sat:
            servo.sat = False
            flags |= F_SAT
        if self.targets.valid:
            flags |= F_VALID
        if self.session_open and not self.suspended:
            self._emit(out, k, n, cnt, raw, state, flags, f)
        elif cam.queue and cam.queue[0][0] <= n:
            cam.due(n)   # frames completed with nobody to send them to
        self.row = _truth_row(TruthRow, (k, n * self.period, x1, x2, v1, v2, plant.th, f, state, servo.r, on_plan))
        servo.integrate(plant)
        self.n = n + 1
        self.tick_no = (k + 1) & _U32

    def _read_encoder(self, n: int) -> int:
        """The encoder at the tick's start [counts], into the stop's history; the travel limit checked."""
        servo = self.servo
        cnt = servo.read_encoder(self.plant)
        self.estimator.ring[n & _RMASK] = cnt
        if self.just_enabled:
            self.just_enabled = False
            servo.hold_at(servo.x1q)
        if (cnt < self.tmin or cnt > self.tmax) and not self.fault_flags & LIMIT_BIT:
            if cnt > self.tmax:
                self.latch(2, f"encoder {cnt} > max {self.tmax}")
            else:
                self.latch(2, f"encoder {cnt} < min {self.tmin}")
        return cnt

    def _target(self, k: int, n: int) -> tuple:
        """ENABLED: tick ``k``'s PD target [m] (``None``: the previous one held), its SENSOR
        flags and ``on_plan``; the watchdog counts, and trips (docs/protocol.md §9)."""
        targets, watchdog = self.targets, self.watchdog
        r_new, flags, on_plan = None, 0, 0
        counts = targets.setpoint_for(k)
        if counts is not None:
            r_new = counts * self.res
            watchdog.missed = 0
        elif (counts := targets.planned(k)) is not None:
            r_new = counts * self.res
            flags, on_plan = F_ON_PLAN, 1
            watchdog.missed = 0
        else:
            self.counts.missed_setpoints += 1
            flags = F_MISSED
            if self.suspended:
                pass
            elif targets.on_plan:
                targets.on_plan = False
                self.counts.plan_underruns += 1
                self.latch(1, "plan ran dry")
            elif watchdog.miss(targets.valid):
                # armed by the first applied setpoint; before it a grace
                # covers the host's round trip (docs/protocol.md §9)
                self.latch(1, f"no setpoint for {watchdog.missed} ticks")
        if targets.plan_on:
            targets.plan.passed()
            if self.state == ENABLED and not self.suspended and watchdog.host_silent(n):
                self.counts.host_silent_trips += 1
                self.latch(1, f"host silent {watchdog.silence_ms(n)} ms")
        return r_new, flags, on_plan

    def _emit(self, out: list, k: int, n: int, cnt: int, raw: int, state: int, flags: int, f: float) -> None:
        """Tick ``k``'s frames in their order: FAULT, SENSOR, CAMERA, STATUS (docs/protocol.md §9)."""
        ff = self.fault_flags
        if self.new_faults:
            for at, code, detail in self.new_faults:
                out.append((Fault, (at, code, ff, detail.encode("ascii", "replace"))))
            self.new_faults.clear()
        targets = self.targets
        out.append((Sensor, (k, cnt, raw, state, flags, ff, targets.applied_tick, targets.for_tick,
                             math.floor(f * 1000.0 + 0.5),
                             math.floor(self.servo.force_mean * 1000.0 + 0.5))))
        cam = self.camera
        if cam.queue and cam.queue[0][0] <= n:
            nodetect = self.nodetect
            for ck, tip, idx in cam.due(n):
                if nodetect is not None and nodetect(n):
                    out.append((CameraMsg, (ck, 0, 0, idx)))
                else:
                    out.append((CameraMsg, (ck, tip, 255, idx)))
        if k % self.status_every == 0:
            out.append((Status, self._status_values(k)))

    def _status_values(self, k: int) -> tuple:
        frames, invalid, crc, unknown, gaps = (self.status_source() if self.status_source is not None
                                               else (0, 0, 0, 0, 0))
        c = self.counts
        return (k, frames & _U32, invalid & _U32, crc & _U32, unknown & _U32, gaps & _U32,
                c.late_setpoints & _U32, c.missed_setpoints & _U32,
                c.watchdog_trips & _U16, c.rejected_commands & _U16,
                c.faults_total & _U16, self.plan_fill())

    def counters(self) -> dict:
        """Drive counters for the exit report."""
        c, targets = self.counts, self.targets
        plan = targets.plan
        return {"ticks": self.n, "state": DriveState(self.state).name,
                "fault_flags": self.fault_flags, "setpoints_applied": c.setpoints_applied,
                "missed_setpoints": c.missed_setpoints,
                "late_setpoints": c.late_setpoints,
                "rejected_commands": c.rejected_commands,
                "watchdog_trips": c.watchdog_trips, "faults_total": c.faults_total,
                "camera_frames": self.camera.frames, "host_last_frame_tick": self.watchdog.last_rx_tick,
                "plan": {"negotiated": targets.plan_on, "depth_ticks": plan.depth if targets.plan_on else 0,
                         "frames": plan.frames, "ticks_on_plan": c.ticks_on_plan,
                         "underruns": c.plan_underruns, "host_silent_trips": c.host_silent_trips,
                         "entries_late": plan.entries_late}}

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
        if isinstance(self.plant, FlexPlant) and self.plant.effects.friction:
            rep["base_stuck_at_end"] = self.plant.stuck
        return rep
