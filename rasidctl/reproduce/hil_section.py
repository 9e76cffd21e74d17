"""Hardware in the loop: the real daemon against the emulated drive (Figure 8).

Each run is the command the report prints, ``rasidctl run --clock lockstep
--controller C --true m2=M --json``, as a child process (the daemon owns
its event loop, signals and garbage-collector policy), scored on the
emulator's ground truth.

The runs go one at a time.  A lockstep run is deterministic only while
the daemon and the emulator are not starved of CPU: measured on this
2-core machine with three busy loops beside it, one run in three tripped
on the daemon's 50 ms link timeout (the emulator process was descheduled)
and one of the force-limited runs (``vsc`` with ``λ = 1``, +10.5 % tip)
completed with a different MSE.  Two runs at once (four busy processes on
two cores) are such a load.  A run that ends with "link lost" (exit 20) is
repeated, up to :data:`rasidctl.studies.daemon_runs.ATTEMPTS` times in all; the report counts repeats.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from rasidctl.reproduce.context import Context, clean
from rasidctl.reproduce.laws_section import LAW_ORDER, tip_masses
from rasidctl.studies import daemon_runs
from rasidctl.reproduce.fmt import at_limit, by_name, figure, g, mass_header, ok, ratio_text, ratios, run_cell, span, table
from rasidctl.method import paper
from rasidctl.reproduce.laws_section import HIL_TEXT

#: Keys of the daemon's ``--json`` summary kept in the report.
SUMMARY_KEYS = (
    "exit_code", "exit_reason", "max_tip_error_mm", "rms_tip_error_mm", "tip_mse_mm2", "peak_force_N",
    "ticks", "missed_ticks", "delay_ticks", "reply_latency_us_p50", "reply_latency_us_p99", "scored_on",
)
#: Wall-clock measurements: meaningful for realtime runs only (lockstep waits for the host).
LATENCY_KEYS = ("reply_latency_us_p50", "reply_latency_us_p99")
#: Our law with the paper's deadbeat reaching (λ = 1), as a ``--config`` file.
REACHING_RATE_1_YAML = "control:\n  reaching_rate: 1.0\n"


def run_command(controller: str, m2: float | None, clock: str, config: str | None = None) -> list[str]:
    """The ``rasidctl run`` arguments of one run (``m2`` None: the nominal plant)."""
    args = ["rasidctl", "run", "--clock", clock, "--controller", controller]
    if config is not None:
        args += ["--config", config]
    if m2 is not None:
        args += ["--true", f"m2={m2:g}"]
    return args + ["--json"]


def _keys(args: list[str]) -> tuple:
    """The summary keys the report keeps of a run (no wall-clock ones for lockstep)."""
    return SUMMARY_KEYS if "lockstep" not in args else tuple(k for k in SUMMARY_KEYS if k not in LATENCY_KEYS)


def daemon_run(args: list[str], log_dir: Path, name: str) -> dict:
    """One ``rasidctl run …`` as a child process (:func:`rasidctl.studies.daemon_runs.daemon_run`):
    the report's keys of its summary, or why it failed."""
    return clean(daemon_runs.daemon_run(args, log_dir, name, _keys(args)))


def lockstep_run(args: list[str], log_dir: Path, name: str) -> tuple[dict, int]:
    """A lockstep run, repeated after a lost link (:func:`rasidctl.studies.daemon_runs.lockstep_run`)."""
    summary, attempts = daemon_runs.lockstep_run(args, log_dir, name, _keys(args))
    return clean(summary), attempts


