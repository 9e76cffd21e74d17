"""The loop's once-a-second statistics (a mixin of :class:`rasidctl.runtime.loop.ControlLoop`):
aggregated off the tick, logged by the daemon's stats timer."""

from __future__ import annotations

import math

from rasidctl.percentiles import percentile_sorted


class LoopStats:
    """``take_stats``: what the loop did since the last call."""

    def take_stats(self) -> dict:
        """Aggregate since the last call (for the once-a-second log line)."""
        lat = sorted(self.latencies_us)
        self.latency_all.extend(lat)
        self.latencies_us = []

        x = self.estimator.state if self.started else (math.nan,) * 4
        stats = {
            "phase": self.phase.value,
            "ticks": self.ticks,
            "missed_ticks": self.missed_ticks + self.skipped_frames,
            "skipped_frames": self.skipped_frames,
            "delay_ticks": self.delay,
            "measured_delay_ticks": self.measured_delay,
            "drive_missed_setpoints": self.setpoints_missed,
            "host_freezes": self.host_freezes,
            "reply_latency_us_p50": round(percentile_sorted(lat, 50), 1),
            "reply_latency_us_p99": round(percentile_sorted(lat, 99), 1),
            "x2_mm": round(1e3 * (x[1] - self.x0), 4) if self.started else None,
        }
        if self.plan_ticks:
            stats["ticks_on_plan"] = self.ticks_on_plan
        link = self.link.stats()
        stats.update({k: link[k] for k in ("crc_errors", "bytes_invalid", "seq_gaps", "tx_dropped") if k in link})
        est = self.estimator.stats
        stats.update(camera_fused=est["camera_fused"] + est["camera_replayed"], outliers=est["encoder_outliers"] + est["accel_outliers"])
        if self.last_status is not None:
            stats["drive_late_setpoints"] = self.last_status.late_setpoints
            if self.plan_ticks:  # the drive's own count of what its plan covers (STATUS, 1.1)
                stats["drive_plan_fill"] = self.last_status.plan_fill
        return stats

    def plan_report(self) -> dict:
        """The drive's plan in this run (protocol 1.1; the summary's ``plan``).

        ``stalls`` are the runs of ticks the drive followed the plan (no
        closed-loop setpoint had arrived for them: this process, or its link,
        stalled); ``longest_stall_ms`` the longest, in the drive's ticks.
        """
        ms_per_tick = 1000.0 / self.rate
        return {
            "drive_depth_ticks": self.plan_depth,
            "ahead_ticks": self.plan_ticks,
            "frames": self.plan_frames,
            "frames_dropped": self.plan_dropped,
            "ticks_on_plan": self.ticks_on_plan,
            "stalls": self.stalls,
            "longest_stall_ms": round(self.longest_stall * ms_per_tick, 3),
            "catch_up_reads": self.catch_up_reads,
            "contradictory_flags": self.contradictory_flags,
        }
