"""The report: ``render(data) -> markdown``, a pure function of ``results.json``.

The page is fixed prose around tables; every number comes from the data
(ours) or from the paper's published values.  :func:`headline` is the
"at a glance" table that the README shows.
"""

from __future__ import annotations

from rasidctl.method import paper
from rasidctl.reproduce.fmt import MISSING, g, table
from rasidctl.reproduce.bakeoff_section import column_label, commissioned_summary, ratio_summary, render_bakeoff
from rasidctl.reproduce.delay_section import render_delay
from rasidctl.reproduce.fmt import ok, ratios
from rasidctl.reproduce.hil_section import render_hil, render_margin, render_realtime
from rasidctl.reproduce.identify_section import render_identify
from rasidctl.reproduce.laws_section import render_laws
from rasidctl.reproduce.model_section import render_design, render_model
from rasidctl.reproduce.offline_section import render_offline
from rasidctl.reproduce.robustness_section import render_table3

TITLE = "# Results: paper vs rasidctl"
#: Section headings every complete report has (the tests check them).
SECTIONS = (
    "## At a glance",
    "## Table 1 and the model facts",
    "## Experimental sliding surface and gains",
    "## Offline simulations, levels 1–3",
    "## Robustness to parameter errors (paper Table 3)",
    "## Beyond the paper: the control laws offline",
    "## Hardware in the loop: the daemon against the emulator",
    "### Reaching rate against tip mass",
    "### Realtime clock",
    "## The bake-off: every law in the loop",
    "## Beyond the paper: tracking error against the loop delay",
    "## Identifying the beam (`rasidctl identify`)",
    "## How this report was made",
)


def _bounds(rows: dict, which: str) -> str:
    parts = []
    for name, side in (("m2", 1), ("L", 1), ("I", 0)):
        value = rows[name][which]
        parts.append(MISSING if value is None else f"{'≤' if side else '≥'} {g(value[side], 4)} %")
    return " / ".join(parts)


def _mse_ratios(values) -> str:
    return " / ".join(g(v, 2) for v in values)


def _fine_break(curve: dict) -> str:
    """"; breaks at X ms (E mm)" from the sub-tick sweep (its own grid, 0.1 ms), or nothing."""
    first = curve.get("breaks_at_ms")
    run = next((r for r in curve["runs"] if r["delay_ms"] == first), None)
    if first is None or run is None or run["max_tip_error_mm"] is None:
        return ""
    return f"; breaks at {g(first)} ms ({g(run['max_tip_error_mm'], 3)} mm of tip error)"


