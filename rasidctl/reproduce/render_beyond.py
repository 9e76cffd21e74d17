"""The report's sections beyond the paper's simulations: the laws, HIL, delay.

Pure functions of the report's data; fixed prose, numbers from the data.
"""

from __future__ import annotations

from rasidctl import paper
from rasidctl.reproduce.fmt import MISSING, g, span, table
from rasidctl.reproduce.render_paper import figure
from rasidctl.studies.bakeoff import AT_LIMIT_N

HIL_TEXT = {"pd-paper": "`pd-paper`", "vsc-paper": "`vsc-paper`", "lqr": "`lqr`", "vsc": "**`vsc` (ours, the default)**"}
LAW_TEXT = {
    "pd-paper": "`pd-paper` — the paper's baseline: trajectory to the drive PD",
    "vsc-paper": "`vsc-paper` — Eq. 9–12 exactly",
    "lqr": "`lqr` — same estimator, same model reference",
    "vsc": "**`vsc` — ours (the default)**",
}


def _mass_header(masses: list[float], increases) -> list[str]:
    return ["nominal"] + [f"+{g(p)} % tip (m2 = {g(m, 4)} kg)" for m, p in zip(masses[1:], increases)]


def ok(run: dict) -> bool:
    """A daemon run that completed (exit 0) and was scored; offline runs have no exit code."""
    return run.get("exit_code") in (0, None) and run.get("tip_mse_mm2") is not None




def at_limit(run: dict) -> bool:
    """The run's peak force reached the force limit."""
    return run["peak_force_N"] >= paper.FORCE_LIMIT_N - AT_LIMIT_N


def _cell(run: dict, force: bool = False) -> str:
    if "exit_code" not in run and run.get("tip_mse_mm2") is None:
        return "diverged"
    if not ok(run):
        reason = run.get("exit_reason") or "no result"
        return f"failed (exit {run.get('exit_code')}: {reason})"
    text = f"{g(run['tip_mse_mm2'])} / {g(run['max_tip_error_mm'])}"
    if not force:
        return text
    return text + f" / {g(run['peak_force_N'])}" + (" (at the limit)" if at_limit(run) else "")


def ratios(law: dict, pd: dict) -> list:
    """Tip MSE of ``law`` ÷ PD's, per tip mass (None where either failed)."""
    return [r["tip_mse_mm2"] / p["tip_mse_mm2"] if ok(r) and ok(p) else None for r, p in zip(law["runs"], pd["runs"])]


def _ratio_text(values) -> str:
    return " / ".join(g(v, 2) for v in values)


def _by_name(section: dict) -> dict:
    return {law["controller"]: law for law in section["laws"]}


