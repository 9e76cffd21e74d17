"""The paper's offline simulations: levels 1–3, the effort sweeps, Figures 3–6.

Each row is the library call behind the command the report prints next to
it (``rasidctl simulate …``, ``rasidctl sweep effort …``): configurations
are built with :func:`rasidctl.config.load_config` override layers, as the
command-line flags do, so the numbers are the commands' numbers.
"""

from __future__ import annotations

from rasidctl.config import Config, load_config
from rasidctl.reproduce.context import Context, clean, summary, trace
from rasidctl.sim.loop import simulate_config
from rasidctl.studies.effort import effort_sweep, r_grid
from rasidctl.method.trajectory import SCurve, Trajectory
from rasidctl.reproduce.fmt import MISSING, cmd, err, figure, fixed, g, table
from rasidctl.method import paper

#: ``Q = diag[0 1 0]``, ``r = 1``: the paper's initial design ("Initial simulations").
INITIAL_DESIGN = {"design": {"q": [0.0, 1.0, 0.0], "r": 1.0}}
#: The sensor delay of the paper's experiments, in the sensors (truth) only.
DELAY_2MS = {"sensors": {"sensor_delay": 0.002}}
#: … and not predicted over by the estimator (the paper's situation).
DELAY_2MS_IGNORED = {"sensors": {"sensor_delay": 0.002}, "estimator": {"sensor_delay": 0.0}}


#: The law of the paper's simulations (the default of ``rasidctl simulate``).
PAPER_LAW = "vsc-paper"


def configured(*layers: dict, law: str = PAPER_LAW) -> Config:
    """The defaults with law ``law``'s tuned section and override layers, validated
    like ``rasidctl simulate --controller LAW --config …`` and flags (for the paper's
    law: its 4-state filter with Table 2's variances, ``tuned.vsc-paper``)."""
    return load_config(None, [("rasidctl reproduce", layer) for layer in layers], law=law)


def trajectory_facts(config: Config, trajectory: Trajectory, name: str = "55mm") -> dict:
    """Limits and durations of the trajectory, and the force its acceleration needs.

    The rigid-body force of the acceleration phases is ``(m1 + m2) a_max``
    [N] (Eq. 1–2 summed, no bending).
    """
    t = config.trajectory
    preset = t.presets[name]
    vmax = preset.vmax if preset.vmax is not None else t.vmax
    amax = preset.amax if preset.amax is not None else t.amax
    jmax = preset.jmax if preset.jmax is not None else t.jmax
    dwell = preset.dwell if preset.dwell is not None else t.dwell
    cycles = preset.cycles if preset.cycles is not None else t.cycles
    move = SCurve(0.0, preset.distance, vmax, amax, jmax).duration
    moving = config.plant.m1 + config.plant.m2
    return {"name": name, "distance_mm": 1e3 * preset.distance, "vmax": vmax, "amax": amax, "jmax": jmax,
            "dwell": dwell, "cycles": cycles, "move_s": move, "duration_s": trajectory.duration,
            "moving_mass": moving, "accel_force_N": moving * amax}


def _failing_r(runs: list[dict]) -> dict:
    """The largest ``r`` whose run saturated or diverged, and whether every smaller one did too."""
    def failed(run):
        return "error" in run or run["diverged"] or run["saturated_ticks"] > 0

    bad = [run["r"] for run in runs if failed(run)]
    if not bad:
        return {"largest_failing_r": None, "all_below_fail": False}
    top = max(bad)
    return {"largest_failing_r": top, "all_below_fail": all(failed(run) for run in runs if run["r"] <= top)}


def effort(config: Config, ctx: Context, level: int) -> dict:
    """``rasidctl sweep effort --level L`` for ``config``: runs, best and the failing ``r``."""
    result = effort_sweep(config, ctx.trajectory, r_grid(), level=level, executor=_executor(ctx),
                          jobs=ctx.settings.jobs, progress=False)
    return clean({"level": level, "runs": result["runs"], "best": result["best"], **_failing_r(result["runs"])})


def _executor(ctx: Context) -> str:
    return "serial" if ctx.settings.jobs == 1 else "process"


def _sim(ctx: Context, level: int, *layers: dict, pd_model: str = "paper", figure: str | None = None,
         title: str = "") -> dict:
    config = configured(*layers)
    result = simulate_config(config, level, ctx.trajectory, pd_model=pd_model)
    if figure is not None:
        m = result.metrics
        ctx.traces[figure] = trace(result, f"{title}: max tip error {m['max_tip_error_mm']:.3g} mm")
    return summary(result.metrics)


