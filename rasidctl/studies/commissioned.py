"""The bake-off's new rows: each law commissioned, and each model-based law with the oracle plant.

* **commissioned**: ``rasidctl commission --emulator --clock lockstep --sim-profile P --true … --json``
  per column: one identification, every law verified on the identified plant, every law the same
  identification (:mod:`rasidctl.commission`), scored on the emulator's truth;
* **oracle**: each model-based law (``ff``, ``lqr``, ``vsc``) with the emulator's true parameters in
  its configuration: on the realistic drive the pendulum's values divided by its force constant
  (the commanded-force units the loop works in) and its true drive effects. It is the limit no
  identification can beat with that law. The model-free laws (``pd``, the shapers) keep their tuned
  values whatever the plant, so their oracle is their shipped run.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from rasidctl.config import load_config
from rasidctl.studies.bakeoff import KEYS, PLANT_ERRORS, plant_slug, true_values
from rasidctl.studies.daemon_runs import daemon_run, lockstep_run
from rasidctl.studies.executors import open_executor, run_all

#: The laws an oracle plant changes (their model is the plant; the others keep their tuned values).
MODEL_BASED = ("ff", "lqr", "vsc")
#: The laws commissioning never verifies (the paper's own baselines).
NOT_COMMISSIONED = ("vsc-paper", "pd-paper")


def _true_flags(true: dict) -> list:
    return [flag for name, value in true.items() for flag in ("--true", f"{name}={value:g}")]


def accel_time_constant(effects) -> float:
    """The emulated accelerometer's low-pass as the time constant ``drive.accel_lag`` takes [s]:
    ``1 / (2π f_c)`` of its pole (order 1); of a two-pole filter its low-frequency delay ``2ζ / ω_n``."""
    omega = 2.0 * math.pi * effects.accel_bandwidth
    return 1.0 / omega if effects.accel_filter_order == 1 else 2.0 * effects.accel_damping / omega


def oracle_text(profile: str, true: dict) -> str:
    """The oracle configuration of a column: the true ``plant:`` (and ``drive:``), as YAML.

    On the realistic profile the emulator's own numbers (``sim_device/defaults.yaml``,
    ``realistic:``) as the host would have to know them: the masses, stiffness, damping and
    friction divided by the force constant ``k_f`` (the commanded-force units the loop works in),
    the accelerometer's bias and its low-pass (:func:`accel_time_constant`) as they are."""
    from sim_device.config import load_config as load_emulator_config

    effects = load_emulator_config().realistic
    k_f = effects.force_constant if profile == "realistic" else 1.0
    plant = load_config().plant
    values = {name: getattr(plant, name) for name in ("m1", "m2", "L", "r", "I", "k", "b")}
    values.update(true)
    text = "plant:\n" + "".join(f"  {n}: {v / k_f if n not in ('L', 'r') else v!r}\n" for n, v in values.items())
    if profile == "realistic":
        drive = {"accel_bias": effects.accel_bias, "friction_coulomb": effects.friction_coulomb / k_f,
                 "friction_viscous": effects.friction_viscous / k_f, "accel_lag": accel_time_constant(effects)}
        text += "drive:\n" + "".join(f"  {n}: {v!r}\n" for n, v in drive.items())
    return text


def run_commission(profile: str, plant: str, controllers: tuple, log_dir: str) -> dict:
    """One column's commissioning: its ``--json`` object (``plant``: the identified one) with the
    column (``profile``, ``plant_error``) and the command that made it."""
    true = true_values(load_config(), plant)
    args = ["rasidctl", "commission", "--emulator", "--clock", "lockstep", "--sim-profile", profile,
            *_true_flags(true), "--controllers", ",".join(controllers), "--json"]
    result = daemon_run(args, Path(log_dir), f"commission-{profile}-{plant_slug(plant)}")
    return {**result, "profile": profile, "plant_error": plant, "command": " ".join(args)}


def run_oracle(profile: str, plant: str, law: str, log_dir: str, tmp: str) -> dict:
    """One law's oracle run in a column (the summary's :data:`KEYS`)."""
    true = true_values(load_config(), plant)
    path = Path(tmp) / f"oracle-{profile}-{law}-{plant_slug(plant)}.yaml"
    path.write_text(oracle_text(profile, true), encoding="utf-8")
    args = ["rasidctl", "run", "--clock", "lockstep", "--controller", law, "--sim-profile", profile,
            *_true_flags(true), "--config", str(path), "--json"]
    summary, attempts = lockstep_run(args, Path(log_dir), f"oracle-{profile}-{law}-{plant_slug(plant)}", KEYS)
    return {**summary, "profile": profile, "plant_error": plant, "controller": law, "attempts": attempts}


def commissioned_rows(profiles: tuple, plants: tuple, controllers: tuple, executor: str = "process",
                      jobs: int | None = None, log_dir: Path | None = None) -> dict:
    """The commissionings and the oracle runs of every column (``profiles`` × ``plants``)."""
    laws = tuple(c for c in controllers if c not in NOT_COMMISSIONED)
    oracle_laws = tuple(c for c in laws if c in MODEL_BASED)
    with tempfile.TemporaryDirectory(prefix="rasidctl-commissioned-") as tmp:
        logs = str(log_dir or Path(tmp) / "logs")
        columns = [(profile, plant) for profile in profiles for plant in plants]
        with open_executor(executor, jobs) as pool:
            commissions = run_all(pool, run_commission, [(p, c, laws, logs) for p, c in columns],
                                  "commissionings", progress=False)
            oracles = run_all(pool, run_oracle, [(p, c, law, logs, tmp) for p, c in columns for law in oracle_laws],
                              "oracle runs", progress=False)
    return {"commissioned_laws": list(laws), "oracle_laws": list(oracle_laws), "commissions": commissions,
            "oracles": oracles, "plant_errors": [name for name, _ in PLANT_ERRORS if name in plants]}