def render_laws(data: dict) -> str:
    s = data["laws"]
    laws = _by_name(s)
    pd = laws["pd-paper"]
    header = ["controller"] + _mass_header(s["masses"], s["increases_pct"]) + ["MSE vs pd-paper"]
    rows = [[LAW_TEXT[law["controller"]]] + [_cell(r) for r in law["runs"]] + [_ratio_text(ratios(law, pd))]
            for law in s["laws"]]
    lam1 = {"controller": "vsc", "runs": s["vsc_reaching_rate_1"]}
    rows.append(["`vsc` with λ = 1 (`control.reaching_rate: 1`)"] + [_cell(r) for r in lam1["runs"]]
                + [_ratio_text(ratios(lam1, pd))])
    intro = (
        "Estimated states (30 Hz camera delayed 25 ms, sensor noise), the drive's setpoint-interpolating 10 kHz PD "
        "on its quantised encoder, setpoints rounded to 1 µm, the true tip mass nominal and "
        f"+{g(s['increases_pct'][0])} % / +{g(s['increases_pct'][1])} % (the paper's experiments; the design stays "
        "nominal). Tip MSE [mm²] / max tip error [mm]. Command: "
        "`rasidctl simulate --level 3 --pd-model rasid --controller C --true m2=M` with M = "
        + ", ".join(g(m, 4) for m in s["masses"]) + "; the λ = 1 row adds `--config F` with F: "
        "`control: {reaching_rate: 1.0}`.")
    vp, ours, lqr = laws["vsc-paper"]["runs"][0], laws["vsc"]["runs"][0], laws["lqr"]["runs"][0]
    ref_only = s["vsc_reaching_rate_1"][0]
    text = [
        "What `vsc` changes (`rasidctl/laws.py`, `rasidctl/reference.py`): the paper's surface and Eq. 12 gains are "
        "kept; (1) the reference is the state and force for which the model's tip follows `x_d` exactly (flatness "
        "through the tip zeros) instead of `[x_d, x_d, ẋ_d, ẋ_d]`; (2) a reaching rate "
        f"`λ = {g(s['reaching_rate'])}` instead of the implicit deadbeat `λ = 1` of Eq. 12's `γ`."]
    if ok(vp) and ok(ref_only) and ok(ours):
        text.append(
            f"The reference alone (λ = 1) takes the paper's nominal MSE from {g(vp['tip_mse_mm2'])} to "
            f"{g(ref_only['tip_mse_mm2'])} mm² ({g(vp['tip_mse_mm2'] / ref_only['tip_mse_mm2'], 2)}× lower): it "
            "removes the bending lag that dominates the paper's error. "
            + (f"The default reaching rate λ = {g(s['reaching_rate'])} gives {g(ours['tip_mse_mm2'])} mm², "
               f"{span([a['tip_mse_mm2'] / b['tip_mse_mm2'] for a, b in zip(laws['vsc']['runs'], s['vsc_reaching_rate_1'])], 2)}"
               "× *more* than λ = 1 at the three tip masses; λ = 1 asks for more than the force limit in "
               f"{span([r['saturated_ticks'] for r in s['vsc_reaching_rate_1']])} ticks per run, λ = "
               f"{g(s['reaching_rate'])} in {span([r['saturated_ticks'] for r in laws['vsc']['runs']])}."
               if all(ok(a) and ok(b) and a["tip_mse_mm2"] > b["tip_mse_mm2"]
                                for a, b in zip(laws["vsc"]["runs"], s["vsc_reaching_rate_1"]))
               else f"The default reaching rate λ = {g(s['reaching_rate'])} gives {g(ours['tip_mse_mm2'])} mm²."))
    if ok(lqr) and ok(ours):
        better = lqr["tip_mse_mm2"] < ours["tip_mse_mm2"]
        text.append(
            ("With the same estimate and reference, full-state LQR (our weights, `control.lqr_q`) is better than "
             f"our default VSC ({g(ours['tip_mse_mm2'] / lqr['tip_mse_mm2'], 2)}× lower MSE)") if better else
            (f"Our default VSC beats full-state LQR on the same estimate and reference "
             f"({g(lqr['tip_mse_mm2'] / ours['tip_mse_mm2'], 2)}× lower MSE)"))
        if ok(ref_only):
            lam1_better = ref_only["tip_mse_mm2"] < lqr["tip_mse_mm2"]
            text[-1] += (
                f", while our VSC with λ = 1 is {'better' if lam1_better else 'worse'} than LQR "
                f"({g(max(ref_only['tip_mse_mm2'], lqr['tip_mse_mm2']) / min(ref_only['tip_mse_mm2'], lqr['tip_mse_mm2']), 2)}×): "
                "the paper's ranking VSC < LQR depends on the tuning of both laws, not on the method.")
        else:
            text[-1] += "."
    return "\n\n".join([
        "## Beyond the paper: the control laws offline (level 3, the drive's PD loop)", intro,
        table(header, rows), " ".join(text)])


