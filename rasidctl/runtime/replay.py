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

import numpy as np
from firmware_protocol import Plan, Setpoint, plan_depth

from rasidctl.config import Config, load_config
from rasidctl.estimator import build_estimator
from rasidctl.method.laws import build_law
from rasidctl.errors import InputError
from rasidctl.method.learning import Learned
from rasidctl.sim.responses import learning_plan
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.loop import ControlLoop
from rasidctl.runtime.phases import Phase
from rasidctl.runtime.recorders import open_frame_log
from rasidctl.runtime.records import (KIND_OF, WRITTEN_CLASS, DriveAnnounced, EndedFromOutside, FrameLogError,
                                      PlanWritten, Read, SetpointsWritten, Started, StopRequested)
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

    def compare(self, offered: tuple, recorded: tuple) -> None:
        """A write of SETPOINT frames (wire values) against the run's, frame by frame."""
        for index in range(max(len(offered), len(recorded))):
            if index >= len(offered) or index >= len(recorded):
                self.differing += 1
                self._note(f"write of {len(offered)} setpoints where the run wrote {len(recorded)}")
                continue
            mine, rec = Setpoint.from_wire_values(offered[index]), Setpoint.from_wire_values(recorded[index])
            self.compared += 1
            if (mine.for_tick, mine.apply_tick) != (rec.for_tick, rec.apply_tick):
                self.misplaced += 1
                self.differing += 1
                self._note(f"a setpoint for tick {mine.apply_tick} (from {mine.for_tick}) where the run sent one "
                           f"for {rec.apply_tick} (from {rec.for_tick})")
                continue
            dp, df = abs(mine.position_counts - rec.position_counts), abs(mine.force_ff_mn - rec.force_ff_mn)
            if dp or df:
                self.differing += 1
                self._note(f"tick {mine.apply_tick}: {mine.position_counts} counts / {mine.force_ff_mn} mN where "
                           f"the run sent {rec.position_counts} / {rec.force_ff_mn}")
            self.max_position_counts = max(self.max_position_counts, dp)
            self.max_force_mn = max(self.max_force_mn, df)

    def compare_plans(self, offered: tuple, recorded: tuple) -> None:
        """A write of PLAN frames (wire values) against the run's (equal, or one difference counted)."""
        self.plans_compared += 1
        if tuple(offered) != tuple(recorded):
            self.plans_differing += 1
            first = Plan.from_wire_values(offered[0]).first_tick if offered else "-"
            self._note(f"a plan write of {len(offered)} frame(s) from tick {first} where the run wrote "
                       f"{len(recorded)}")

    def _note(self, text: str) -> None:
        if self.first_difference is None:
            self.first_difference = text


class ReplayLink:
    """Stands in for :class:`rasidctl.runtime.link.SerialLink`: takes the loop's writes
    and answers each with the recorded outcome (how many frames left whole)."""

    lost_reason = None

    def __init__(self, comparison: SetpointComparison) -> None:
        self.comparison = comparison
        #: the write records of the read being replayed, in order
        self.recorded: list[SetpointsWritten | PlanWritten] = []
        #: the read being replayed is the log's last, which ends right after it: its writes, if the
        #: run made any, may be the part a cut at a record's boundary took (not counted as extra)
        self.at_the_end = False

    def send_values(self, cls, *values) -> int:
        if cls is not Setpoint and cls is not Plan:  # pragma: no cover - the loop writes nothing else
            raise TypeError(f"the loop wrote a {cls.__name__}")
        if not self.recorded:
            if self.at_the_end:
                return len(values)
            self.comparison.extra_writes += 1
            first = cls.from_wire_values(values[0])
            what = f"tick {first.apply_tick}" if cls is Setpoint else f"a plan from tick {first.first_tick}"
            self.comparison._note(f"a write for {what} the run did not make")
            return len(values)
        record = self.recorded.pop(0)
        written = min(record.written, len(values))
        recorded_class = WRITTEN_CLASS[type(record)]
        if recorded_class is not cls:
            self.comparison.differing += 1
            self.comparison._note(f"a {cls.NAME} write where the run wrote {recorded_class.NAME}")
        elif cls is Plan:
            self.comparison.compare_plans(values, record.values)
        else:
            self.comparison.compare(values, record.values)
        return written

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


def _law_of(meta: dict, where: str, controller: str | None, config: Config | None):
    """The law to replay (the recorded one unless another is given), its configuration,
    whether that is open loop (another law or configuration than the run's), and its
    learning across cycles (as the run planned it: :func:`rasidctl.sim.responses.learning_plan`)."""
    recorded_law = meta.get("controller")
    if not isinstance(recorded_law, str):
        raise FrameLogError(f"{where}: the metadata names no controller")
    run_config = recorded_config(meta, where)
    config = run_config if config is None else config
    controller = recorded_law if controller is None else controller
    trajectory_name, cycles = meta.get("trajectory"), meta.get("cycles")
    if not isinstance(trajectory_name, str) or not (cycles is None or isinstance(cycles, int)):
        raise FrameLogError(f"{where}: the metadata's trajectory or cycles is malformed")
    trajectory = resolve(trajectory_name, config, cycles=cycles)
    law = build_law(config, controller, trajectory)
    try:
        learned = Learned.from_dict(meta["learned"], f"{where}: metadata") if "learned" in meta else None
    except InputError as exc:
        raise FrameLogError(str(exc)) from None
    return law, config, controller != recorded_law or config != run_config, (learning_plan(config, law, trajectory),
                                                                              learned)