def run_lockstep(ctx: Context, log_dir: Path) -> dict:
    """Every law × the paper's three tip masses, lockstep, one run at a time.

    Also our law with ``control.reaching_rate: 1`` (``vsc_reaching_rate_1``),
    the variant the offline laws table shows to be better than the default.
    """
    masses = tip_masses(ctx.config)
    results: dict = {}
    repeated = 0
    with tempfile.TemporaryDirectory(prefix="rasidctl-reproduce-") as tmp:
        lam1 = str(Path(tmp) / "reaching_rate_1.yaml")
        Path(lam1).write_text(REACHING_RATE_1_YAML, encoding="utf-8")
        jobs = [(law, m2, None) for law in LAW_ORDER for m2 in masses] + [("vsc", m2, lam1) for m2 in masses]
        done = ctx.progress.counter(len(jobs), "daemon runs")
        for n, (law, m2, config) in enumerate(jobs, start=1):
            name = f"lockstep-{law}{'-lambda1' if config else ''}-m2={m2:g}"
            summary, attempts = lockstep_run(run_command(law, m2, "lockstep", config), log_dir, name)
            results[(law, m2, config is not None)] = summary
            repeated += attempts - 1
            done(n)
    laws = [{"controller": law, "runs": [{"m2": m2, **results[(law, m2, False)]} for m2 in masses]}
            for law in LAW_ORDER]
    return {"masses": masses, "command": "rasidctl run --clock lockstep --controller C --true m2=M --json",
            "laws": laws, "vsc_reaching_rate_1": [{"m2": m2, **results[("vsc", m2, True)]} for m2 in masses],
            "repeated_after_link_loss": repeated}


def run_margin(ctx: Context, log_dir: Path) -> dict:
    """Our law in the loop for each reaching rate λ × true tip mass.

    The trade-off behind the default ``control.reaching_rate``: a larger λ
    tracks better at the nominal tip but asks for more force, and where the
    tip is far from the model it saturates or trips first.  Lockstep, one
    run at a time, each ``rasidctl run --clock lockstep --config F --true
    m2=M --json`` with F: ``control: {reaching_rate: λ}``.
    """
    rates, factors = ctx.settings.margin_rates, ctx.settings.margin_factors
    nominal = ctx.config.plant.m2
    masses = [round(nominal * f, 3) for f in factors]
    rows = []
    repeated = 0
    done = ctx.progress.counter(len(rates) * len(masses), "daemon runs")
    n = 0
    with tempfile.TemporaryDirectory(prefix="rasidctl-reproduce-") as tmp:
        for rate in rates:
            config = str(Path(tmp) / f"reaching_rate_{rate:g}.yaml")
            Path(config).write_text(f"control:\n  reaching_rate: {rate!r}\n", encoding="utf-8")
            runs = []
            for m2 in masses:
                name = f"margin-lambda{rate:g}-m2={m2:g}"
                summary, attempts = lockstep_run(run_command("vsc", m2, "lockstep", config), log_dir, name)
                runs.append({"m2": m2, **summary})
                repeated += attempts - 1
                n += 1
                done(n)
            rows.append({"reaching_rate": rate, "runs": runs})
    return {"factors": list(factors), "masses": masses, "rows": rows, "repeated_after_link_loss": repeated,
            "command": "rasidctl run --clock lockstep --config F --true m2=M --json",
            "default_rate": ctx.config.control.reaching_rate}


def run_realtime(ctx: Context, log_dir: Path, controller: str = "vsc") -> dict:
    """``rasidctl run --json`` with the realtime clock, one run after the other."""
    count = ctx.settings.realtime_runs
    runs = []
    done = ctx.progress.counter(count, "realtime runs")
    for i in range(count):
        args = ["rasidctl", "run", "--controller", controller, "--json"]
        runs.append(daemon_run(args, log_dir, f"realtime-{controller}-{i + 1}"))
        done(i + 1)
    return {"controller": controller, "runs": runs, "command": f"rasidctl run --controller {controller} --json"}


# ------------------------------------------------------------------ render

def render_hil(data: dict) -> str:
    h = data["hil"]
    laws = by_name(h)
    pd = laws["pd-paper"]
    increases = paper.TIP_MASS_INCREASES_PCT
    header = ["controller"] + mass_header(h["masses"], increases) + ["MSE vs pd-paper (per tip mass)"]
    rows = [[HIL_TEXT[law["controller"]]] + [run_cell(r, force=True) for r in law["runs"]]
            + [ratio_text(ratios(law, pd))] for law in h["laws"]]
    lam1 = {"controller": "vsc", "runs": h["vsc_reaching_rate_1"]}
    rows.append(["`vsc` with λ = 1 (`--config F`, F: `control: {reaching_rate: 1.0}`)"]
                + [run_cell(r, force=True) for r in lam1["runs"]] + [ratio_text(ratios(lam1, pd))])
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


def _margin_cell(run: dict) -> str:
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
              else g(row["reaching_rate"]))] + [_margin_cell(r) for r in row["runs"]] for row in m["rows"]]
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