def render_hil(data: dict) -> str:
    h = data["hil"]
    laws = _by_name(h)
    pd = laws["pd-paper"]
    increases = paper.TIP_MASS_INCREASES_PCT
    header = ["controller"] + _mass_header(h["masses"], increases) + ["MSE vs pd-paper (per tip mass)"]
    rows = [[HIL_TEXT[law["controller"]]] + [_cell(r, force=True) for r in law["runs"]]
            + [_ratio_text(ratios(law, pd))] for law in h["laws"]]
    lam1 = {"controller": "vsc", "runs": h["vsc_reaching_rate_1"]}
    rows.append(["`vsc` with λ = 1 (`--config F`, F: `control: {reaching_rate: 1.0}`)"]
                + [_cell(r, force=True) for r in lam1["runs"]] + [_ratio_text(ratios(lam1, pd))])
    delays = {r.get("delay_ticks") for law in h["laws"] for r in law["runs"] if ok(r)}
    intro = (
        "`rasidctl run` driving `rasid-sim` over a real pty: the emulator's own nonlinear plant, 10 kHz PD on its "
        "1 µm encoder, USB latency (lockstep clock: latency in whole ticks, deterministic), 30 Hz camera delayed "
        "25 ms, sensor noise; every setpoint scheduled "
        + (f"{g(delays.pop())} ticks after its sample" if len(delays) == 1 else "ahead")
        + "; scored on the emulator's ground truth (the true tip, not the estimate). "
        f"Tip MSE [mm²] / max tip error [mm] / peak force [N]. Command: `{h['command']}` with M = "
        + ", ".join(g(m, 4) for m in h["masses"]) + ".")
    vsc, vp = ratios(laws["vsc"], pd), ratios(laws["vsc-paper"], pd)
    text = []
    if all(v is not None and v < 1.0 for v in vsc + vp):
        text.append(
            "The paper found PD better than both state-feedback laws on its machine, and its VSC better than its "
            f"LQR (Figure 8). Here our VSC reaches {span(vsc, 2)} × PD's MSE over the three tip masses, and "
            f"even the paper's exact law {span(vp, 2)} × PD. What this loop does that the paper's did not: the "
            "delay is predicted over (through the drive's PD) instead of ignored, every setpoint is scheduled for "
            "an exact tick so USB jitter does not change the delay, and the estimator uses the mean PD force of "
            "each tick. The other cause the paper suspected, model error, is mostly absent here: the emulator's "
            "plant is the Table 1 pendulum (no friction, `docs/emulator.md`), wrong only in the tip mass where "
            "the table says so, so this comparison does not separate the two.")
    elif all(v is not None for v in vsc + vp):
        text.append(f"Our VSC reaches {span(vsc, 2)} × PD's MSE over the three tip masses, the paper's exact law "
                    f"{span(vp, 2)} × PD.")
    lam1_ratio = ratios(lam1, laws["vsc"])
    if all(v is not None for v in lam1_ratio):
        text.append(
            "With the paper's deadbeat reaching (λ = 1) instead of the default "
            f"λ = {g(data['laws']['reaching_rate'])}, "
            f"our law's MSE is {span(lam1_ratio, 2)} × the default's in the loop as well, with a peak force of "
            f"{span([r['peak_force_N'] for r in lam1['runs']])} N against "
            f"{span([r['peak_force_N'] for r in laws['vsc']['runs']])} N (limit "
            f"{g(paper.FORCE_LIMIT_N)} N).")
    failed = [law["controller"] for law in h["laws"] + [lam1] for r in law["runs"] if not ok(r)]
    if failed:
        text.append(f"**{len(failed)} run(s) failed** ({', '.join(sorted(set(failed)))}); their logs are in "
                    "`logs/` next to this report.")
    return "\n\n".join([
        "## Hardware in the loop: the daemon against the emulator (the paper's Figure 8)", intro,
        table(header, rows), " ".join(text),
        figure(data, "fig8", "Figure 8 equivalent: PD vs LQR vs VSC in the loop")])