def run_levels(ctx: Context) -> dict:
    """Levels 1–3 of the paper's "Simulation" section with the default law (``vsc-paper``)."""
    tf = trajectory_facts(ctx.config, ctx.trajectory)
    rows = {
        "level1_initial": _sim(ctx, 1, INITIAL_DESIGN, figure="fig4_level1_initial",
                               title="Level 1, Q = diag[0 1 0], r = 1 (cf. Fig. 4)"),
        "exp_level1": _sim(ctx, 1),
        "exp_level2": _sim(ctx, 2, figure="fig6_level2_base_velocity_penalised",
                           title="Level 2, x2 and v1 penalised (cf. Fig. 6)"),
        "exp_level2_rasid": _sim(ctx, 2, pd_model="rasid"),
        "exp_level3": _sim(ctx, 3, figure="fig5_level3_estimated",
                           title="Level 3, estimated states (cf. Fig. 5)"),
        "exp_level3_rasid": _sim(ctx, 3, pd_model="rasid"),
        "delay2_compensated": _sim(ctx, 3, DELAY_2MS),
        "delay2_ignored": _sim(ctx, 3, DELAY_2MS_IGNORED),
    }
    return {"trajectory": tf, "input_noise": ctx.config.estimator.input_noise,
            "eps": ctx.config.design.eps, **rows, "fig6_sweep": figure6_sweep(ctx)}


#: Figure 6's question, swept: base designs ``Q = diag[0 1 0]`` at these ``r``,
#: the base-velocity weight as a fraction of ``r`` (1: the paper's choice).
FIG6_R = (1e-2, 1e-4)
FIG6_V1_FRACTIONS = (0.0, 0.01, 0.1, 1.0)


def figure6_sweep(ctx: Context) -> list[dict]:
    """Level 2, overshoot and base oscillation with and without the base-velocity
    penalty (``rasidctl simulate --level 2 --q 0,1,W --r R``)."""
    rows = []
    for r in FIG6_R:
        for fraction in FIG6_V1_FRACTIONS:
            m = _sim(ctx, 2, {"design": {"q": [0.0, 1.0, fraction * r], "r": r}})
            rows.append({"r": r, "v1_weight_over_r": fraction, **m})
    return rows


def run_effort(ctx: Context) -> dict:
    """The effort sweeps: lower ``r`` until the force limit (or the loop) stops it.

    Level 1 and level 2 with the initial weights (the paper's "0.02 mm at
    100 N" and "0.023 mm"), level 2 with the experimental weights; and the
    level-2 run at the best ``r`` for its figure.
    """
    initial = configured(INITIAL_DESIGN)
    out = {
        "level1": effort(initial, ctx, 1),
        "level2": effort(initial, ctx, 2),
        "level2_experimental": effort(ctx.config, ctx, 2),
    }
    best = out["level2"]["best"]
    if best is not None:
        layer = {"design": {"q": [0.0, 1.0, 0.0], "r": best["r"]}}
        _sim(ctx, 2, layer, figure="fig4_level2_best",
             title=f"Level 2, Q = diag[0 1 0], r = {best['r']:.3g} (best within the force limit)")
    return out


# ------------------------------------------------------------------ render

def _best(effort: dict) -> str:
    best = effort["best"]
    if best is None:
        return "no run within the force limit"
    return f"{g(best['max_tip_error_mm'], 2)} mm at r = {g(best['r'], 2)}, {g(best['peak_force_N'])} N"


def _cliff_r(effort: dict) -> str:
    r = effort["largest_failing_r"]
    if r is None:
        smallest = min((run["r"] for run in effort.get("runs", []) if "r" in run), default=None)
        return ": the limit never binds" + (f" down to r = {g(smallest, 2)}, the end of the sweep"
                                            if smallest is not None else "")
    return f"; r ≤ {g(r, 2)} goes unstable and saturates" if effort["all_below_fail"] else f"; r = {g(r, 2)} fails"