def headline(data: dict) -> str:
    """The "at a glance" table: the paper's headline results next to ours."""
    design, offline, effort = data["design"], data["offline"], data["effort"]
    t3 = {row["parameter"]: row for row in data["table3"]["rows"]}
    hil = {law["controller"]: law for law in data["hil"]["laws"]}
    vsc_vs_pd, paper_vs_pd = ratios(hil["vsc"], hil["pd-paper"]), ratios(hil["vsc-paper"], hil["pd-paper"])
    ours, lqr = hil["vsc"]["runs"][0], hil["lqr"]["runs"][0]
    lam1 = data["hil"]["vsc_reaching_rate_1"][0]

    def _vs(vsc_run: dict, name: str) -> str:
        a, b = vsc_run["tip_mse_mm2"], lqr["tip_mse_mm2"]
        return (f"{name}: LQR better ({g(a / b, 2)}×)" if b < a else f"{name}: VSC better ({g(b / a, 2)}×)")

    if ok(ours) and ok(lqr):
        versus = _vs(ours, "our default VSC") + ("; " + _vs(lam1, "VSC with λ = 1") if ok(lam1) else "") \
            + " — it depends on the tuning"
    else:
        versus = MISSING
    best2 = effort["level2"]["best"]
    delay = {(c["controller"], c["compensate"]): c for c in data["delay"]["loop"]["curves"]}
    fine = {c["controller"]: c for c in data["delay"]["unmodelled"]["curves"]}
    ours_delay = delay[("vsc", True)]
    ours_breaks = ours_delay["breaks_at_ms"]
    whole_ok = all(r["max_tip_error_mm"] is not None and r["max_tip_error_mm"] < data["delay"]["threshold_mm"]
                   for r in ours_delay["runs"] if r["substeps"] == 0)
    tol = fine["vsc-paper"]["tolerates_ms"]
    realtime = data["realtime"]["runs"]
    realtime_done = sum(1 for r in realtime if ok(r) and r.get("exit_reason") == "trajectory complete")
    last = data["delay"]["loop"]["delays_ms"][-1]
    rows = [
        ["experimental S, α, β", "printed (\"Experiments\")",
         f"within {g(100 * design['max_rel'], 2)} % per element — from `Q = diag[0, 100, 0.01]`, `r = 0.01`, "
         "not the printed weights"],
        ["level 1, initial design: max tip error", f"≈ {g(paper.LEVEL1_INITIAL_MAX_ERROR_MM)} mm",
         f"{g(offline['level1_initial']['max_tip_error_mm'])} mm"],
        [f"level 2, best within {g(paper.FORCE_LIMIT_N)} N (`Q = diag[0 1 0]`)", f"{g(paper.LEVEL2_MAX_ERROR_MM)} mm",
         MISSING if best2 is None else f"{g(best2['max_tip_error_mm'], 2)} mm (r = {g(best2['r'], 2)}, limited "
         "by stability, not force; on our trajectory)"],
        ["level 3, estimated states", f"{g(paper.LEVEL3_MAX_ERROR_MM)} mm",
         f"{g(offline['exp_level3']['max_tip_error_mm'])} mm"],
        ["overshoot, x2 and v1 penalised (Fig. 6)", f"{g(paper.FIGURE6_OVERSHOOT_PCT)} %, and less base vibration",
         f"{g(offline['exp_level3']['overshoot_pct'])} % (level 3) — but the opposite effect: the penalty raises "
         "overshoot and base vibration (a weight of 0.1 r lowers the vibration)"],
        ["Table 3 tight bounds m2 / L / I",
         " / ".join(f"{'≤' if s else '≥'} {paper.TABLE3_RANGES_PCT[n][s]} %"
                    for n, s in (("m2", 1), ("L", 1), ("I", 0))),
         _bounds(t3, "ours")],
        ["in the loop, tip MSE ÷ PD's, the paper's law (nominal / +10.5 % / +15.8 % tip)",
         "> 1: PD tracked best (Fig. 8)", _mse_ratios(paper_vs_pd)],
        ["same, our VSC", MISSING, _mse_ratios(vsc_vs_pd)],
        [f"in the loop, our VSC's tip MSE ÷ the best competitor's "
         f"({' / '.join(column_label(p) for p in data['bakeoff']['plants'])}; "
         f"goal ≤ {g(data['bakeoff']['goal_ratio'])})", MISSING,
         f"**{ratio_summary(data['bakeoff'])}** — goal met in {data['bakeoff']['goal_met_columns']} of "
         f"{len(data['bakeoff']['columns'])} columns (the bake-off)"],
        *([["in the loop, the best law per column as shipped / commissioned / oracle (tip MSE [mm²]; "
            "`rasidctl commission`, docs/commissioning.md)", MISSING,
            commissioned_summary(data["bakeoff"])]] if data["bakeoff"].get("commissioned") else []),
        ["VSC vs LQR, same estimator (in the loop, nominal tip)", "VSC better", versus],
        ["delay that nothing predicts over, the paper's law",
         f"≈ {g(1e3 * paper.EXPERIMENT_SENSOR_DELAY_S)} ms of sensor delay in its experiments (it ran, worse than "
         "simulated)",
         (MISSING if tol is None else f"survives {g(tol)} ms (in the setpoint path, below one tick)")
         + _fine_break(fine["vsc-paper"])],
        ["same, ours (predicted over)", MISSING,
         f"every whole-tick delay up to {g(last)} ms" if whole_ok else f"breaks at {g(ours_breaks)} ms"],
        ["realtime clock (the default of `rasidctl run`) on this shared VM", MISSING,
         f"{realtime_done} of {len(realtime)} runs completed; "
         f"{'the other' if len(realtime) - realtime_done == 1 else 'the others'} ended in a safety trip"
         if realtime_done < len(realtime) else f"{realtime_done} of {len(realtime)} runs completed"],
        _identify_row(data),
        ["trajectory", "Figure 3 (not given numerically)",
         "ours: the `55mm` preset, 0 → 55 mm → 0 twice, jerk-limited"],
    ]
    return table(["result", "paper", "rasidctl"], rows)


