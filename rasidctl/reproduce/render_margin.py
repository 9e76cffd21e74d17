"""The report's reaching-rate margin table: our law in the loop, λ × tip mass.

Pure function of the report's data; fixed prose, numbers from the data.
"""

from __future__ import annotations

from rasidctl import paper
from rasidctl.reproduce.fmt import g, table
from rasidctl.reproduce.render_beyond import at_limit, ok


def _cell(run: dict) -> str:
    if not ok(run):
        cause = str(run.get("exit_reason") or "no result").split(":")[0]
        return f"trip: exit {run.get('exit_code')} ({cause})"
    text = f"{g(run['tip_mse_mm2'])} / {g(run['peak_force_N'])}"
    return text + " (at the limit)" if at_limit(run) else text


def _clean_range(row: dict, factors: list) -> str:
    """The tip masses (÷ nominal) that completed below the force limit."""
    clean = [f for f, r in zip(factors, row["runs"]) if ok(r) and not at_limit(r)]
    if not clean:
        return "at none of the tip masses tested"
    if len(clean) == len(factors):
        return f"at every tip mass tested ({g(100 * clean[0])}–{g(100 * clean[-1])} %)"
    return "at " + ", ".join(f"{g(100 * f)} %" for f in clean)


def render_margin(data: dict) -> str:
    m = data["margin"]
    factors = m["factors"]
    header = ["reaching rate λ"] + [f"{g(100 * f)} % tip (m2 = {g(mass, 4)} kg)" for f, mass in
                                    zip(factors, m["masses"])]
    rows = [[(f"**{g(row['reaching_rate'])} (default)**" if row["reaching_rate"] == m["default_rate"]
              else g(row["reaching_rate"]))] + [_cell(r) for r in row["runs"]] for row in m["rows"]]
    intro = (
        "Why the default reaching rate is what it is: our law in the loop (lockstep, as above) for each λ in "
        "σ(k+1) = (1 − λ) σ(k) and a true tip mass from lighter to much heavier than the design's. Tip MSE [mm²] / "
        f"peak force [N] (limit {g(paper.FORCE_LIMIT_N)} N), or the safety trip that ended the run. Command: "
        f"`{m['command']}` with F: `control: {{reaching_rate: λ}}`.")
    lines = []
    for row in m["rows"]:
        clean = [r["peak_force_N"] for r in row["runs"] if ok(r) and not at_limit(r)]
        peak = f" (peak force up to {g(max(clean))} N)" if clean else ""
        lines.append(f"λ = {g(row['reaching_rate'])} completes below the force limit "
                     f"{_clean_range(row, factors)}{peak}")
    note = ("; ".join(lines) + ". A larger λ tracks better where the model is right and reaches the force limit, "
            "or trips, first where it is wrong; the default keeps the most force in reserve where the tip is "
            "far from the design's, at the cost of accuracy.")
    if m.get("repeated_after_link_loss"):
        note += f" ({m['repeated_after_link_loss']} run(s) repeated after a lost link.)"
    return "\n\n".join(["### Reaching rate against tip mass", intro, table(header, rows), note])