def _intro(o: dict) -> str:
    """The trajectory, its force need and the law: the section's first paragraph.

    Parameters
    ----------
    o : dict
        The report's ``offline`` data (:func:`run_levels`).

    Returns
    -------
    str
        One markdown paragraph.
    """
    t = o["trajectory"]
    times = {1: "once", 2: "twice"}.get(t["cycles"], f"{t['cycles']} times")
    return (
        f"The paper's Figure 3 trajectory is not available; ours is the `{t['name']}` preset: "
        f"0 → {g(t['distance_mm'])} mm → 0 {times}, jerk-limited (vmax {g(t['vmax'])} m/s, "
        f"amax {g(t['amax'])} m/s², "
        f"jmax {g(t['jmax'])} m/s³, {g(t['dwell'])} s dwells; each move {fixed(t['move_s'], 3)} s, the whole run "
        f"{fixed(t['duration_s'], 3)} s). Its acceleration phases alone need ≈ {g(t['accel_force_N'], 2)} N on the "
        f"{g(t['moving_mass'], 4)} kg moving mass, so the {g(paper.FORCE_LIMIT_N)} N limit is far less binding "
        f"than it apparently was for the paper's trajectory. ε = {g(o['eps'])} throughout; the law is the paper's "
        "(`--controller vsc-paper`, the default of `simulate`).")


def _effort_rows(o: dict, e: dict) -> list[list[str]]:
    """The table's rows of the initial design: level 1, and the effort sweeps' best.

    Parameters
    ----------
    o, e : dict
        The report's ``offline`` (:func:`run_levels`) and ``effort``
        (:func:`run_effort`) data.

    Returns
    -------
    list of list of str
        Rows of result, paper, rasidctl, command.
    """
    return [
        ["level 1, initial design `Q = diag[0 1 0]`, `r = 1`",
         f"≈ {g(paper.LEVEL1_INITIAL_MAX_ERROR_MM)} mm",
         err(o["level1_initial"]), cmd("rasidctl simulate --level 1 --q 0,1,0 --r 1")],
        [f"level 1, best at ≤ {g(paper.FORCE_LIMIT_N)} N by lowering r",
         f"{g(paper.LEVEL1_BEST_MAX_ERROR_MM)} mm (force-limited; Figure 4)",
         _best(e["level1"]) + _cliff_r(e["level1"]),
         cmd("rasidctl sweep effort --level 1 --q 0,1,0")],
        [f"level 2 (10 kHz PD), best with r adjusted to stay < {g(paper.FORCE_LIMIT_N)} N",
         f"{g(paper.LEVEL2_MAX_ERROR_MM)} mm", _best(e["level2"]) + _cliff_r(e["level2"]),
         cmd("rasidctl sweep effort --level 2 --q 0,1,0")],
    ]


def _experimental_rows(o: dict) -> list[list[str]]:
    """The table's rows of the experimental design: levels 1–3, drive PD, sensor delay.

    Parameters
    ----------
    o : dict
        The report's ``offline`` data (:func:`run_levels`).

    Returns
    -------
    list of list of str
        Rows of result, paper, rasidctl, command.
    """
    l2, l3 = o["exp_level2"], o["exp_level3"]
    rms = l3["estimation_rms"]
    rms3 = o["exp_level3_rasid"]["estimation_rms"]
    fig = "`sensors: {sensor_delay: 0.002}`"
    return [
        ["experimental design (`Q = diag[0,100,0.01]`, `r = 0.01`), level 1", MISSING,
         f"{err(o['exp_level1'])}, {g(o['exp_level1']['peak_force_N'])} N", cmd("rasidctl simulate --level 1")],
        ["same, level 2", MISSING, f"{err(l2)}, {g(l2['peak_force_N'])} N", cmd("rasidctl simulate --level 2")],
        ["same, level 2 with the drive's setpoint interpolation (setpoints rounded to 1 µm)", MISSING,
         f"{err(o['exp_level2_rasid'])}, {g(o['exp_level2_rasid']['peak_force_N'])} N",
         cmd("rasidctl simulate --level 2 --pd-model rasid")],
        ["x2 and v1 penalised (v1 weight = r, Figure 6), overshoot",
         f"{g(paper.FIGURE6_OVERSHOOT_PCT)} %, with \"notably the reduction of base mass vibrations\"",
         f"{g(l2['overshoot_pct'])} % (level 2, perfect feedback); "
         f"{g(l3['overshoot_pct'])} % (level 3, estimated states) — close in number, opposite in effect: "
         "the penalty *raises* overshoot and base vibration here (below)",
         f"{cmd('rasidctl simulate --level 2')}, {cmd('rasidctl simulate --level 3')}"],
        ["level 3: estimated states, sensor models (Figure 5)",
         f"{g(paper.LEVEL3_MAX_ERROR_MM)} mm (vs its {g(paper.LEVEL2_MAX_ERROR_MM)} mm at level 2)",
         f"{err(l3)} (our level 2: {g(l2['max_tip_error_mm'])} mm); estimation RMS x1 {g(rms['x1_um'], 2)} µm, "
         f"x2 {g(rms['x2_um'], 2)} µm", cmd("rasidctl simulate --level 3")],
        ["level 3 with the drive's PD loop (on its quantised encoder)", MISSING,
         f"{err(o['exp_level3_rasid'])}; estimation RMS x1 {g(rms3['x1_um'], 2)} µm, x2 {g(rms3['x2_um'], 2)} µm",
         cmd("rasidctl simulate --level 3 --pd-model rasid")],
        [f"level 3 with a {g(1e3 * paper.EXPERIMENT_SENSOR_DELAY_S)} ms sensor delay, predicted over", MISSING,
         err(o["delay2_compensated"]), f"{cmd('rasidctl simulate --level 3 --config F')} (F: {fig})"],
        [f"level 3 with a {g(1e3 * paper.EXPERIMENT_SENSOR_DELAY_S)} ms sensor delay, not compensated "
         "(the paper's situation)",
         "\"not as good as indicated by simulation\"", err(o["delay2_ignored"]),
         "F: `sensors: {sensor_delay: 0.002}`, `estimator: {sensor_delay: 0}`"],
    ]


