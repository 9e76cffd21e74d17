"""Tuning a law's own parameters: seeded differential evolution on the level-3 simulation.

The procedure behind ``rasidctl tune --controller NAME`` and the ``tuned:``
section of ``rasidctl/config/defaults.yaml`` — the same for every law, ours and the
competitors, so that the bake-off compares laws tuned with equal care:

* **the plants** — the nominal plant and the bake-off's plant errors that a
  user cannot know in advance: the +15.8 % tip and the beam's stiffness
  ±20 % (:data:`TUNING_PLANTS`);
* **the simulation** — level 3 with the drive's PD model
  (``simulate_config(…, 3, …, pd_model="rasid")``: sensors, the delayed
  camera, the estimator, the 10 kHz PD with its 1 µm encoder), whose tip MSE
  agrees with the daemon against the emulator in lockstep (e.g. ``ff``
  7.36e-7 mm² both);
* **the cost** — the mean over the plants of ``log10(tip MSE [mm²])``; a
  candidate that diverges, reaches the force limit in any tick, chatters
  (rms of the commanded force's second difference beyond
  :data:`CHATTER_LIMIT_N`) or sets the drive's PD loop below
  :data:`DRIVE_DAMPING_MIN` damping costs :data:`REJECTED` — the force
  limit and the margins (the plant errors, the drive's damping) are
  constraints, not trade-offs;
* **the optimiser** — :func:`scipy.optimize.differential_evolution`, seeded,
  Latin-hypercube initialisation, in the parameters' own (log where they span
  decades) coordinates within :data:`TABLE`'s bounds, the default as one
  member of the first population (so tuning can only improve on it), the
  population evaluated on the studies executors.

* **the gate** — the tuned law then runs in the loop, the daemon against
  the emulator in lockstep, on the ideal *and the realistic* drive
  (:data:`VERIFY_RUNS`); it is accepted only if every run completes within
  the force limit (:func:`accepted`). The simulation has no friction and no
  second mode: a tuning that breaks on the realistic drive is kept out.

The result is a ``tuned:`` layer (:func:`layer_for`) that ``load_config(law=…)``
applies over the defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rasidctl.config import Config, config_to_dict, load_config
from rasidctl.errors import InputError
from rasidctl.studies.bakeoff import AT_LIMIT_N, completed
from rasidctl.studies.executors import open_executor
from rasidctl.method.trajectory import resolve

#: Cost of a rejected candidate (diverged, at the force limit, chattering): above any log10(MSE) seen.
REJECTED = 10.0
#: rms of the commanded force's tick-to-tick second difference above which a law chatters [N]
#: (the paper's law: 7.9 N; our default VSC 3.8 N; LQR 2.1 N; level 3, nominal).
CHATTER_LIMIT_N = 10.0
#: Smallest damping ratio allowed of any mode of the drive's own PD loop on the model (the base servo
#: and the beam under the drive's PD; the defaults: 0.45 and 0.078). Without it the laws of the drive's
#: PD alone tune the servo to ζ ≈ 0.02 at 59 Hz: the nominal MSE improves, and a real drive rings.
DRIVE_DAMPING_MIN = 0.05
#: (drive profile, plant error) of the acceptance runs in the loop (``rasidctl tune --verify``).
VERIFY_RUNS = (("ideal", "nominal"), ("ideal", "m2 +15.8 %"), ("realistic", "nominal"), ("realistic", "m2 +15.8 %"))
#: (name, true-plant factors) the cost averages over.
TUNING_PLANTS = (("nominal", {}), ("m2 +15.8 %", {"m2": 1.158}), ("k −20 %", {"k": 0.8}), ("k +20 %", {"k": 1.2}))


@dataclass(frozen=True)
class Parameter:
    """One tuned value: a configuration key (``section.key`` or ``section.key[i]``) and its bounds.

    ``log``: searched in log10 (positive values spanning decades).
    """

    key: str
    low: float
    high: float
    log: bool = True

    def to_search(self, value: float) -> float:
        return math.log10(value) if self.log else value

    def from_search(self, coordinate: float) -> float:
        return 10.0 ** coordinate if self.log else coordinate

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.to_search(self.low), self.to_search(self.high))


_PD = (Parameter("pd.kp", 3e4, 1.5e6), Parameter("pd.kd", 100.0, 6000.0))
_SHAPER = _PD + (Parameter("control.shaper_hz", 15.0, 60.0), Parameter("control.shaper_damping", 0.0, 0.3, log=False))
_SURFACE = (Parameter("design.q[1]", 1.0, 1e6), Parameter("design.q[2]", 1e-4, 10.0), Parameter("design.r", 1e-5, 1.0),
            Parameter("design.eps", 0.1, 20.0))

#: Each law's own parameters. The drive's gains belong to the laws of the drive's PD
#: alone (the drive is set up for them, as for any servo); the state-feedback laws keep
#: the drive's gains and tune their own weights.
TABLE: dict[str, tuple[Parameter, ...]] = {
    "pd": _PD + (Parameter("control.pd_accel_ff", 8.0, 14.0, log=False),),
    "ff": _PD,
    "shaper-zv": _SHAPER, "shaper-zvd": _SHAPER, "shaper-ei": _SHAPER, "shaper-mzv": _SHAPER,
    "lqr": (Parameter("control.lqr_q[1]", 1e4, 1e10), Parameter("control.lqr_q[2]", 1e-3, 1e3),
            Parameter("control.lqr_q[3]", 1e-4, 1e3), Parameter("control.lqr_r", 1e-6, 1e-1)),
    "vsc": _SURFACE + (Parameter("control.reaching_rate", 0.05, 1.0, log=False),),
    "vsc-paper": _SURFACE,
}


class TuningError(InputError):
    """A law that has nothing to tune, or a budget out of range."""


def _split(key: str) -> tuple[str, str, int | None]:
    section, name = key.split(".", 1)
    if name.endswith("]"):
        name, index = name[:-1].split("[")
        return section, name, int(index)
    return section, name, None


def current_value(config: Config, parameter: Parameter) -> float:
    """The value ``config`` holds for ``parameter`` (a diagonal element of a weight matrix for ``design.q``);
    a ``null`` (computed) value is the one the law computes (the shapers' beam mode, the
    feed-forward mass m1 + m2)."""
    section, name, index = _split(parameter.key)
    value = getattr(getattr(config, section), name)
    if value is None and section == "control" and name.startswith("shaper_"):
        from rasidctl.method.laws import shaper_mode

        frequency, damping = shaper_mode(config)
        value = frequency if name == "shaper_hz" else damping
    elif value is None and section == "control" and name == "pd_accel_ff":
        from rasidctl.method.laws import feedforward_mass

        value = feedforward_mass(config)
    if index is None:
        return float(value)
    item = value[index]
    if isinstance(item, (list, tuple)):  # a full matrix: its diagonal
        item = item[index]
    return float(item)


def layer_for(config: Config, parameters, values) -> dict:
    """The override layer setting ``parameters`` to ``values`` (vectors and matrices completed from ``config``)."""
    layer: dict = {}
    plain = config_to_dict(config)
    for parameter, value in zip(parameters, values):
        section, name, index = _split(parameter.key)
        target = layer.setdefault(section, {})
        if index is None:
            target[name] = float(value)
            continue
        if name not in target:
            base = plain[section][name]
            if base and isinstance(base[0], (list, tuple)):  # a matrix: keep its diagonal (tuning is diagonal)
                base = [row[i] for i, row in enumerate(base)]
            target[name] = [float(v) for v in base]
        target[name][index] = float(value)
    return layer


def _clip(parameter: Parameter, value: float) -> float:
    return min(max(value, parameter.low), parameter.high)


def drive_damping(config: Config) -> float:
    """The smallest damping ratio of the oscillatory modes of the drive's PD loop on the model:
    eigenvalues of ``A − B [kp 0 kd 0]`` (Eq. 4, continuous)."""
    from rasidctl.method.shaping import pd_closed_loop

    poles = np.linalg.eigvals(pd_closed_loop(config.plant, config.pd))
    ratios = [-p.real / abs(p) for p in poles if p.imag > 0.0]
    return min(ratios) if ratios else 1.0


def cost(law: str, layer: dict, trajectory_name: str = "55mm") -> tuple[float, list[dict]]:
    """The tuning cost of ``law`` with override ``layer`` (module docstring), and each plant's scores."""
    from rasidctl.errors import RasidctlError
    from rasidctl.sim.loop import simulate_config

    try:
        config = load_config(overrides=[("rasidctl tune", layer)], law=law)
        trajectory = resolve(trajectory_name, config)
    except RasidctlError as exc:
        return REJECTED, [{"rejected": f"configuration: {exc}"}]
    damping = drive_damping(config)
    if damping < DRIVE_DAMPING_MIN:
        return REJECTED, [{"rejected": f"the drive's PD loop has a mode with damping {damping:.3g} "
                                       f"< {DRIVE_DAMPING_MIN:g}"}]
    scores, total = [], 0.0
    for name, factors in TUNING_PLANTS:
        true = config.plant.scaled(**factors) if factors else None
        try:
            result = simulate_config(config, 3, trajectory, true, pd_model="rasid", controller=law)
        except (RasidctlError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            return REJECTED, scores + [{"plant": name, "rejected": f"{type(exc).__name__}: {exc}"}]
        m = result.metrics
        force = np.asarray(result.force, dtype=float)
        chatter = float(np.sqrt(np.mean(np.diff(force, 2) ** 2))) if force.size > 2 else 0.0
        score = {"plant": name, "tip_mse_mm2": m["tip_mse_mm2"], "peak_force_N": m["peak_force_N"],
                 "saturated_ticks": m["saturated_ticks"], "chatter_N": chatter, "diverged": m["diverged"]}
        scores.append(score)
        mse = m["tip_mse_mm2"]
        at_limit = m["saturated_ticks"] > 0 or m["peak_force_N"] >= config.actuator.force_limit - AT_LIMIT_N
        if m["diverged"] or at_limit or chatter > CHATTER_LIMIT_N or not (mse > 0 and math.isfinite(mse)):
            return REJECTED, scores
        total += math.log10(mse)
    return total / len(TUNING_PLANTS), scores


def accepted(runs: list[dict], force_limit: float) -> bool:
    """The acceptance gate of a tuning: every run in the loop (:data:`VERIFY_RUNS`) completed within
    the force limit (:func:`rasidctl.studies.bakeoff.completed`, the bake-off's criterion). The model
    has no friction nor second mode; the realistic drive has, and a tuning that breaks there is not a
    tuning for a real machine."""
    return bool(runs) and all(completed(run, force_limit) for run in runs)


def _evaluate(x, law: str, parameters: tuple, base_layer_config: Config) -> float:
    values = [_clip(p, p.from_search(c)) for p, c in zip(parameters, x)]
    return cost(law, layer_for(base_layer_config, parameters, values))[0]


class _Objective:
    """Picklable ``f(x)`` for the process pool."""

    def __init__(self, law: str, parameters: tuple, config: Config) -> None:
        self.law, self.parameters, self.config = law, parameters, config

    def __call__(self, x) -> float:
        return _evaluate(x, self.law, self.parameters, self.config)


def tune(law: str, generations: int = 8, popsize: int = 5, seed: int = 0, executor: str = "process",
         jobs: int | None = None) -> dict:
    """Tune ``law`` (:data:`TABLE`); the default's and the best candidate's values, costs and scores.

    ``popsize`` is per parameter (scipy's convention): each generation
    evaluates ``popsize × len(parameters)`` candidates, each on
    ``len(TUNING_PLANTS)`` level-3 simulations.
    """
    if law not in TABLE:
        raise TuningError(f"{law!r} has no tuned parameters; one of {', '.join(TABLE)}")
    if not 1 <= generations <= 1000 or not 2 <= popsize <= 100:
        raise TuningError(f"generations must be 1..1000 and popsize 2..100, got {generations} and {popsize}")
    parameters = TABLE[law]
    config = load_config(law=law)
    default = [current_value(config, p) for p in parameters]
    default_cost, default_scores = cost(law, layer_for(config, parameters, default))
    bounds = [p.bounds for p in parameters]
    rng = np.random.default_rng(seed)
    size = max(5, popsize * len(parameters))  # scipy needs more than 4 members
    from scipy.optimize import differential_evolution  # here, not at the top: the import is 0.2 s
    from scipy.stats import qmc                          # of every rasidctl start otherwise

    unit = qmc.LatinHypercube(d=len(parameters), seed=rng).random(size)
    population = np.array([lo + u * (hi - lo) for u, (lo, hi) in zip(unit.T, bounds)]).T
    population[0] = [p.to_search(_clip(p, v)) for p, v in zip(parameters, default)]
    with open_executor(executor, jobs) as pool:
        found = differential_evolution(
            _Objective(law, parameters, config), bounds, maxiter=generations, popsize=popsize, init=population,
            seed=seed, polish=False, tol=0.0, atol=0.0, updating="deferred", workers=pool.map,
        )
    best = [float(f"{_clip(p, p.from_search(c)):.4g}") for p, c in zip(parameters, found.x)]  # as stored
    best_cost, best_scores = cost(law, layer_for(config, parameters, best))
    if best_cost > default_cost:  # the rounding lost it, or nothing beat the default: keep the default
        best, best_cost, best_scores = default, default_cost, default_scores
    return {
        "controller": law, "parameters": [p.key for p in parameters],
        "default": {"values": default, "cost": default_cost, "scores": default_scores},
        "best": {"values": best, "cost": best_cost, "scores": best_scores},
        "layer": layer_for(config, parameters, best), "evaluations": int(found.nfev),
        "generations": generations, "popsize": popsize, "seed": seed,
        "plants": [name for name, _ in TUNING_PLANTS],
    }
