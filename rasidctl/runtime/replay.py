"""``rasidctl replay``: a daemon run's raw inputs, run again offline through the same loop.

The frame log (:mod:`rasidctl.runtime.framelog`) holds everything that
reached :class:`rasidctl.runtime.loop.ControlLoop`: every read's frames as
decoded, in arrival order, the start frames, stop requests and the trips
that came from outside the frames, and every write's setpoints with how many
left whole. Replaying feeds them, in order, to a new ``ControlLoop`` built
from the recorded configuration (its :class:`rasidctl.tick.pipeline.TickPipeline`
is the one the simulation runs), with a link that returns each write's
recorded outcome. Each setpoint it offers is compared with the recorded one
at the same place: with the recorded law and configuration the difference
is 0 exactly, the proof that the loop is a pure function of its inputs.

With another law or design (``--controller``, design flags) the replay shows
what that controller would have commanded on the same field data. That is
open loop: the plant did not see those commands, so the data do not answer
them, and the result says so (``open_loop``).
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field
from pathlib import Path

import json

import numpy as np
from firmware_protocol import HelloAck, Plan, Sensor, Setpoint, plan_depth

from rasidctl.config import Config, load_config
from rasidctl.estimator import build_estimator
from rasidctl.method.laws import build_law
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.framelog import FrameLogError, parse_frames, t_rx_of
from rasidctl.runtime.loop import ControlLoop
from rasidctl.runtime.phases import Phase
from rasidctl.runtime.recorders import open_frame_log
from rasidctl.runtime.units import DeviceUnits
from rasidctl.scores import tip_scores
from rasidctl.method.trajectory import resolve
from rasidctl.tick.row import TickRow


@dataclass
class SetpointComparison:
    """The replay's setpoints against the recorded ones, write by write."""

    compared: int = 0  # SETPOINT frames compared
    differing: int = 0  # of which differ in any field
    max_position_counts: int = 0
    max_force_mn: int = 0
    misplaced: int = 0  # frames for another tick than the recorded one
    extra_writes: int = 0  # writes the replay made where the run made none
    missing_writes: int = 0  # writes of the run the replay did not make
    plans_compared: int = 0  # PLAN writes compared (protocol 1.1)
    plans_differing: int = 0
    first_difference: str | None = None

    def compare(self, offered: tuple, recorded: list) -> None:
        for index in range(max(len(offered), len(recorded))):
            if index >= len(offered) or index >= len(recorded):
                self.differing += 1
                self._note(f"write of {len(offered)} setpoints where the run wrote {len(recorded)}")
                continue
            for_tick, counts, force_mn, apply_tick = offered[index]
            rec = recorded[index]
            self.compared += 1
            if (for_tick, apply_tick) != (rec.for_tick, rec.apply_tick):
                self.misplaced += 1
                self.differing += 1
                self._note(f"a setpoint for tick {apply_tick} (from {for_tick}) where the run sent one for "
                           f"{rec.apply_tick} (from {rec.for_tick})")
                continue
            dp, df = abs(counts - rec.position_counts), abs(force_mn - rec.force_ff_mn)
            if dp or df:
                self.differing += 1
                self._note(f"tick {apply_tick}: {counts} counts / {force_mn} mN where the run sent "
                           f"{rec.position_counts} / {rec.force_ff_mn}")
            self.max_position_counts = max(self.max_position_counts, dp)
            self.max_force_mn = max(self.max_force_mn, df)

    def compare_plans(self, offered: tuple, recorded: list) -> None:
        """A write of PLAN frames against the run's (equal, or one difference counted)."""
        offered = [Plan.from_wire_values(v) for v in offered]
        self.plans_compared += 1
        if offered != recorded:
            self.plans_differing += 1
            self._note(f"a plan write of {len(offered)} frame(s) from tick {offered[0].first_tick if offered else '-'} "
                       f"where the run wrote {[type(m).__name__ for m in recorded]}")

    def _note(self, text: str) -> None:
        if self.first_difference is None:
            self.first_difference = text