class _Replay:
    """A new control loop fed a frame log's records in order (one method per record type)."""

    def __init__(self, where: str, law, config: Config, open_loop: bool, learning=None) -> None:
        self.where, self.law, self.config, self.learning = where, law, config, learning
        self.comparison = SetpointComparison()
        self.link = ReplayLink(self.comparison)
        self.result = ReplayResult(where, law.name, open_loop, self.comparison, 0.0)
        self.errors = array("d")  # the estimated tip error of every scored tick [m]
        self.loop: ControlLoop | None = None
        self.start: Started | None = None
        self.pending: Read | None = None  # the read waiting for its writes' records
        self._take = {DriveAnnounced: self._announced, Started: self._started, Read: self._read,
                      StopRequested: self._stop, EndedFromOutside: self._ended}

    def take(self, record, at: str) -> None:
        kind = type(record)
        if kind is SetpointsWritten or kind is PlanWritten:
            if self.pending is None:
                what = "setpoint" if kind is SetpointsWritten else "plan"
                raise FrameLogError(f"{at}: a {what} record without its read")
            self.link.recorded.append(record)
            return
        if self.pending is not None:
            self._feed(self.pending)
            self.pending = None
        if kind is not DriveAnnounced and self.loop is None:
            raise FrameLogError(f"{at}: a {KIND_OF[kind]!r} record before the drive's HELLO_ACK")
        self._take[kind](record, at)

    def _row(self, row: TickRow) -> None:
        if row.scored:  # a scored tick: the estimated tip against the reference
            self.errors.append(row.x2 - row.x_d)

    def _announced(self, record: DriveAnnounced, at: str) -> None:
        units = DeviceUnits.from_hello_ack(record.ack)
        self.result.metres_per_count = units.metres_per_count
        plan, learned = self.learning if self.learning is not None else (None, None)
        self.loop = ControlLoop(self.config, self.law, build_estimator(self.config), units, self.link, self._row,
                                plan_depth=plan_depth(record.ack), learning=plan, learned=learned)

    def _started(self, record: Started, at: str) -> None:
        self.start = record

    def _read(self, record: Read, at: str) -> None:
        self.pending = record

    def _stop(self, record: StopRequested, at: str) -> None:
        self.loop.request_stop(record.reason)

    def _ended(self, record: EndedFromOutside, at: str) -> None:
        self.loop.trip_now(RuntimeStop(record.cause, record.code, record.detail), can_command=False)

    def _feed(self, read: Read) -> None:
        loop = self.loop
        if not loop.started:
            if self.start is None:
                raise FrameLogError(f"{self.where}: a read before the start record")
            loop.start(self.start.first, self.start.checked)
        loop.on_frames(read.frames, read.t_rx)
        comparison, left = self.comparison, self.link.recorded
        comparison.missing_writes += len(left)
        if left:
            comparison._note(f"{len(left)} write(s) of the run the replay did not make")
        self.link.recorded = []
        self.result.reads += 1

    def finish(self, truncated: bool) -> ReplayResult:
        """The end of the records (``truncated``: the file ends inside one)."""
        result = self.result
        result.truncated = truncated
        if self.pending is not None and not truncated:
            # the log ends right after a whole read: a run that wrote nothing for it, or one cut at
            # the boundary before its writes; the read is replayed, writes of its that the log lacks
            # are not counted (cut inside a record, the last read is not replayed at all)
            self.link.at_the_end = True
            self._feed(self.pending)
        loop = self.loop
        if loop is None or not loop.started:
            raise FrameLogError(f"{self.where}: the run never started (no HELLO_ACK and start records)")
        result.ticks = loop.ticks
        result.exit_reason = (f"{loop.trip.cause}: {loop.trip.detail}" if loop.trip is not None
                              else f"stopped by {loop.stop_reason}" if loop.stop_reason is not None
                              else "trajectory complete" if loop.phase is Phase.DONE else "the recording ends")
        if self.errors:
            result.scores = {**tip_scores(np.frombuffer(self.errors, dtype=float)), "scored_ticks": len(self.errors)}
        return result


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
        law, config, open_loop, learning = _law_of(log.meta, where, controller, config)  # (plan, learned)
        run = _Replay(where, law, config, open_loop, learning)
        for record in log.records():
            run.take(record, log.where)
        return run.finish(log.truncated)