def render_realtime(data: dict) -> str:
    rt = data["realtime"]
    runs = rt["runs"]
    done = [r for r in runs if ok(r) and r.get("exit_reason") == "trajectory complete"]
    lock = next((law["runs"][0] for law in data["hil"]["laws"] if law["controller"] == rt["controller"]), None)
    reference = ""
    if lock and ok(lock):
        reference = f" (lockstep: {g(lock['tip_mse_mm2'])} mm², {g(lock['max_tip_error_mm'])} mm)"
    failed = [f"exit {r.get('exit_code')}: {r.get('exit_reason')}" for r in runs if r not in done]
    text = (
        f"The `{rt['controller']}` run with the realtime clock (the default of `rasidctl run`; command "
        f"`{rt['command']}`), {len(runs)} consecutive run(s) on this machine ({data['meta']['cores']} cores, "
        f"load average {g(data['meta']['load_average'], 2)} when the report started): "
        f"{len(done)} of {len(runs)} completed")
    if done:
        text += (
            f", tip MSE {span([r['tip_mse_mm2'] for r in done], 3, 'mm²')}, max tip error "
            f"{span([r['max_tip_error_mm'] for r in done], 3, 'mm')}{reference}. Host reply latency (SENSOR in → "
            f"both SETPOINTs out) p50 {span([r['reply_latency_us_p50'] for r in done], 3, 'µs')}, p99 "
            f"{span([r['reply_latency_us_p99'] for r in done], 3, 'µs')}; missed ticks "
            f"{span([r['missed_ticks'] for r in done], 3)}")
    text += "." + (f" Not completed: {'; '.join(failed)}." if failed else "")
    note = (
        "A realtime run depends on the machine: a shared VM freezes its CPUs for tens of ms now and then "
        "(`docs/emulator.md`); each tick therefore also schedules the planned setpoint beyond the lead (the stall "
        "bridge, `docs/decisions.md`, with its before/after measurement). `--clock lockstep` is deterministic "
        "on a machine that is not starved of CPU (`rasidctl/reproduce/hil_section.py`) and is what the tests and the "
        "table above use.")
    return "\n\n".join(["### Realtime clock", text, note])


def _curve_name(curve: dict) -> list[str]:
    name = {"vsc-paper": "the paper's law (`vsc-paper`)", "vsc": "ours (`vsc`)", "lqr": "`lqr`",
            "pd-paper": "`pd-paper` (baseline)"}[curve["controller"]]
    if curve["controller"] == "pd-paper":
        return [name, "open loop around the drive"]
    return [name, "whole ticks predicted over" if curve["compensate"] else "ignored"]


def _delay_cell(run: dict) -> str:
    value = run["max_tip_error_mm"]
    return MISSING if value is None else g(value, 2)


def _survives(curve: dict) -> str:
    if curve["controller"] == "pd-paper":
        return "no feedback: it only lags, more with more delay"
    return MISSING if curve["tolerates_ms"] is None else f"{g(curve['tolerates_ms'])} ms"


def _first(value) -> str:
    return "none tested" if value is None else f"{g(value)} ms"