class ReplayLink:
    """Stands in for :class:`rasidctl.runtime.link.SerialLink`: takes the loop's writes
    and answers each with the recorded outcome (how many frames left whole)."""

    lost_reason = None

    def __init__(self, comparison: SetpointComparison) -> None:
        self.comparison = comparison
        self.recorded: list = []  # (written, [Setpoint]) of the read being replayed, in order

    def send_values(self, cls, *values) -> int:
        if cls is not Setpoint and cls is not Plan:  # pragma: no cover - the loop writes nothing else
            raise TypeError(f"the loop wrote a {cls.__name__}")
        if not self.recorded:
            self.comparison.extra_writes += 1
            what = f"tick {values[0][3]}" if cls is Setpoint else f"a plan from tick {values[0][0]}"
            self.comparison._note(f"a write for {what} the run did not make")
            return len(values)
        written, frames = self.recorded.pop(0)
        if frames and type(frames[0]) is not cls:
            self.comparison.differing += 1
            self.comparison._note(f"a {cls.NAME} write where the run wrote {type(frames[0]).NAME}")
            return min(written, len(values))
        if cls is Plan:
            self.comparison.compare_plans(values, frames)
        else:
            self.comparison.compare(values, frames)
        return min(written, len(values))

    def stats(self) -> dict:
        return {}


@dataclass
class ReplayResult:
    """What a replay found (``as_dict`` is the ``--json`` output)."""

    recording: str
    controller: str
    open_loop: bool
    comparison: SetpointComparison
    metres_per_count: float
    ticks: int = 0
    reads: int = 0
    exit_reason: str = ""
    truncated: bool = False
    scores: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        c = self.comparison
        return {
            "recording": self.recording, "controller": self.controller, "open_loop": self.open_loop,
            "reads": self.reads, "ticks": self.ticks, "exit_reason": self.exit_reason,
            "setpoints_compared": c.compared, "setpoints_differing": c.differing,
            "max_setpoint_diff_um": round(1e6 * c.max_position_counts * self.metres_per_count, 6),
            "max_force_diff_N": round(1e-3 * c.max_force_mn, 6),
            "misplaced_setpoints": c.misplaced, "extra_writes": c.extra_writes,
            "missing_writes": c.missing_writes, "plans_compared": c.plans_compared,
            "plans_differing": c.plans_differing, "first_difference": c.first_difference,
            "truncated": self.truncated, "scored_on": "estimate", **self.scores,
        }


def recorded_config(meta: dict, where: str) -> Config:
    """The run's effective configuration, as recorded (validated like any file)."""
    document = meta.get("config")
    if not isinstance(document, dict):
        raise FrameLogError(f"{where}: the metadata holds no configuration")
    return load_config(overrides=[(f"{where} (recorded configuration)", document)])