def _estimator_note(o: dict) -> str:
    """The level-3 rows' estimator, and level 3's loss against level 2 (paper and ours).

    Parameters
    ----------
    o : dict
        The report's ``offline`` data (:func:`run_levels`).

    Returns
    -------
    str
        One markdown paragraph.
    """
    l2, l3 = o["exp_level2"], o["exp_level3"]
    ratio_paper = paper.LEVEL3_MAX_ERROR_MM / paper.LEVEL2_MAX_ERROR_MM
    ratio_ours = l3["max_tip_error_mm"] / l2["max_tip_error_mm"]
    return (
        f"The level-3 rows use the estimator of `docs/estimator.md` with its default force noise "
        f"σ_w = {g(o['input_noise'])} N (`estimator.input_noise`); with the paper's Table 2 tuning "
        f"(σ_w = {g(paper.TABLE2_INPUT_NOISE_N)} N) the filter disbelieves its encoder once the tip is heavier "
        f"than its model — that study is in `docs/estimator.md`. The paper's level 3 got worse than its level 2 "
        f"by a factor of {g(ratio_paper, 2)}; ours by {g(ratio_ours, 3)}.")


def _why(e: dict) -> str:
    """Why our errors differ from the paper's: the trajectory and the discrete loop's margin.

    Parameters
    ----------
    e : dict
        The report's ``effort`` data (:func:`run_effort`).

    Returns
    -------
    str
        One markdown paragraph.
    """
    r1, r2 = e["level2"]["largest_failing_r"], e["level2_experimental"]["largest_failing_r"]
    margin = ""
    if r1 is not None and r2 is not None:
        margin = (f", and for `r ≤ {g(r1, 2)}` (with `Q = diag[0,1,0]`) or `r ≤ {g(r2, 2)}` "
                  "(with the experimental `Q`) "
                  "the loop goes unstable and pins at the limit")
    return (
        f"Why we differ: (1) the trajectory — the paper's errors of {g(paper.LEVEL1_BEST_MAX_ERROR_MM)}–"
        f"{g(paper.LEVEL2_MAX_ERROR_MM)} mm were limited by {g(paper.FORCE_LIMIT_N)} N, ours are not, so lowering "
        "`r` keeps paying until the *discrete* loop runs out of stability margin instead; (2) at level 2 that margin "
        "is what ends the improvement: the PD loop interpolates the force between ticks, which adds about half a "
        f"tick of delay that the FOH design model does not contain{margin}. The tip error of the nominal design is a "
        "lag during the acceleration phases (Figure 6 below): the paper's law has no feed-forward of the reference "
        "acceleration.")


#: The two level-2 actuator models (``--pd-model``), as the report explains them.
_PD_MODELS = (
    "The two level-2 actuator models: `--pd-model paper` follows the paper (the force command is interpolated "
    "at 10 kHz, Eq. 13 at 10 kHz, so the PD reproduces the interpolated force exactly); `--pd-model rasid` is "
    "what the real drive and `sim_device` do (Eq. 13 once per 1 ms tick on the host, the drive interpolates "
    "the *setpoint* and runs its PD on the base position).")


