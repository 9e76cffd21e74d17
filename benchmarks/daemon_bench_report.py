"""The report of items 2 and 3 of `bench_daemon.py` (reply latency, missed ticks)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from daemon_bench_pty import fmt, pct, table  # noqa: E402


def report_link(echo: dict, daemon: dict, args) -> str:
    lines = []
    runs = [("echo (asyncio add_reader, constant SETPOINT)", echo),
            (f"daemon (`rasidctl run --device`, {args.controller})", daemon)]
    for name, r in runs:
        if not r.get("ticks"):
            lines.append(f"**{name}: no measurement** (enabled: {r.get('enabled')}, "
                         f"exit code {r.get('exit_code')}).")
    lat_rows, miss_rows, noise_rows = [], [], []
    for name, r in runs:
        if not r.get("ticks"):
            continue
        lat = r["latency_us"]
        me = r.get("self", {})
        if r["kind"] == "echo":
            own = f"{fmt(me.get('p50_us'))} / {fmt(me.get('p99_us'))}"
        else:
            own = f"{fmt(me.get('reply_latency_us_p50'))} / {fmt(me.get('reply_latency_us_p99'))}"
        lat_rows.append([name, fmt(r["window_s"], 1), r["ticks"], len(lat), fmt(pct(lat, 50)), fmt(pct(lat, 99)),
                         fmt(pct(lat, 99.9)), fmt(max(lat) if lat else None), own,
                         fmt(100 * r["host_cpu"], 0) if r.get("host_cpu") is not None else "–"])
        misses = r["late"] + r["never"]
        minutes = r["window_s"] / 60.0 if r["window_s"] else math.nan
        per_min = misses / minutes
        deadline_misses = r["past_deadline"] + r["never"]
        r["misses"], r["per_min"], r["deadline_per_min"] = misses, per_min, deadline_misses / minutes
        miss_rows.append([name, r["ticks"], r["late"], r["never"], misses, fmt(per_min, 1), r["past_deadline"],
                          fmt(r["deadline_per_min"], 1), r["longest_miss_run"],
                          f"{r['runs5']} / {r['runs20']}", r["drive_missed"], r["drive_late"]])
        wl, wr = r["wake_late_us"], r["write_late_us"]
        mach = r.get("machine")
        busy = (f"{100 * mach[0] / mach[2]:.0f} / {100 * mach[1] / mach[2]:.1f}"
                if mach and mach[2] else "–")
        noise_rows.append([name, len(wl), fmt(pct(wl, 50)), fmt(pct(wl, 99)), fmt(max(wl) if wl else None),
                           fmt(pct(wr, 50)), fmt(pct(wr, 99)), fmt(max(wr) if wr else None),
                           f"{r['freezes']} ({fmt(r['frozen_ms'], 0)} ms)", r["tx_dropped"], busy])
    lines.append(f"## 2. Reply latency measured by the drive (window {args.seconds:g} s after "
                 f"{args.warmup:g} s warm-up) [µs]")
    lines.append("")
    lines.append(table(["host", "window [s]", "SENSOR ticks", "replies", "p50", "p99", "p99.9", "max",
                        "host's own p50 / p99", "host CPU [%]"], lat_rows))
    lines.append("")
    if echo.get("ticks") and daemon.get("ticks"):
        ratio = pct(daemon["latency_us"], 50) / pct(echo["latency_us"], 50)
        ratio99 = pct(daemon["latency_us"], 99) / pct(echo["latency_us"], 99)
        extra = pct(daemon["latency_us"], 50) - pct(echo["latency_us"], 50)
        lines.append(f"daemon / echo: p50 {ratio:.2f}× (goal ≤ 1.5×: {'met' if ratio <= 1.5 else '**not met**'}; "
                     f"the daemon adds {extra:.0f} µs at p50), p99 {ratio99:.2f}×.  No USB latency is modelled: "
                     "the pty round trip itself is the echo's figure.  \"Host's own\" is the host's in-process figure: the echo from read "
                     "to write, the daemon's `reply_latency_us` from its `--json` summary (receive to "
                     "SETPOINT written, whole run incl. settle and stop).")
        lines.append("")
    lines.append("## 3. Missed ticks (no SETPOINT before the next SENSOR was written, or none at all)")
    lines.append("")
    lines.append(table(["host", "ticks", "late", "never", "missed", "per minute", "past own deadline",
                        "deadline misses per minute", "longest run", "runs ≥ 5 / ≥ 20",
                        "drive SETPOINT_MISSED ticks", "drive late setpoints"], miss_rows))
    lines.append("")
    if echo.get("ticks") and daemon.get("ticks"):
        for label, key in (("misses per minute (after the next SENSOR)", "per_min"),
                           ("deadline misses per minute (never, or after the tick it is for)", "deadline_per_min")):
            e, d = echo[key], daemon[key]
            if e > 0:
                ratio = d / e
                verdict = "met" if ratio <= 1.1 else "**not met**"
                lines.append(f"daemon / echo {label}: {ratio:.2f}× (goal ≤ 1.1×: {verdict}).  ")
            else:
                verdict = "met" if d == 0 else "**not met** (the echo missed none)"
                lines.append(f"daemon / echo {label}: {d:.1f} vs 0 — ratio undefined; goal ≤ 1.1×: {verdict}.  ")
        lines.append("")
        lines.append("\"late\": the reply came after the next SENSOR was written; \"never\": no reply (the "
                     "daemon deliberately does not answer the old samples of a burst after a stall: their "
                     "setpoints could only arrive after the tick they are for).  \"past own deadline\": the "
                     "reply arrived after the drive ran the tick it is for — the next tick for the echo "
                     "(unscheduled), `apply_tick` for the daemon (scheduled D ticks ahead); that, with "
                     "\"never\", is a miss the drive feels.")
        lines.append("")
        lines.append("\"runs ≥ 5 / ≥ 20\": stretches of consecutive misses that would have tripped a 5-tick "
                     "(rasid-sim default) / 20-tick (embedded emulator, realtime) watchdog; the drive here "
                     f"runs with watchdog_ticks = {args.watchdog_ticks or 'its own (5)'}.  "
                     "\"drive SETPOINT_MISSED ticks\": "
                     "ticks at which the emulated drive had no new setpoint to apply (the daemon schedules "
                     "its setpoints D ticks ahead, the echo's act at the next tick).")
        lines.append("")
    lines.append("## Machine noise: the drive side's own 1 kHz writer [µs after the deadline]")
    lines.append("")
    lines.append(table(["during", "ticks", "wake p50", "wake p99", "wake max", "write p50", "write p99",
                        "write max", "freezes > 2 ms (re-anchored)", "writes dropped",
                        "all CPUs busy / steal [%]"], noise_rows))
    lines.append("")
    lines.append("wake = end of sleep + spin (rasid-sim's own lateness histogram, 1 µs bins); write = just "
                 "before `write(SENSOR)`, after `rasid-sim`'s tick (the drive, the framing, the release, and "
                 "this bench decoding the frame to time it).  A freeze pauses emulated time (no burst); its ticks are "
                 "not in the window.  \"all CPUs busy\" (from /proc/stat) includes this drive side (~25 % of one core, mostly the "
                 "spin) and the host.")
    if daemon:
        me = daemon.get("self", {})
        st = daemon.get("last_stats", {})
        lines.append("")
        lines.append(
            f"Daemon run: {daemon.get('cycles')} cycles of 55 mm; exit code {daemon.get('exit_code')}, "
            f"`{me.get('exit_reason', '?')}`; its own counts: ticks {me.get('ticks')}, missed_ticks "
            f"{me.get('missed_ticks')}, skipped_frames {me.get('skipped_frames')}, host_freezes "
            f"{st.get('host_freezes')}, drive_missed_setpoints {st.get('drive_missed_setpoints')}, "
            f"measured_delay_ticks {st.get('measured_delay_ticks')}, tx_dropped "
            f"{(me.get('link') or {}).get('tx_dropped')}; extra SETPOINT frames with an already answered for_tick "
            f"(the bridge setpoints) {daemon.get('duplicates')}; "
            f"drive state at window end {daemon.get('drive_state')}.  Monitors: "
            + ("the defaults (`--strict-monitors`)." if args.strict_monitors else
               "link timeout 0.5 s, tip/base error limits 50 / 10 mm, saturation limit 5 s, so that the "
               "recovery from a VM freeze does not end the timing window (`--strict-monitors` for the "
               "defaults).")
        )
        if daemon.get("host_exit_early") is not None:
            lines.append(f"**The daemon exited before the window ended** (code {daemon['host_exit_early']}).")
        for p in daemon.get("log_problems", [])[:10]:
            lines.append(f"  - daemon log: {p}")
    return "\n".join(lines)


# ======================================================================= echo role


def report_rounds(rounds: list, args) -> str:
    """One line per round (echo then daemon, back to back) and the medians.

    The machine's freezes come and go within seconds; alternating short
    windows and taking the median ratio keeps one unlucky window from
    deciding the comparison.  Each round's own counts feed the table; the
    details of the last round follow it.
    """
    rows, lat, miss, dead = [], [], [], []
    for i, (echo, daemon) in enumerate(rounds, 1):
        if not (echo.get("ticks") and daemon.get("ticks")):
            rows.append([i, "–", "–", "–", "–", "–", "–", "–", daemon.get("exit_code")])
            continue
        minutes_e, minutes_d = echo["window_s"] / 60.0, daemon["window_s"] / 60.0
        e50, d50 = pct(echo["latency_us"], 50), pct(daemon["latency_us"], 50)
        e_miss, d_miss = (echo["late"] + echo["never"]) / minutes_e, (daemon["late"] + daemon["never"]) / minutes_d
        e_dead = (echo["past_deadline"] + echo["never"]) / minutes_e
        d_dead = (daemon["past_deadline"] + daemon["never"]) / minutes_d
        r_lat = d50 / e50
        r_miss = d_miss / e_miss if e_miss else math.inf if d_miss else 1.0
        r_dead = d_dead / e_dead if e_dead else math.inf if d_dead else 1.0
        lat.append(r_lat)
        miss.append(r_miss)
        dead.append(r_dead)
        ended = "window" if daemon.get("host_exit_early") is None else f"exit {daemon['host_exit_early']} early"
        rows.append([i, fmt(e50), fmt(d50), f"{r_lat:.2f}×", fmt(e_miss, 0), fmt(d_miss, 0), f"{r_miss:.2f}×",
                     f"{r_dead:.2f}×", ended])
    lines = [f"## Rounds: echo then daemon, {args.seconds:g} s each, {len(rounds)} rounds", ""]
    lines.append(table(["round", "echo p50 [µs]", "daemon p50 [µs]", "latency ratio", "echo misses/min",
                        "daemon misses/min", "miss ratio", "deadline-miss ratio", "daemon window"], rows))
    lines.append("")
    if lat:
        def median(values):
            ordered = sorted(values)
            n = len(ordered)
            return ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])

        m_lat, m_miss, m_dead = median(lat), median(miss), median(dead)
        lines.append(f"Median over the rounds: reply latency p50 {m_lat:.2f}× the echo (goal ≤ 1.5×: "
                     f"{'met' if m_lat <= 1.5 else '**not met**'}); misses per minute {m_miss:.2f}× "
                     f"(goal ≤ 1.1×: {'met' if m_miss <= 1.1 else '**not met**'}); deadline misses "
                     f"{m_dead:.2f}× ({'met' if m_dead <= 1.1 else '**not met**'}).")
        lines.append("")
    return "\n".join(lines)