def replay(path: str | Path, controller: str | None = None, config: Config | None = None) -> ReplayResult:
    """Run a frame log's inputs through a new control loop.

    Parameters
    ----------
    path : str or Path
        The frame log (``<recording>.frames``) or an MCAP recording (``.mcap``).
    controller : str, optional
        Another law (default: the recorded one).
    config : Config, optional
        Another configuration (default: the recorded one).
    """
    where = str(path)
    with open_frame_log(path) as log:
        meta = log.meta
        recorded_law = meta.get("controller")
        if not isinstance(recorded_law, str):
            raise FrameLogError(f"{where}: the metadata names no controller")
        run_config = recorded_config(meta, where)
        config = run_config if config is None else config
        controller = recorded_law if controller is None else controller
        open_loop = controller != recorded_law or config != run_config
        trajectory_name, cycles = meta.get("trajectory"), meta.get("cycles")
        if not isinstance(trajectory_name, str) or not (cycles is None or isinstance(cycles, int)):
            raise FrameLogError(f"{where}: the metadata's trajectory or cycles is malformed")
        law = build_law(config, controller, resolve(trajectory_name, config, cycles=cycles))
        comparison = SetpointComparison()
        link = ReplayLink(comparison)
        errors = array("d")

        def row(values: TickRow) -> None:
            if values.scored:  # a scored tick: the estimated tip against the reference
                errors.append(values.x2 - values.x_d)

        loop = None
        units = None
        start = None
        pending = None  # the read waiting for its writes' records
        records = log.records()
        result = ReplayResult(where, controller, open_loop, comparison, 0.0)

        def feed(read) -> None:
            t_rx, frames = read
            if not loop.started:
                if start is None:
                    raise FrameLogError(f"{where}: a read before the start record")
                loop.start(start[0], start[1])
            loop.on_frames(frames, t_rx)
            comparison.missing_writes += len(link.recorded)
            if link.recorded:
                comparison._note(f"{len(link.recorded)} write(s) of the run the replay did not make")
            link.recorded = []
            result.reads += 1

        for index, (kind, payload) in enumerate(records, 1):
            at = f"{where}: record {index}"
            if kind == "P" or kind == "L":
                if pending is None or not payload:
                    raise FrameLogError(f"{at}: a {'setpoint' if kind == 'P' else 'plan'} record without its read")
                link.recorded.append((payload[0], [f.message for f in parse_frames(payload[1:], at)]))
                continue
            if pending is not None:
                feed(pending)
                pending = None
            if kind == "A":
                frames = parse_frames(payload, at)
                if len(frames) != 1 or not isinstance(frames[0].message, HelloAck):
                    raise FrameLogError(f"{at}: expected the drive's HELLO_ACK")
                units = DeviceUnits.from_hello_ack(frames[0].message)
                result.metres_per_count = units.metres_per_count
                estimator = build_estimator(config)
                loop = ControlLoop(config, law, estimator, units, link, row,
                                   plan_depth=plan_depth(frames[0].message))
            elif loop is None:
                raise FrameLogError(f"{at}: a {kind!r} record before the drive's HELLO_ACK")
            elif kind == "S":
                messages = [f.message for f in parse_frames(payload, at)]
                if not 1 <= len(messages) <= 2 or not all(isinstance(m, Sensor) for m in messages):
                    raise FrameLogError(f"{at}: the start record holds {len(messages)} frames, not 1 or 2 SENSOR")
                start = (messages[0], messages[1] if len(messages) == 2 else None)
            elif kind == "R":
                t_rx, body = t_rx_of(payload, at)
                pending = (t_rx, parse_frames(body, at))
            elif kind == "Q":
                loop.request_stop(payload.decode("utf-8", "replace")[:200])
            elif kind == "X":
                cause, code, detail = _external_trip(payload, at)
                loop.trip_now(RuntimeStop(cause, code, detail), can_command=False)
        result.truncated = log.truncated
        if pending is not None and not log.truncated:
            feed(pending)  # (cut short, the last read's writes are unknown: it is not replayed)
    if loop is None or not loop.started:
        raise FrameLogError(f"{where}: the run never started (no HELLO_ACK and start records)")
    result.ticks = loop.ticks
    result.exit_reason = (f"{loop.trip.cause}: {loop.trip.detail}" if loop.trip is not None
                          else f"stopped by {loop.stop_reason}" if loop.stop_reason is not None
                          else "trajectory complete" if loop.phase is Phase.DONE else "the recording ends")
    if errors:
        result.scores = {**tip_scores(np.frombuffer(errors, dtype=float)), "scored_ticks": len(errors)}
    return result


def _external_trip(payload: bytes, where: str) -> tuple:
    try:
        value = json.loads(payload)
        cause, code, detail = value["cause"], int(value["code"]), value["detail"]
    except (ValueError, KeyError, TypeError):
        raise FrameLogError(f"{where}: a malformed trip record") from None
    if not (isinstance(cause, str) and isinstance(detail, str) and 0 <= code < 256):
        raise FrameLogError(f"{where}: a malformed trip record")
    return cause[:80], code, detail[:500]

