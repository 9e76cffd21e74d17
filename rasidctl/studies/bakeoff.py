"""The bake-off: every law against the emulated drive, in the loop, on every plant error.

Each cell is the real daemon against the emulator in lockstep,
``rasidctl run --clock lockstep --controller C --sim-profile P --true … --json``
(a child process per run, :mod:`rasidctl.studies.daemon_runs`), scored on
the emulator's ground truth. The laws run with their tuned parameters
(``tuned:`` in ``rasidctl/config/defaults.yaml``, written by ``rasidctl tune``);
the emulated drive is configured with the PD gains each law's configuration
names, as a user would set up the drive for the law.

Columns: the drive profile (``ideal``: the host's model but for the plant
error; ``realistic``: friction, cogging, a force-constant error, a second
beam mode, accelerometer bias and bandwidth, camera jitter — none of which
the host's model knows, docs/emulator.md) × the plant error (nominal, the
paper's two heavier tips, the beam stiffness ±20 %, two corners of the paper's Table 3;
the held-out ones, :data:`HELD_OUT`, are apart from the tuning's plants). The shapers also run
with their frequency mis-set by ±10 %. Per column the report names the best
competitor (lowest tip MSE among the runs that completed within the force
limit) and our law's ratio to it.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import yaml

from rasidctl.config import Config, load_config
from rasidctl.method.laws import shaper_mode
from rasidctl.studies.daemon_runs import lockstep_run
from rasidctl.studies.executors import open_executor, run_all

#: The competitors a user would pick instead of ours.
COMPETITORS = ("pd", "shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv", "ff", "lqr", "vsc-paper")
OURS = "vsc"
SHAPERS = ("shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv")
PROFILES = ("ideal", "realistic")
#: The corner of the paper's Table 3 where its three tight ranges end together (tip mass ≤ 105 %,
#: beam length ≤ 102 %, inertia ≥ 96 %: the directions its law stands least).
TIGHT_CORNER = "m2 +5 %, L +2 %, I −4 %"
#: The corner of Table 3's base-mass and stiffness ranges at their upper ends (m1 ≤ 140 %, k ≤ 135 %):
#: a heavier carriage and a stiffer beam than the model's.
HEAVY_CORNER = "m1 +40 %, k +35 %"
#: (column name, true-plant factors) of the plant errors: the paper's two heavier tips
#: (to the gram, as rasidctl.reproduce.laws_section), the beam's stiffness ±20 % and two
#: corners of the paper's Table 3.
PLANT_ERRORS = (("nominal", {}), ("m2 +10.5 %", {"m2": 1.105}), ("m2 +15.8 %", {"m2": 1.158}),
                ("k −20 %", {"k": 0.8}), ("k +20 %", {"k": 1.2}),
                (TIGHT_CORNER, {"m2": 1.05, "L": 1.02, "I": 0.96}), (HEAVY_CORNER, {"m1": 1.4, "k": 1.35}))
#: The columns no law was tuned on (:data:`rasidctl.studies.tuning.TUNING_PLANTS` are the others):
#: the test set, apart from the tuning's training set.
HELD_OUT = ("m2 +10.5 %", TIGHT_CORNER, HEAVY_CORNER)
#: Mis-set factors of a shaper's frequency.
SHAPER_MISSET = (0.9, 1.1)
#: Summary keys kept per run.
KEYS = ("exit_code", "exit_reason", "tip_mse_mm2", "max_tip_error_mm", "peak_force_N", "force_limit_ticks",
        "scored_ticks", "ticks")
#: A peak force this close to the limit counts as reaching it [N].
AT_LIMIT_N = 0.1
#: The goal of issue 14: our tip MSE at most this fraction of the best competitor's, in every column.
GOAL_RATIO = 0.5


@dataclass(frozen=True)
class Cell:
    """One run of the grid."""

    controller: str
    profile: str
    plant: str
    misset: float | None = None  # shaper frequency factor, None: as configured

    @property
    def name(self) -> str:
        mis = "" if self.misset is None else f", f ×{self.misset:g}"
        return f"{self.controller} / {self.profile} / {self.plant}{mis}"

    @property
    def slug(self) -> str:
        """A file-name-safe name (for the run's log)."""
        mis = "" if self.misset is None else f"-f{self.misset:g}"
        return f"{self.controller}-{self.profile}-{plant_slug(self.plant)}{mis}"


def plant_slug(plant: str) -> str:
    """A plant error's column name, file-name-safe (``"m2 +15.8 %"`` → ``"m2p15.8pct"``)."""
    return plant.replace(" ", "").replace("%", "pct").replace("−", "-").replace("+", "p").replace(",", "_")


def cells(controllers=COMPETITORS + (OURS,), profiles=PROFILES, plants=tuple(name for name, _ in PLANT_ERRORS),
          misset=SHAPER_MISSET, misset_plants=("nominal",)) -> list[Cell]:
    """The grid: every controller × profile × plant error, plus the shapers with their
    frequency mis-set by each factor of ``misset`` on the plant errors ``misset_plants``."""
    out = [Cell(c, p, name) for c in controllers for p in profiles for name in plants]
    out += [Cell(c, p, name, f) for c in controllers if c in SHAPERS for p in profiles for name in misset_plants
            for f in misset]
    return out


def true_values(config: Config, plant: str) -> dict:
    """The true plant parameters of a column, ``{name: value}`` (``--true NAME=VALUE``, to 3 decimals): the
    column's factors on ``config``'s plant — the configured one, not a law's ``tuned:`` model
    (``load_config()``, not ``load_config(law=…)``: a law may tune its model, never the truth)."""
    factors = dict(PLANT_ERRORS)[plant]
    return {name: round(getattr(config.plant, name) * factor, 3) for name, factor in sorted(factors.items())}


def command(config: Config, cell: Cell, config_file: str | None = None) -> list[str]:
    """The ``rasidctl run`` arguments of a cell (as the report prints it)."""
    args = ["rasidctl", "run", "--clock", "lockstep", "--controller", cell.controller]
    if cell.profile != "ideal":
        args += ["--sim-profile", cell.profile]
    for name, value in true_values(config, cell.plant).items():
        args += ["--true", f"{name}={value:g}"]
    if config_file is not None:
        args += ["--config", config_file]
    return args + ["--json"]


def misset_layer(config: Config, factor: float) -> dict:
    """A ``--config`` layer with the shapers' frequency ``factor`` × the configured one."""
    frequency, damping = shaper_mode(config)
    return {"control": {"shaper_hz": round(frequency * factor, 4), "shaper_damping": round(damping, 5)}}


def run_cell(cell: Cell, log_dir: str, tmp: str) -> dict:
    """One cell: ``rasidctl run`` in lockstep on the law's own configuration (the defaults
    with its ``tuned:`` section), repeated after a lost link; its summary."""
    config = load_config(law=cell.controller)  # the law's, for its shaper; the truth is the untuned plant's
    config_file = None
    if cell.misset is not None:
        config_file = str(Path(tmp) / f"misset-{cell.controller}-{cell.misset:g}.yaml")
        Path(config_file).write_text(yaml.safe_dump(misset_layer(config, cell.misset)), encoding="utf-8")
    args = command(load_config(), cell, config_file)
    summary, attempts = lockstep_run(args, Path(log_dir), cell.slug, KEYS)
    shown = args if config_file is None else args[:-3] + ["--config", "F", "--json"]
    return {"cell": asdict(cell), "command": " ".join(shown), "attempts": attempts, **summary}


def completed(run: dict, force_limit: float) -> bool:
    """A daemon run that completed the trajectory within the force limit: exit 0, scored, no tick
    at the limit (``force_limit_ticks``) and a peak below it by more than :data:`AT_LIMIT_N` (the
    drive's PD sub-steps clamp there, which the law's own count does not see)."""
    mse = run.get("tip_mse_mm2")
    return (run.get("exit_code") == 0 and mse is not None and math.isfinite(mse)
            and not run.get("force_limit_ticks") and (run.get("peak_force_N") or 0.0) < force_limit - AT_LIMIT_N)


def summarise(runs: list[dict], force_limit: float, ours: str = OURS) -> dict:
    """Per column (profile, plant error): the best competitor, ours, and ``ours ÷ best``.

    The best competitor is the lowest tip MSE among the other laws' runs (the
    mis-set shapers not included) that completed within the force limit.
    """
    columns = []
    for profile in PROFILES:
        for plant, _ in PLANT_ERRORS:
            here = [r for r in runs if r["cell"]["profile"] == profile and r["cell"]["plant"] == plant
                    and r["cell"]["misset"] is None]
            if not here:
                continue
            rivals = [r for r in here if r["cell"]["controller"] != ours and completed(r, force_limit)]
            best = min(rivals, key=lambda r: r["tip_mse_mm2"], default=None)
            mine = next((r for r in here if r["cell"]["controller"] == ours), None)
            mine_ok = mine is not None and completed(mine, force_limit)
            ratio = mine["tip_mse_mm2"] / best["tip_mse_mm2"] if best is not None and mine_ok else None
            columns.append({"profile": profile, "plant": plant,
                            "best": None if best is None else best["cell"]["controller"],
                            "best_mse": None if best is None else best["tip_mse_mm2"],
                            "ours_mse": mine.get("tip_mse_mm2") if mine_ok else None,
                            "ours_completed": mine_ok, "ratio": ratio, "held_out": plant in HELD_OUT})
    met = [c for c in columns if c["ratio"] is not None and c["ratio"] <= GOAL_RATIO]
    return {"columns": columns, "goal_ratio": GOAL_RATIO, "goal_met_columns": len(met),
            "goal_met": bool(columns) and len(met) == len(columns)}


def bakeoff(grid: list[Cell], force_limit: float, executor: str = "process", jobs: int | None = None,
            log_dir: Path | None = None, progress: bool = True) -> dict:
    """Run ``grid`` on the studies executors; the runs and :func:`summarise`."""
    with tempfile.TemporaryDirectory(prefix="rasidctl-bakeoff-") as tmp:
        logs = str(log_dir or Path(tmp) / "logs")
        tasks = [(cell, logs, str(Path(tmp) / f"cell{i}")) for i, cell in enumerate(grid)]
        for _, _, cell_tmp in tasks:
            Path(cell_tmp).mkdir()
        with open_executor(executor, jobs) as pool:
            runs = run_all(pool, run_cell, tasks, "bake-off runs", progress=None if progress else False)
    return {"runs": runs, **summarise(runs, force_limit)}