def _identify_row(data: dict) -> list:
    """The headline's row of ``rasidctl identify``: the clamped frequency, and the 23 Hz beam's two designs."""
    machines = {m["machine"]: m for m in data["identify"]["machines"]}
    table1, beam = machines.get("table1"), machines.get("paper-23hz")
    label = "clamped beam frequency, identified (`rasidctl identify`)"
    paper_side = f"{g(paper.CLAMPED_FREQUENCY_HZ)} Hz measured; 31.9 Hz from its Table 1"
    if not table1 or table1["identify"].get("exit_code") != 0:
        return [label, paper_side, MISSING]
    text = f"{g(table1['identify']['clamped_frequency_hz'], 4)} Hz on a Table 1 machine"
    runs = (beam or {}).get("runs")
    if runs and all(r.get("exit_code") == 0 for r in runs.values()):
        text += (f"; on the 23 Hz beam, the loop designed from the identified model: "
                 f"{g(runs['table1']['tip_mse_mm2'] / runs['identified']['tip_mse_mm2'], 2)}× lower tip MSE "
                 "than Table 1's")
    return [label, paper_side, text]


def _header(data: dict) -> str:
    meta = data["meta"]
    text = (
        f"Generated by `rasidctl reproduce` — {meta['mode']} report, {meta['date']}, {g(meta['wall_time_s'])} s "
        f"on {meta['cores']} cores. Every number on this page comes from that run (raw data: "
        "[`results.json`](results.json)); the paper's published values are in `rasidctl/method/paper.py`. "
        "Each table names the command that gives the same numbers on its "
        "own, on the default configuration (`rasidctl/config/defaults.yaml`). This page is regenerated by "
        "`rasidctl reproduce --out docs --report results.md`; `rasidctl reproduce --out DIR [--quick]` writes "
        "the same report to `DIR/report.md`.")
    if meta["mode"] == "quick":
        s = meta["settings"]
        text += (
            f"\n\n**Quick mode** (`--quick`): Table 3 on a {g(s['robustness_step_pct'])} % grid, loop delays "
            f"{', '.join(g(x) for x in s['delay_ms'])} ms, un-modelled delays "
            f"{', '.join(g(x) for x in s['fine_delay_ms'])} ms, "
            f"{s['realtime_runs']} realtime run(s); the full report is `rasidctl reproduce` without `--quick`.")
    return f"{TITLE}\n\n{text}"


def _how(data: dict) -> str:
    meta = data["meta"]
    s = meta["settings"]
    flag = " --quick" if meta["mode"] == "quick" else ""
    text = (
        f"`rasidctl reproduce{flag}`: {meta['mode']} mode, {meta['date']}, {g(meta['wall_time_s'])} s wall time "
        f"on {meta['cores']} cores ({meta['jobs']} parallel simulation jobs, daemon runs one at a time), "
        f"Python {meta['python']}, rasidctl "
        f"{meta['rasidctl']}. Table 3 grid {g(s['robustness_step_pct'])} %, {len(s['delay_ms'])} loop delays, "
        f"{len(s['fine_delay_ms'])} un-modelled delays, {s['realtime_runs']} realtime run(s). "
        f"Computed with numpy {meta['libraries']['numpy']} and scipy {meta['libraries']['scipy']} on "
        f"{meta['cpu']}: another CPU or another release of those libraries rounds a few operations "
        "differently, and a fresh run agrees with these numbers within the bands of "
        "`rasidctl/reproduce/drift.py` (1e-4 relative on a smooth run; on a run at the force limit 15 %, "
        "and its counts within 25 % or 3). The test environment is pinned by `constraints.txt`.")
    repeated = data["hil"].get("repeated_after_link_loss", 0)
    if repeated:
        text += (f" {repeated} lockstep run(s) were repeated after a lost link (the daemon's 50 ms link timeout: "
                 "a stall of this machine, not of the law; `rasidctl/reproduce/hil_section.py`).")
    rows = [[step["step"], g(step["seconds"])] for step in meta["steps"]]
    return "\n\n".join(["## How this report was made", text, table(["step", "wall time [s]"], rows, ["l", "r"])])


def render(data: dict) -> str:
    """The whole report (markdown) from the report's data."""
    parts = [
        _header(data), "## At a glance", headline(data), render_model(data), render_design(data),
        render_offline(data), render_table3(data), render_laws(data), render_hil(data), render_margin(data),
        render_realtime(data), render_bakeoff(data),
        render_delay(data), render_identify(data), _how(data),
    ]
    return "\n\n".join(parts) + "\n"
