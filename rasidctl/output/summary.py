"""A run's summary as the few lines ``rasidctl run`` prints (standalone or through the service)."""

from __future__ import annotations


def summary_text(summary: dict) -> str:
    lines = [f"exit: {summary.get('exit_reason')} (code {summary.get('exit_code')})"]
    for key, label, unit in (
        ("max_tip_error_mm", "max tip error", "mm"), ("rms_tip_error_mm", "RMS tip error", "mm"),
        ("tip_mse_mm2", "tip MSE", "mm^2"), ("peak_force_N", "peak |force|", "N"),
        ("ticks", "ticks", ""), ("missed_ticks", "missed ticks", ""), ("delay_ticks", "loop delay", "ticks"),
        ("reply_latency_us_p50", "reply latency p50", "us"), ("reply_latency_us_p99", "reply latency p99", "us"),
    ):
        if summary.get(key) is not None:
            value = summary[key]
            text = f"{value:.4g}" if isinstance(value, float) else str(value)
            lines.append(f"  {label:<22} {text} {unit}".rstrip())
    if summary.get("force_limit_ticks"):
        lines.append(f"  {'ticks at force limit':<22} {summary['force_limit_ticks']} (applied)")
    if summary.get("scored_on"):
        lines.append(f"  scored on the {summary['scored_on']}")
    for fault in summary.get("faults", []):
        lines.append(f"  drive fault: {fault}")
    for fault in summary.get("cleared_faults", []):
        lines.append(f"  latched before the start, cleared: {fault}")
    for sensor, counts in (summary.get("sensors") or {}).items():
        bad = {k: v for k, v in counts.items() if v}
        if bad:
            lines.append(f"  {sensor + ' readings':<22} " + ", ".join(f"{v} {k}" for k, v in bad.items()))
    telemetry = summary.get("telemetry")
    if telemetry:
        lost = f", {telemetry['lost_rows']} lost" if telemetry.get("lost_rows") else ""
        lines.append(f"  {'recording':<22} {telemetry['path']}: {telemetry['rows']} rows{lost}")
        if telemetry.get("error"):
            lines.append(f"  {'':<22} {telemetry['error']}")
    return "\n".join(lines)
