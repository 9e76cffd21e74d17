"""The loop's own counters, and its once-a-second statistics gathered from its parts (off the tick)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rasidctl.percentiles import percentile, percentile_sorted


@dataclass(slots=True)
class LoopCounters:
    """What the loop itself counts: frames it did not answer and how fast it answered the others."""

    skipped_frames: int = 0  #: SENSOR frames fused but not answered (a burst's older ones, or after the end)
    latencies_us: list = field(default_factory=list)  #: reply latencies since the last statistics [µs]
    latency_all: list = field(default_factory=list)  #: every reply latency of the run, sorted per interval [µs]

    def take_latencies(self) -> list:
        """The latencies since the last call, sorted (and kept for the run's percentiles)."""
        lat = sorted(self.latencies_us)
        self.latency_all.extend(lat)
        self.latencies_us = []
        return lat


def stats_line(loop) -> dict:
    """What the loop did since the last call (for the once-a-second log line)."""
    lat = loop.counters.take_latencies()
    intake, plan, estimator = loop.intake, loop.plan, loop.estimator
    counts = intake.counts
    x = estimator.state if loop.started else (math.nan,) * 4
    stats = {
        "phase": loop.phase.value,
        "ticks": counts.ticks,
        "missed_ticks": counts.missed_ticks + loop.counters.skipped_frames,
        "skipped_frames": loop.counters.skipped_frames,
        "delay_ticks": loop.delay,
        "measured_delay_ticks": counts.measured_delay,
        "drive_missed_setpoints": counts.setpoints_missed,
        "host_freezes": loop.watch.host_freezes,
        "reply_latency_us_p50": round(percentile_sorted(lat, 50), 1),
        "reply_latency_us_p99": round(percentile_sorted(lat, 99), 1),
        "x2_mm": round(1e3 * (x[1] - loop.x0), 4) if loop.started else None,
    }
    if plan.plan_ticks:
        stats["ticks_on_plan"] = plan.ticks_on_plan
    link = loop.link.stats()
    stats.update({k: link[k] for k in ("crc_errors", "bytes_invalid", "seq_gaps", "tx_dropped") if k in link})
    est = estimator.stats
    stats.update(camera_fused=est["camera_fused"] + est["camera_replayed"],
                 outliers=est["encoder_outliers"] + est["accel_outliers"])
    learner = loop.learner
    if learner is not None:  # the learned correction's size, its cycle and state (control.learning)
        stats.update(learning_cycle=learner.cycle, learned_correction_N=round(learner.applied_peak, 3),
                     learning=learner.frozen or "learning")
    status = intake.last_status
    if status is not None:
        stats["drive_late_setpoints"] = status.late_setpoints
        if plan.plan_ticks:  # the drive's own count of what its plan covers (STATUS, 1.1)
            stats["drive_plan_fill"] = status.plan_fill
    return stats


def run_summary(loop) -> dict:
    """The loop's part of the run's summary, at its end (after the last tick)."""
    loop.take_stats()  # the last interval's latencies into the run's
    plan = loop.plan
    plan.end_of_stall()  # (if the run ended on the plan)
    counts, counters, latencies = loop.intake.counts, loop.counters, loop.counters.latency_all
    learner = loop.learner
    if learner is not None:  # the last cycle into the estimate, if the run completed it (trajectory complete)
        learner.finish(completed=loop.trip is None and loop.stop_reason is None and loop.left_at is None)
    learning = {"learning": learner.report()} if learner is not None else {}
    return dict(
        ticks=counts.ticks,
        # ticks the host did not answer: SENSOR frames that never came
        # plus those of a burst too old to answer in time
        missed_ticks=counts.missed_ticks + counters.skipped_frames,
        sensor_gaps=counts.missed_ticks,
        skipped_frames=counters.skipped_frames,
        delay_ticks=loop.delay,
        reply_latency_us_p50=round(percentile(latencies, 50), 1),
        reply_latency_us_p99=round(percentile(latencies, 99), 1),
        peak_force_N=round(counts.max_abs_force, 3),
        force_limit_ticks=counts.force_limit_ticks,
        cmd_saturated_ticks=loop.controller.saturated_ticks,
        stale_sensor_frames=counts.stale_sensors,
        sensors=loop.intake.guard.summary(),
        stop=loop.steering.describe(),
        faults=counts.faults,
        estimator={k: v for k, v in loop.estimator.stats.items() if v},
        link=loop.link.stats(),
        host_freezes=loop.watch.host_freezes,
        plan=plan.report(),
        **learning,
    )
