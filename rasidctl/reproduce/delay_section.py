"""Beyond the paper: tracking error against the closed-loop delay.

Two sweeps of :func:`rasidctl.studies.delay.delay_sweep` (level 3, the
drive's PD loop):

* **loop delay** 0–3 ms: the paper's law with the delay ignored (its
  experiments), ours with the whole ticks predicted over (the daemon), our
  law with the delay ignored (which part does the work), and the PD
  baseline;
* **un-modelled delay** below one tick: how much delay each law survives
  when nothing predicts over it — the margin that scheduled setpoints
  (a delay known to the tick) make unnecessary.
"""

from __future__ import annotations

from rasidctl.reproduce.context import Context, clean
from rasidctl.reproduce.offline_section import configured
from rasidctl.studies.delay import BREAK_MM, delay_sweep
from rasidctl.reproduce.fmt import MISSING, figure, g, span, table
from rasidctl.method import paper

#: (controller, delay predicted over) of the loop-delay sweep.
LOOP_CURVES = (("vsc-paper", False), ("vsc", True), ("vsc", False), ("pd-paper", False))
#: Laws of the un-modelled-delay sweep (nothing predicted over).
UNMODELLED_CURVES = (("vsc-paper", False), ("vsc", False), ("lqr", False), ("pd-paper", False))


def _tolerance(curve: dict, delays: list[float]) -> float | None:
    """The largest tested delay below the first that breaks (None: the first breaks)."""
    first = curve["breaks_at_ms"]
    if first is None:
        return delays[-1]
    below = [d for d in delays if d < first]
    return below[-1] if below else None


def run_delay(ctx: Context) -> dict:
    """Both sweeps with the settings' delay grids."""
    spec = "serial" if ctx.settings.jobs == 1 else "process"
    # each law on its own configuration, as `rasidctl simulate --controller C` loads it
    laws = {c: configured(law=c) for c, _ in LOOP_CURVES + UNMODELLED_CURVES}
    loop = delay_sweep(ctx.config, ctx.trajectory, LOOP_CURVES, ctx.settings.delay_ms, executor=spec,
                       jobs=ctx.settings.jobs, progress=False, law_configs=laws)
    ctx.progress.update("loop delay done")
    fine = delay_sweep(ctx.config, ctx.trajectory, UNMODELLED_CURVES, ctx.settings.fine_delay_ms,
                       executor=spec, jobs=ctx.settings.jobs, progress=False, law_configs=laws)
    for curve in fine["curves"]:
        curve["tolerates_ms"] = _tolerance(curve, fine["delays_ms"])
    return clean({"threshold_mm": BREAK_MM, "loop": loop, "unmodelled": fine,
                  "substep_ms": 1e3 * ctx.config.rates.control_period / ctx.config.rates.pd_substeps})


# ------------------------------------------------------------------ render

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
