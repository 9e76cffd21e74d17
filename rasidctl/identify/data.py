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
frames, and :data:`MAX_TARGETS` setpoints and plan entries (later ones are
ignored); beyond, the rest of the recording is ignored and the notes say so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_protocol import Camera, HelloAck, Plan, Sensor, Setpoint, hello_ack_problems, tick_delta
from firmware_protocol.codes import DriveState, SensorFlag
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.tick_model import DriveLoop
from rasidctl.runtime.framelog import FrameLogError, parse_frames, t_rx_of
from rasidctl.runtime.recorders import open_frame_log
from rasidctl.runtime.units import DeviceUnits

#: Most ticks an experiment holds (100 s at 1 kHz; an identification experiment is 17 s).
MAX_TICKS = 100_000
#: Most setpoint and plan targets remembered each (a bounded map; later ones are ignored).
MAX_TARGETS = 2 * MAX_TICKS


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


def read_experiment(path: str | Path) -> Experiment:
    """Read the experiment of a recording (its CSV, or the frame log itself).

    Raises
    ------
    rasidctl.runtime.framelog.FrameLogError
        (exit 2) No frame log, or a malformed one.
    IdentifyError
        (exit 4) No HELLO_ACK, no ENABLED stretch, or a stretch whose
        targets cannot be rebuilt.
    """
    path = Path(path)
    log = open_frame_log(path)  # a missing or malformed file: FrameLogError (exit 2)
    where = str(log.path)
    ack = None
    sensors: dict = {}
    cameras: list = []
    scheduled: dict = {}  # apply_tick -> counts (the last written wins, as in the drive)
    unscheduled: dict = {}  # for_tick -> counts (apply_tick 0)
    plans: dict = {}
    first = None
    ended = False
    truncated = False
    stale = 0
    with log:
        for index, (kind, payload) in enumerate(log.records(), 1):
            at = f"{where}: record {index}"
            if kind == "A":
                messages = [f.message for f in parse_frames(payload, at)]
                if len(messages) == 1 and isinstance(messages[0], HelloAck):
                    ack = messages[0]
                    problems = hello_ack_problems(ack)
                    if problems:
                        raise FrameLogError(f"{at}: the drive's HELLO_ACK breaks its documented ranges: "
                                            + "; ".join(problems[:3]))
            elif kind in ("P", "L") and payload:
                for frame in parse_frames(payload[1:], at)[:payload[0]]:  # the frames that left whole
                    m = frame.message
                    if isinstance(m, Setpoint):
                        table, key = (scheduled, m.apply_tick) if m.apply_tick else (unscheduled, m.for_tick)
                        if key in table or len(table) < MAX_TARGETS:
                            table[key] = m.position_counts
                    elif isinstance(m, Plan):
                        # (a REPLACE needs no deletion here: a tick the drive followed on
                        # the plan has the entry of the last PLAN that covered it)
                        for j, counts in enumerate(m.targets()):
                            tick = (m.first_tick + j) & 0xFFFFFFFF
                            if tick in plans or len(plans) < MAX_TARGETS:
                                plans[tick] = counts
            elif kind == "R" and not ended:
                _, body = t_rx_of(payload, at)
                for frame in parse_frames(body, at):
                    m = frame.message
                    if isinstance(m, Sensor):
                        if m.state != DriveState.ENABLED:
                            if first is not None:
                                ended = True
                                break
                            continue
                        if first is None:
                            first = m.tick
                        offset = tick_delta(m.tick, first)
                        if offset < 0:  # before the first tick: a stale duplicate
                            stale += 1
                            continue
                        if offset >= MAX_TICKS:
                            truncated = ended = True
                            break
                        sensors[offset] = m
                    elif isinstance(m, Camera) and m.quality > 0 and first is not None and len(cameras) < MAX_TICKS:
                        cameras.append(m)
        truncated = truncated or log.truncated
    if ack is None:
        raise IdentifyError(f"{where}: no HELLO_ACK: not the frame log of a run")
    if not sensors:
        raise IdentifyError(f"{where}: the drive was never ENABLED in this recording: nothing to fit")
    units = DeviceUnits.from_hello_ack(ack)
    n = max(sensors) + 1
    res = units.metres_per_count
    encoder = np.full(n, np.nan)
    accel = np.full(n, np.nan)
    force = np.full(n, np.nan)
    force_mean = np.full(n, np.nan)
    saturated = np.zeros(n, dtype=bool)
    target = np.full(n, np.nan)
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
        if m.flags & SensorFlag.SETPOINT_VALID and m.sp_applied_tick == m.tick:
            counts = scheduled.get(m.tick)
            if counts is None:
                counts = unscheduled.get(m.sp_for_tick)
            if counts is not None:
                target[offset] = counts * res
        elif m.flags & SensorFlag.ON_PLAN:
            planned = plans.get(m.tick)
            if planned is not None:
                target[offset] = planned * res
    first_sensor = sensors[0]
    target_before = first_sensor.encoder_counts * res  # ENABLE holds the position it finds
    previous = target_before
    unknown = 0
    for offset in range(n):
        m = sensors.get(offset)
        if np.isnan(target[offset]):
            tick = (first + offset) & 0xFFFFFFFF
            if m is not None and m.flags & SensorFlag.SETPOINT_MISSED:
                target[offset] = previous  # the drive held its target
            elif m is None and tick in scheduled:
                target[offset] = scheduled[tick] * res
            elif m is None and tick in plans:
                target[offset] = plans[tick] * res
            elif m is not None and not m.flags & SensorFlag.SETPOINT_VALID:
                target[offset] = previous  # before the first setpoint: the hold of ENABLE
            else:
                unknown += 1
                target[offset] = previous
        previous = target[offset]
    if unknown > 0.01 * n:
        raise IdentifyError(f"{where}: the PD target of {unknown} of {n} ticks cannot be rebuilt from the "
                            "recording (setpoints missing from the frame log)")
    cam_index = []
    cam_tip = []
    for c in cameras:
        offset = tick_delta(c.capture_tick, first)
        if 0 <= offset < n:
            cam_index.append(offset)
            cam_tip.append(c.tip_um * 1e-6)
    drive = DriveLoop(kp=float(ack.kp_n_per_m), kd=float(ack.kd_ns_per_m), period=1.0 / ack.tick_rate_hz,
                      substeps=ack.pd_rate_hz // ack.tick_rate_hz)
    notes = []
    if unknown:
        notes.append(f"{unknown} tick(s) with an unknown target (held)")
    if stale:
        notes.append(f"{stale} SENSOR frame(s) from before the experiment's first tick skipped")
    if truncated:
        notes.append(f"the recording goes on beyond what was read ({n} ticks; at most {MAX_TICKS}, or it ends "
                     "mid-record): the rest is not in the fit")
    return Experiment(source=str(path), drive=drive, force_limit=units.force_limit, encoder_resolution=res,
                      first_tick=first, encoder=encoder, accel=accel, force=force, force_mean=force_mean,
                      target=target, target_before=target_before, saturated=saturated,
                      camera_index=np.array(cam_index, dtype=int), camera_tip=np.array(cam_tip),
                      truncated=truncated, lost_frames=n - len(sensors), accel_clipped=clipped, notes=notes)
