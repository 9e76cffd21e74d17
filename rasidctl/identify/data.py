"""An experiment read from a frame log: what the drive measured and what it was told.

From the frame log (docs/recording.md) of any run, an experiment of
``rasidctl identify`` or a normal one:

* the drive's HELLO_ACK: the units, the PD gains, the tick and PD rates;
* every SENSOR frame of the ENABLED stretch: encoder, accelerometer, the
  force at the sample instant and its mean over the tick, the flags, which
  setpoint the drive applied;
* every CAMERA frame with a detection, by its capture tick;
* every SETPOINT and PLAN frame the host sent.

The PD target of each tick is rebuilt as the drive chose it
(docs/protocol.md §9), from the frames that left whole (a write record's
first byte; a frame the link dropped never reached the drive): a SENSOR
frame whose ``sp_applied_tick`` is its own tick applied a SETPOINT — the
one scheduled for that tick (``apply_tick``; the last written wins, as in
the drive, so the 1.0 bridge's provisional setpoint is replaced by the
closed-loop one that follows it), or an unscheduled one with that
``sp_for_tick``; one flagged ON_PLAN followed the plan's entry for its tick;
one flagged SETPOINT_MISSED held the previous target. A tick whose SENSOR
frame was lost (corruption on the wire) takes the SETPOINT scheduled for it,
or the plan's entry, and its own measurements are left out of the fit. The
stretch ends at the first tick the drive is not ENABLED (its own stop's
targets are not on the wire).

The HELLO_ACK is checked against its documented ranges
(:func:`firmware_protocol.hello_ack_problems`) before any of its constants
is used. A SENSOR frame from before the stretch's first tick (a stale
duplicate) is skipped and counted.

Bounds: the frame log's reader bounds every record (1 MiB); the experiment
holds at most :data:`MAX_TICKS` ticks (100 s at 1 kHz) and as many camera
frames, and :data:`MAX_TARGETS` unscheduled setpoints (later ones are
ignored); the scheduled setpoints and the plan are rings of the drive's plan
depth; beyond, the rest of the recording is ignored and the notes say so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_protocol import (PLAN_ENTRIES, Camera, HelloAck, Plan, Sensor, Setpoint, hello_ack_problems, plan_depth,
                               tick_delta)
from firmware_protocol.codes import DriveState, PlanFlag, SensorFlag
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.tick_model import DriveLoop
from rasidctl.runtime.recorders import open_frame_log
from rasidctl.runtime.records import DriveAnnounced, FrameLogError, PlanWritten, Read, SetpointsWritten
from rasidctl.runtime.units import DeviceUnits
from rasidctl.tick.schedule import TargetSchedule

#: Most ticks an experiment holds (100 s at 1 kHz; an identification experiment is 17 s).
MAX_TICKS = 100_000
#: Most unscheduled setpoints remembered (a bounded map; later ones are ignored).
MAX_TARGETS = 2 * MAX_TICKS
#: Most ticks a setpoint is scheduled ahead of the sample it answers (runtime.setpoint_lead's bound).
MAX_LEAD = 64


@dataclass
class Experiment:
    """One experiment, in SI units, index ``i`` = tick ``first_tick + i``.

    Attributes
    ----------
    source : str
    drive : DriveLoop
    force_limit : float
        [N].
    encoder_resolution : float
        [m].
    encoder, accel, force, force_mean : ndarray
        [m], [m/s²], [N], [N]; NaN where the SENSOR frame was lost.
    target : ndarray
        The PD target of interval ``(i, i+1]`` [m].
    target_before : float
        The target held before tick 0 [m].
    saturated : ndarray of bool
        The drive's force clamp acted in the interval.
    camera_index : ndarray of int
        Capture ticks (as indices) of the detected camera frames.
    camera_tip : ndarray
        Their tip positions [m].
    truncated : bool
        The recording held more than :data:`MAX_TICKS`, or ended mid-record.
    lost_frames : int
        SENSOR frames missing inside the stretch.
    accel_clipped : int
        Accelerometer samples at its full scale (left out: NaN in ``accel``).
    notes : list of str
        What the reader noticed (skipped frames, a truncated recording).
    """

    source: str
    drive: DriveLoop
    force_limit: float
    encoder_resolution: float
    first_tick: int
    encoder: np.ndarray
    accel: np.ndarray
    force: np.ndarray
    force_mean: np.ndarray
    target: np.ndarray
    target_before: float
    saturated: np.ndarray
    camera_index: np.ndarray
    camera_tip: np.ndarray
    truncated: bool = False
    lost_frames: int = 0
    accel_clipped: int = 0
    notes: list = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.encoder.size)

    @property
    def duration(self) -> float:
        return len(self) * self.drive.period

    def window(self, start: int, stop: int) -> "Experiment":
        """The ticks ``start … stop−1`` as an experiment of their own (for a held-out part)."""
        keep = (self.camera_index >= start) & (self.camera_index < stop)
        return Experiment(
            source=f"{self.source} [ticks {start}…{stop - 1}]", drive=self.drive, force_limit=self.force_limit,
            encoder_resolution=self.encoder_resolution, first_tick=self.first_tick + start,
            encoder=self.encoder[start:stop], accel=self.accel[start:stop], force=self.force[start:stop],
            force_mean=self.force_mean[start:stop], target=self.target[start:stop],
            target_before=float(self.target[start - 1]) if start > 0 else self.target_before,
            saturated=self.saturated[start:stop], camera_index=self.camera_index[keep] - start,
            camera_tip=self.camera_tip[keep], truncated=self.truncated,
            lost_frames=int(np.sum(np.isnan(self.encoder[start:stop]))),
            accel_clipped=int(np.sum(np.isnan(self.accel[start:stop]) & ~np.isnan(self.encoder[start:stop]))),
            notes=list(self.notes))


class _Reading:
    """The records of one recording turned into an experiment's samples, in one pass.

    The PD target the drive applied is rebuilt as the drive chooses it
    (docs/protocol.md §9), from two :class:`rasidctl.tick.schedule.TargetSchedule`
    rings, the host's own model of the drive's buffer: the SETPOINTs scheduled
    by tick (the last written wins, as in the drive) and the plan's entries; a
    PLAN with REPLACE drops both from its first tick on, as the drive does.
    Each SENSOR frame takes its candidates when it arrives (everything the
    drive could have applied at its tick was written before it), and a tick
    whose frame was lost takes its own when the next one arrives. Ticks are
    counted from the first ENABLED SENSOR frame (``first``).
    """

    def __init__(self, where: str) -> None:
        self.where = where
        self.ack: HelloAck | None = None
        self.sensors: dict = {}  # offset -> SENSOR frame (a duplicate replaces: the last one stands)
        self.candidates: dict = {}  # offset -> (scheduled, unscheduled, plan) counts or None, at arrival
        self.lost: dict = {}  # offset of a missing frame -> (scheduled, plan)
        self.cameras: list = []
        self.unscheduled: dict = {}  # for_tick -> counts (apply_tick 0)
        self.scheduled: TargetSchedule | None = None
        self.plan: TargetSchedule | None = None
        self.first: int | None = None
        self.seen = -1  # the highest offset a frame (or its loss) has been taken for
        self.ended = self.truncated = False
        self.stale = 0

    def take(self, record) -> None:
        kind = type(record)
        if kind is DriveAnnounced:
            problems = hello_ack_problems(record.ack)
            if problems:
                raise FrameLogError(f"{self.where}: the drive's HELLO_ACK breaks its documented ranges: "
                                    + "; ".join(problems[:3]))
            self.ack = record.ack
            horizon = plan_depth(record.ack) + 2 * PLAN_ENTRIES + MAX_LEAD
            self.scheduled, self.plan = TargetSchedule(horizon), TargetSchedule(horizon)
        elif (kind is SetpointsWritten or kind is PlanWritten) and self.first is not None:
            for values in record.values[:record.written]:  # the frames that left whole reached the drive
                (self._setpoint if kind is SetpointsWritten else self._plan)(values)
        elif kind is Read and not self.ended:
            for frame in record.frames:
                message = type(frame.message)
                if message is Sensor:
                    self._sensor(frame.message)
                    if self.ended:
                        return
                elif message is Camera:
                    self._camera(frame.message)

    def _offset(self, tick: int) -> int:
        return tick_delta(tick, self.first)

    def _setpoint(self, values: tuple) -> None:
        m = Setpoint.from_wire_values(values)
        if m.apply_tick:
            self.scheduled.put(self._offset(m.apply_tick), m.position_counts)
        elif m.for_tick in self.unscheduled or len(self.unscheduled) < MAX_TARGETS:
            self.unscheduled[m.for_tick] = m.position_counts

    def _plan(self, values: tuple) -> None:
        m = Plan.from_wire_values(values)
        first = self._offset(m.first_tick)
        if m.flags & PlanFlag.REPLACE:  # (bounded by the rings' size)
            self.plan.forget(first, first + MAX_TICKS)
            self.scheduled.forget(first, first + MAX_TICKS)
        for j, counts in enumerate(m.targets()):
            self.plan.put(first + j, counts)

    def _sensor(self, m: Sensor) -> None:
        if m.state != DriveState.ENABLED:
            self.ended = self.first is not None  # the stretch ends at the first tick the drive is not ENABLED
            return
        if self.first is None:
            if self.ack is None:
                return  # (no HELLO_ACK before it: refused at the end)
            self.first = m.tick
        offset = self._offset(m.tick)
        if offset < 0:  # before the first tick: a stale duplicate
            self.stale += 1
            return
        if offset >= MAX_TICKS:
            self.truncated = self.ended = True
            return
        for lost in range(self.seen + 1, offset):  # the frames that never came (each offset once)
            self.lost[lost] = (self.scheduled.get(lost, None), self.plan.get(lost, None))
        self.seen = max(self.seen, offset)
        self.lost.pop(offset, None)
        self.sensors[offset] = m
        self.candidates[offset] = (self.scheduled.get(offset, None), self.unscheduled.get(m.sp_for_tick),
                                   self.plan.get(offset, None))

    def _camera(self, m: Camera) -> None:
        if m.quality > 0 and self.first is not None and len(self.cameras) < MAX_TICKS:
            self.cameras.append(m)


def read_experiment(path: str | Path) -> Experiment:
    """Read the experiment of a recording (its CSV, or the frame log itself).

    Raises
    ------
    rasidctl.runtime.records.FrameLogError
        (exit 2) No frame log, or a malformed one.
    IdentifyError
        (exit 4) No HELLO_ACK, no ENABLED stretch, or a stretch whose
        targets cannot be rebuilt.
    """
    log = open_frame_log(Path(path))  # a missing or malformed file: FrameLogError (exit 2)
    reading = _Reading(str(log.path))
    with log:
        for record in log.records():
            reading.take(record)
        reading.truncated = reading.truncated or log.truncated
    if reading.ack is None:
        raise IdentifyError(f"{reading.where}: no HELLO_ACK: not the frame log of a run")
    if not reading.sensors:
        raise IdentifyError(f"{reading.where}: the drive was never ENABLED in this recording: nothing to fit")
    return _experiment(str(path), reading)


def _targets(reading: _Reading, n: int, res: float) -> tuple:
    """The PD target of every tick [m] (the drive's choice), the target before tick 0, and how many
    ticks had none that the recording shows (held)."""
    target = np.full(n, np.nan)
    sensors = reading.sensors
    for offset, m in sensors.items():
        scheduled, unscheduled, planned = reading.candidates[offset]
        if m.flags & SensorFlag.SETPOINT_VALID and m.sp_applied_tick == m.tick:
            counts = scheduled if scheduled is not None else unscheduled
            if counts is not None:
                target[offset] = counts * res
        elif m.flags & SensorFlag.ON_PLAN and planned is not None:
            target[offset] = planned * res
    target_before = sensors[0].encoder_counts * res  # ENABLE holds the position it finds
    previous = target_before
    unknown = 0
    for offset in range(n):
        m = sensors.get(offset)
        if np.isnan(target[offset]):
            scheduled, planned = reading.lost.get(offset, (None, None))
            if m is not None and m.flags & SensorFlag.SETPOINT_MISSED:
                target[offset] = previous  # the drive held its target
            elif m is None and scheduled is not None:
                target[offset] = scheduled * res
            elif m is None and planned is not None:
                target[offset] = planned * res
            elif m is not None and not m.flags & SensorFlag.SETPOINT_VALID:
                target[offset] = previous  # before the first setpoint: the hold of ENABLE
            else:
                unknown += 1
                target[offset] = previous
        previous = target[offset]
    return target, target_before, unknown


def _experiment(source: str, reading: _Reading) -> Experiment:
    """The samples in SI units, the targets, the camera frames and the notes."""
    ack, sensors, first = reading.ack, reading.sensors, reading.first
    units = DeviceUnits.from_hello_ack(ack)
    n = max(sensors) + 1
    res = units.metres_per_count
    encoder, accel, force, force_mean = (np.full(n, np.nan) for _ in range(4))
    saturated = np.zeros(n, dtype=bool)
    clip = units.limits.accel_clip  # the host's own rule (firmware_protocol.SensorLimits)
    clipped = 0
    for offset, m in sensors.items():
        encoder[offset] = m.encoder_counts * res
        if abs(m.accel_raw) >= clip:
            clipped += 1  # at the accelerometer's full scale: not a measurement of the acceleration
        else:
            accel[offset] = m.accel_raw * units.accel_per_lsb
        force[offset] = m.force_mn * 1e-3
        force_mean[offset] = m.force_mean_mn * 1e-3
        saturated[offset] = bool(m.flags & SensorFlag.FORCE_SATURATED)
    target, target_before, unknown = _targets(reading, n, res)
    if unknown > 0.01 * n:
        raise IdentifyError(f"{reading.where}: the PD target of {unknown} of {n} ticks cannot be rebuilt from the "
                            "recording (setpoints missing from the frame log)")
    cam_index, cam_tip = [], []
    for c in reading.cameras:
        offset = tick_delta(c.capture_tick, first)
        if 0 <= offset < n:
            cam_index.append(offset)
            cam_tip.append(c.tip_um * 1e-6)
    drive = DriveLoop(kp=float(ack.kp_n_per_m), kd=float(ack.kd_ns_per_m), period=1.0 / ack.tick_rate_hz,
                      substeps=ack.pd_rate_hz // ack.tick_rate_hz)
    notes = []
    if unknown:
        notes.append(f"{unknown} tick(s) with an unknown target (held)")
    if reading.stale:
        notes.append(f"{reading.stale} SENSOR frame(s) from before the experiment's first tick skipped")
    if reading.truncated:
        notes.append(f"the recording goes on beyond what was read ({n} ticks; at most {MAX_TICKS}, or it ends "
                     "mid-record): the rest is not in the fit")
    return Experiment(source=source, drive=drive, force_limit=units.force_limit, encoder_resolution=res,
                      first_tick=first, encoder=encoder, accel=accel, force=force, force_mean=force_mean,
                      target=target, target_before=target_before, saturated=saturated,
                      camera_index=np.array(cam_index, dtype=int), camera_tip=np.array(cam_tip),
                      truncated=reading.truncated, lost_frames=n - len(sensors), accel_clipped=clipped, notes=notes)
