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