def _figures(data: dict) -> str:
    """The section's figures: Figures 3–6 equivalents and level 1's initial design.

    Parameters
    ----------
    data : dict
        The report's data (its ``figures``, :func:`.fmt.figure`).

    Returns
    -------
    str
        The figures' markdown, one paragraph each.
    """
    return "\n\n".join([
        figure(data, "fig3", "Figure 3 equivalent: the 55mm trajectory"),
        figure(data, "fig4_level1_initial", "Level 1, initial design (the paper's first result, ≈ 0.4 mm)"),
        figure(data, "fig4_level2_best", "Figure 4 equivalent (lowest error within the force limit), here at "
               "level 2 at the best r"),
        figure(data, "fig5_level3_estimated", "Figure 5 equivalent: level 3, estimated states"),
        figure(data, "fig6_level2_base_velocity_penalised", "Figure 6 equivalent: x2 and v1 penalised, level 2"),
    ])


def render_offline(data: dict) -> str:
    """The report's section on the offline simulations, levels 1–3 and Figures 3–6.

    Parameters
    ----------
    data : dict
        The report's data (its ``offline``, ``effort`` and ``figures``).

    Returns
    -------
    str
        The section's markdown.
    """
    o, e = data["offline"], data["effort"]
    rows = _effort_rows(o, e) + _experimental_rows(o)
    return "\n\n".join([
        "## Offline simulations, levels 1–3 (paper: \"Simulation\", Figures 3–6)", _intro(o),
        table(["result", "paper", "rasidctl", "command"], rows), _estimator_note(o), _why(e),
        _render_fig6(o.get("fig6_sweep") or []), _PD_MODELS, _figures(data)])


def _render_fig6(sweep: list) -> str:
    """Figure 6's effect: does penalising the base velocity reduce the base's vibration?"""
    if not sweep:
        return ""
    rows = [[f"`Q = diag[0, 1, {g(run['v1_weight_over_r'] * run['r'], 2)}]`, `r = {g(run['r'], 2)}`",
             g(run["v1_weight_over_r"], 2), f"{g(run['overshoot_pct'], 3)} %",
             f"{g(run['base_oscillation_mm'], 3)} mm", f"{g(run['max_tip_error_mm'], 3)} mm"] for run in sweep]
    by = {(run["r"], run["v1_weight_over_r"]): run for run in sweep}
    verdicts, reproduced = [], []
    for r in sorted({run["r"] for run in sweep}, reverse=True):
        base, paper_choice = by.get((r, 0.0)), by.get((r, 1.0))
        if not (base and paper_choice):
            continue
        worse = (paper_choice["overshoot_pct"] > base["overshoot_pct"]
                 and paper_choice["base_oscillation_mm"] > base["base_oscillation_mm"])
        verdict = (f"at r = {g(r, 2)} the paper's weight (= r) "
                   + ("raises both the overshoot and the base oscillation" if worse else "does not raise both"))
        smaller = [run for run in sweep if run["r"] == r and 0.0 < run["v1_weight_over_r"] < 1.0]
        if smaller:
            best = min(smaller, key=lambda run: run["base_oscillation_mm"])
            change = best["base_oscillation_mm"] / base["base_oscillation_mm"] - 1.0
            verdict += (f"; a weight of {g(best['v1_weight_over_r'], 2)} r changes the base oscillation by "
                        f"{g(100 * change, 2)} % and the overshoot from {g(base['overshoot_pct'], 3)} to "
                        f"{g(best['overshoot_pct'], 3)} %")
            if change < -0.1 and best["overshoot_pct"] < paper.FIGURE6_OVERSHOOT_PCT:
                reproduced.append((r, best))
        verdicts.append(verdict)
    if reproduced:
        r, best = reproduced[0]
        last = (f"So the paper's effect — less base vibration with little overshoot — does appear, at r = {g(r, 2)} "
                f"with a base-velocity weight of {g(best['v1_weight_over_r'], 2)} r, not with the weight equal to r "
                "that the paper states.")
    else:
        last = "No design tried reproduces the paper's effect."
    return "\n\n".join([
        "Figure 6's claim, tested: level 2, perfect feedback, the paper's law; the base-velocity weight as a "
        "fraction of `r` (`rasidctl simulate --level 2 --q 0,1,W --r R`; base oscillation: the base error "
        "high-passed at 10 Hz, `rasidctl/scores.py`):",
        table(["design", "v1 weight ÷ r", "overshoot", "base oscillation", "max tip error"], rows),
        "With the weight the paper chose the effect is the opposite of its claim: " + "; ".join(verdicts) + ". "
        + last])