def render_delay(data: dict) -> str:
    d = data["delay"]
    loop, fine = d["loop"], d["unmodelled"]
    head = (["law", "delay"] + [f"{g(x)} ms" for x in loop["delays_ms"]]
            + [f"first delay with ≥ {g(d['threshold_mm'])} mm"])
    rows = [_curve_name(c) + [_delay_cell(r) for r in c["runs"]] + [_first(c["breaks_at_ms"])] for c in loop["curves"]]
    fine_head = ["law"] + [f"{g(x)} ms" for x in fine["delays_ms"]] + ["survives up to"]
    fine_rows = [[_curve_name(c)[0]] + [_delay_cell(r) for r in c["runs"]] + [_survives(c)] for c in fine["curves"]]
    intro = (
        f"The paper's experiments had about {g(1e3 * paper.EXPERIMENT_SENSOR_DELAY_S)} ms of delay on the "
        "encoder and accelerometer (USB) that its law did not account for, and it suspected that delay for results "
        "worse than its simulations. Level 3 on the drive's PD loop (estimated states, quantised encoder) with a "
        "closed-loop delay τ: its whole ticks delay the sensor samples, the remainder delays the setpoint path "
        f"inside the drive at the {g(d['substep_ms'])} ms resolution of its PD sub-steps "
        "(`rasidctl/sim/delay.py`, `rasidctl/studies/delay.py`). \"Predicted over\": the estimator carries its "
        "estimate forward over the whole ticks through the drive's PD (`estimator.sensor_delay` = the whole "
        "ticks), as the daemon does; a fraction of a tick is never modelled. Max tip error [mm]; the whole-tick "
        "cases are `rasidctl simulate --level 3 --pd-model rasid --controller C --config F` with F: "
        "`sensors: {sensor_delay: τ}` and `estimator: {sensor_delay: τ}` (predicted over) or "
        "`estimator: {sensor_delay: 0}` (ignored).")
    curves = {(c["controller"], c["compensate"]): c for c in loop["curves"]}
    paper_law, ours = curves[("vsc-paper", False)], curves[("vsc", True)]
    whole = [r for r in ours["runs"] if r["substeps"] == 0]
    partial = [r for r in ours["runs"] if r["substeps"] != 0]
    first = next((r for r in paper_law["runs"] if r["delay_ms"] == paper_law["breaks_at_ms"]), None)
    fine_paper = next(c for c in fine["curves"] if c["controller"] == "vsc-paper")
    fine_first = next((r for r in fine_paper["runs"] if r["delay_ms"] == fine_paper["breaks_at_ms"]), None)
    text = [f"On the grid of the first table, the paper's law with the delay ignored (its experiments) breaks at "
            f"{_first(paper_law['breaks_at_ms'])}" + (f" ({_delay_cell(first)} mm)" if first is not None else "")
            + "; that is the grid, not the break: the second table resolves below one tick, and there it breaks at "
            f"{_first(fine_paper['breaks_at_ms'])}"
            + (f" ({_delay_cell(fine_first)} mm)" if fine_first is not None else "") + "."]
    if whole:
        worst = max((r["max_tip_error_mm"] or float("inf")) for r in whole)
        text.append(
            f"Ours holds every whole-tick delay up to {g(whole[-1]['delay_ms'])} ms (max tip error at most "
            f"{g(worst, 2)} mm)" + (f", but a half tick that nothing predicts over costs it "
                                    f"{span([r['max_tip_error_mm'] for r in partial], 2, 'mm')}." if partial else "."))
    feedback = [c for c in fine["curves"] if c["controller"] != "pd-paper"]
    tolerances = [c["tolerates_ms"] for c in feedback if c["tolerates_ms"] is not None]
    if tolerances:
        text.append(
            f"Without prediction no feedback law here survives more than {g(max(tolerances))} ms of delay (second "
            "table) — the PD baseline, open loop around the drive, only lags. That is why the daemon schedules every "
            "setpoint for an exact tick (`docs/decisions.md`, Scheduled setpoints): its delay is then a whole, "
            "known number of ticks, which the estimator predicts over.")
    return "\n\n".join([
        "## Beyond the paper: tracking error against the loop delay", intro,
        table(head, rows, ["l", "l"] + ["r"] * len(loop["delays_ms"]) + ["l"]),
        "Delay below one tick that nothing predicts over (it delays the drive's setpoint path, in 0.1 ms PD "
        "sub-steps: `rasidctl.sim.delay.DelayedSetpointPD`, run by `rasidctl.studies.delay`; no CLI command; "
        "max tip error [mm]):",
        table(fine_head, fine_rows, ["l"] + ["r"] * len(fine["delays_ms"]) + ["l"]), " ".join(text),
        figure(data, "delay", "Max tip error against loop delay (log scale)")])

