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
(docs/protocol.md §9): a SENSOR frame whose ``sp_applied_tick`` is its own
tick applied the SETPOINT ``sp_for_tick`` names; one flagged ON_PLAN
followed the plan's entry for its tick; one flagged SETPOINT_MISSED held
the previous target. A tick whose SENSOR frame was lost (corruption on the
wire) takes the SETPOINT at the run's usual lead, or the plan's entry, and
its own measurements are left out of the fit. The stretch ends at the first
tick the drive is not ENABLED (its own stop's targets are not on the wire).

Bounds: the frame log's reader bounds every record (1 MiB); the experiment
holds at most :data:`MAX_TICKS` ticks (10 minutes at 1 kHz, the longest
trajectory) — beyond, the rest is ignored and :attr:`Experiment.truncated`
says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_protocol import Camera, HelloAck, Plan, Sensor, Setpoint
from firmware_protocol.codes import DriveState, SensorFlag
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.tick_model import DriveLoop
from rasidctl.runtime.framelog import FrameLogReader, frames_path_for, parse_frames, t_rx_of
from rasidctl.runtime.units import DeviceUnits

#: Most ticks an experiment holds (the longest trajectory, 600 s at 1 kHz).
MAX_TICKS = 600_000
#: Most distinct setpoint/plan targets remembered (a bounded map; oldest dropped first).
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
            lost_frames=int(np.sum(np.isnan(self.encoder[start:stop]))))


def _tick_offset(tick: int, first: int) -> int:
    return (tick - first) & 0xFFFFFFFF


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
    frames_path = path if path.suffix == ".frames" else frames_path_for(path)
    where = str(frames_path)
    ack = None
    sensors: dict = {}
    cameras: list = []
    setpoints: dict = {}
    plans: dict = {}
    first = None
    ended = False
    truncated = False
    with FrameLogReader(frames_path) as log:  # a missing or malformed file: FrameLogError (exit 2)
        for index, (kind, payload) in enumerate(log.records(), 1):
            at = f"{where}: record {index}"
            if kind == "A":
                messages = [f.message for f in parse_frames(payload, at)]
                if len(messages) == 1 and isinstance(messages[0], HelloAck):
                    ack = messages[0]
            elif kind in ("P", "L") and payload:
                for frame in parse_frames(payload[1:], at):
                    m = frame.message
                    if isinstance(m, Setpoint):
                        if len(setpoints) < MAX_TARGETS:
                            setpoints[m.for_tick] = (m.position_counts, m.apply_tick)
                    elif isinstance(m, Plan):
                        # (a REPLACE needs no deletion here: a tick the drive followed on
                        # the plan has the entry of the last PLAN that covered it)
                        for j, counts in enumerate(m.targets()):
                            if len(plans) < MAX_TARGETS:
                                plans[(m.first_tick + j) & 0xFFFFFFFF] = counts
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
                        offset = _tick_offset(m.tick, first)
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
    leads = {}
    for offset, m in sensors.items():
        encoder[offset] = m.encoder_counts * res
        accel[offset] = m.accel_raw * units.accel_per_lsb
        force[offset] = m.force_mn * 1e-3
        force_mean[offset] = m.force_mean_mn * 1e-3
        saturated[offset] = bool(m.flags & SensorFlag.FORCE_SATURATED)
        if m.flags & SensorFlag.SETPOINT_VALID and m.sp_applied_tick == m.tick:
            sp = setpoints.get(m.sp_for_tick)
            if sp is not None:
                target[offset] = sp[0] * res
                lead = _tick_offset(m.tick, m.sp_for_tick)
                leads[lead] = leads.get(lead, 0) + 1
        elif m.flags & SensorFlag.ON_PLAN:
            planned = plans.get(m.tick)
            if planned is not None:
                target[offset] = planned * res
    lead = max(leads, key=leads.get) if leads else None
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
            elif m is None and lead is not None and ((tick - lead) & 0xFFFFFFFF) in setpoints:
                target[offset] = setpoints[(tick - lead) & 0xFFFFFFFF][0] * res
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
        offset = _tick_offset(c.capture_tick, first)
        if offset < n:
            cam_index.append(offset)
            cam_tip.append(c.tip_um * 1e-6)
    drive = DriveLoop(kp=float(ack.kp_n_per_m), kd=float(ack.kd_ns_per_m), period=1.0 / ack.tick_rate_hz,
                      substeps=ack.pd_rate_hz // ack.tick_rate_hz)
    notes = []
    if unknown:
        notes.append(f"{unknown} tick(s) with an unknown target (held)")
    return Experiment(source=str(path), drive=drive, force_limit=units.force_limit, encoder_resolution=res,
                      first_tick=first, encoder=encoder, accel=accel, force=force, force_mean=force_mean,
                      target=target, target_before=target_before, saturated=saturated,
                      camera_index=np.array(cam_index, dtype=int), camera_tip=np.array(cam_tip),
                      truncated=truncated, lost_frames=n - len(sensors), notes=notes)
