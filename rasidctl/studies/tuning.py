"""Tuning a law's own parameters: seeded differential evolution on the level-3 simulation.

The procedure behind ``rasidctl tune --controller NAME`` and the ``tuned:``
section of ``rasidctl/config/defaults.yaml`` — the same for every law, ours and the
competitors, so that the bake-off compares laws tuned with equal care:

* **the plants** — the nominal plant and the bake-off's plant errors that a
  user cannot know in advance: the +15.8 % tip and the beam's stiffness
  ±20 % (:data:`TUNING_PLANTS`);
* **the parameters** — each law's gains and weights (:data:`TABLE`), then,
  in a second round from those (``--tune-model``), its model of the beam
  (:data:`MODEL_TABLE`: the shapers' mode, ``pd``'s feed-forward mass, a
  tip-mass and a frequency scale of the model-based laws' plant): every law
  may tune its model, so every law does;
* **the simulation** — level 3 with the drive's PD model
  (``simulate_config(…, 3, …, pd_model="rasid")``: sensors, the delayed
  camera, the estimator, the 10 kHz PD with its 1 µm encoder) and the loop's
  delay ``runtime.setpoint_lead`` predicted over as the daemon does
  (:func:`rasidctl.sim.loop.with_loop_delay`), against the configured plant
  (never a law's own model); its tip MSE agrees with the daemon against the
  emulator in lockstep (tuned values, nominal tip: ``ff`` 6.87e-5 mm² both;
  ``lqr`` 1.19e-7 against 1.13e-7; ``vsc`` 1.33e-7 against 1.22e-7);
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
  the force limit (:func:`accepted`), else the final population's next best
  (up to :data:`GATE_CANDIDATES`) is tried. The simulation has no friction
  and no second mode: a tuning that breaks on the realistic drive is kept out.

The result is a ``tuned:`` layer (:func:`layer_for`) that ``load_config(law=…)``
applies over the defaults.
"""

from __future__ import annotations

import dataclasses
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
#: Members of the final population the gate tries, best cost first, until one is accepted in the loop.
GATE_CANDIDATES = 4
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
_SURFACE = (Parameter("design.q[1]", 1.0, 1e6), Parameter("design.q[2]", 1e-4, 10.0), Parameter("design.r", 1e-5, 1.0),
            Parameter("design.eps", 0.1, 20.0))

#: Each law's own gains and weights (the first round; its model of the beam is the second's,
#: :data:`MODEL_TABLE`). The drive's gains belong to the laws of the drive's PD alone (the drive
#: is set up for them, as for any servo); the state-feedback laws keep the drive's gains and tune
#: their own weights.
TABLE: dict[str, tuple[Parameter, ...]] = {
    "pd": _PD,
    "ff": _PD,
    "shaper-zv": _PD, "shaper-zvd": _PD, "shaper-ei": _PD, "shaper-mzv": _PD,
    "lqr": (Parameter("control.lqr_q[1]", 1e4, 1e10), Parameter("control.lqr_q[2]", 1e-3, 1e3),
            Parameter("control.lqr_q[3]", 1e-4, 1e3), Parameter("control.lqr_r", 1e-6, 1e-1)),
    "vsc": _SURFACE + (Parameter("control.reaching_rate", 0.05, 1.0, log=False),),
    "vsc-paper": _SURFACE,
}

#: The model scales of a model-based law (``model.*``, written as its ``plant:``): one multiplier on
#: the tip mass and one on the beam's clamped frequency (:func:`scaled_model`). The range covers
#: what the shapers' and ``pd``'s model parameters reach (0.45–1.8 and 0.57–1.52 of the model's).
_SCALES = (Parameter("model.tip_mass", 0.7, 1.4, log=False), Parameter("model.frequency", 0.7, 1.4, log=False))
#: Each law's model of the beam, tuned in the second round (``rasidctl tune --tune-model``, from
#: the first round's gains): the shapers' mode, the rigid feed-forward mass of ``pd`` and the
#: shapers (0.57–1.52 × the model's m1 + m2), the model-based laws' scales. Every law tunes its model, or none would (docs/tuning.md); the shipped ``tuned:`` is
#: both rounds.
_MASS = Parameter("control.pd_accel_ff", 6.0, 16.0, log=False)
MODEL_TABLE: dict[str, tuple[Parameter, ...]] = {
    "pd": (_MASS,),
    # the shapers feed forward the same rigid mass as pd (rasidctl.method.laws.feedforward_mass)
    **{shaper: (Parameter("control.shaper_hz", 15.0, 60.0), Parameter("control.shaper_damping", 0.0, 0.3, log=False),
                _MASS)
       for shaper in ("shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv")},
    **{law: _SCALES for law in ("ff", "lqr", "vsc", "vsc-paper")},
}


def parameters_of(law: str, model: bool = False) -> tuple[Parameter, ...]:
    """The parameters ``law`` tunes: :data:`TABLE`'s, and with ``model`` its :data:`MODEL_TABLE` entry."""
    return TABLE[law] + (MODEL_TABLE[law] if model else ())


class TuningError(InputError):
    """A law that has nothing to tune, or a budget out of range."""


def _split(key: str) -> tuple[str, str, int | None]:
    section, name = key.split(".", 1)
    if name.endswith("]"):
        name, index = name[:-1].split("[")
        return section, name, int(index)
    return section, name, None


def configured_plant():
    """The plant as configured (the defaults, no law's ``tuned:`` model): the truth the tuning's
    plants scale, and the model the scales of ``model.*`` multiply."""
    return load_config().plant


def scaled_model(plant, tip_mass: float = 1.0, frequency: float = 1.0):
    """``plant`` with its tip mass ``tip_mass`` × and its beam's clamped frequency
    ``ω_c = √(k / (I + m2 r²))`` (:func:`rasidctl.method.model.analyse`) ``frequency`` ×:
    ``m2' = s_m m2``, ``k' = s_f² k (I + m2' r²) / (I + m2 r²)`` — so the two scales are
    independent (a heavier tip alone does not move the frequency)."""
    from rasidctl.method.model import clamped_inertia

    heavier = dataclasses.replace(plant, m2=plant.m2 * tip_mass)
    return dataclasses.replace(heavier, k=plant.k * frequency ** 2 * clamped_inertia(heavier) / clamped_inertia(plant))


def _model_scale(config: Config, name: str) -> float:
    base, model = configured_plant(), config.plant
    if name == "tip_mass":
        return model.m2 / base.m2
    from rasidctl.method.model import clamped_inertia

    return math.sqrt((model.k / clamped_inertia(model)) / (base.k / clamped_inertia(base)))


def current_value(config: Config, parameter: Parameter) -> float:
    """The value ``config`` holds for ``parameter`` (a diagonal element of a weight matrix for ``design.q``);
    a ``null`` (computed) value is the one the law computes (the shapers' beam mode, the
    feed-forward mass m1 + m2); a model scale (``model.*``) is the law's model against the
    configured plant."""
    section, name, index = _split(parameter.key)
    if section == "model":
        return _model_scale(config, name)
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
    scales = {}
    for parameter, value in zip(parameters, values):
        section, name, index = _split(parameter.key)
        if section == "model":
            scales[name] = float(value)
            continue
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
    if scales:  # the law's model: the configured plant scaled (scales of 1: the configured plant itself,
        model = scaled_model(configured_plant(), **scales)  # written out, so it replaces any tuned model)
        layer["plant"] = {"m2": float(f"{model.m2:.6g}"), "k": float(f"{model.k:.6g}")}
    return layer


def _clip(parameter: Parameter, value: float) -> float:
    return min(max(value, parameter.low), parameter.high)


def drive_damping(config: Config) -> float:
    """The smallest damping ratio of the oscillatory modes of the drive's PD loop on ``config.plant``
    (the tuning's cost gives it the configured plant, the machine, not a law's tuned model):
    eigenvalues of ``A − B [kp 0 kd 0]`` (Eq. 4, continuous)."""
    from rasidctl.method.shaping import pd_closed_loop

    poles = np.linalg.eigvals(pd_closed_loop(config.plant, config.pd))
    ratios = [-p.real / abs(p) for p in poles if p.imag > 0.0]
    return min(ratios) if ratios else 1.0


def cost(law: str, layer: dict, trajectory_name: str = "55mm") -> tuple[float, list[dict]]:
    """The tuning cost of ``law`` with override ``layer`` (module docstring), and each plant's scores."""
    from rasidctl.errors import RasidctlError
    from rasidctl.sim.loop import simulate_config, with_loop_delay

    try:
        config = load_config(overrides=[("rasidctl tune", layer)], law=law)
        trajectory = resolve(trajectory_name, config)
    except RasidctlError as exc:
        return REJECTED, [{"rejected": f"configuration: {exc}"}]
    truth = configured_plant()  # the law's model may be tuned (model.*); the truth never is
    damping = drive_damping(dataclasses.replace(config, plant=truth))  # how the drive rings on the machine
    if damping < DRIVE_DAMPING_MIN:
        return REJECTED, [{"rejected": f"the drive's PD loop has a mode with damping {damping:.3g} "
                                       f"< {DRIVE_DAMPING_MIN:g}"}]
    scores, total = [], 0.0
    standin = with_loop_delay(config)  # the loop's delay, predicted over, as the daemon runs
    for name, factors in TUNING_PLANTS:
        true = truth.scaled(**factors)
        try:
            result = simulate_config(standin, 3, trajectory, true, pd_model="rasid", controller=law)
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
         jobs: int | None = None, model: bool = False) -> dict:
    """Tune ``law`` (:func:`parameters_of`: :data:`TABLE`, and :data:`MODEL_TABLE` with ``model``);
    the default's and the best candidate's values, costs and scores.

    ``popsize`` is per parameter (scipy's convention): each generation
    evaluates ``popsize × len(parameters)`` candidates, each on
    ``len(TUNING_PLANTS)`` level-3 simulations.
    """
    if law not in TABLE:
        raise TuningError(f"{law!r} has no tuned parameters; one of {', '.join(TABLE)}")
    if not 1 <= generations <= 1000 or not 2 <= popsize <= 100:
        raise TuningError(f"generations must be 1..1000 and popsize 2..100, got {generations} and {popsize}")
    parameters = parameters_of(law, model)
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
    default_entry = {"values": default, "cost": default_cost, "scores": default_scores,
                     "layer": layer_for(config, parameters, default)}
    ranked = _ranked(law, parameters, config, found.population, found.population_energies)
    if not ranked or ranked[0]["cost"] >= default_cost:  # the rounding lost it, or nothing beat the default
        ranked = [default_entry] + ranked
    best = ranked[0]
    return {
        "controller": law, "parameters": [p.key for p in parameters],
        "default": {key: default_entry[key] for key in ("values", "cost", "scores")},
        "best": {key: best[key] for key in ("values", "cost", "scores")},
        "layer": best["layer"], "candidates": ranked, "evaluations": int(found.nfev),
        "generations": generations, "popsize": popsize, "seed": seed, "model": bool(model),
        "plants": [name for name, _ in TUNING_PLANTS],
    }


def _ranked(law: str, parameters: tuple, config: Config, population, energies) -> list[dict]:
    """The final population's best :data:`GATE_CANDIDATES` distinct admissible members, as stored
    (4 significant digits) with their cost recomputed from the rounded values, lowest cost first:
    the candidates the gate tries in turn (``rasidctl tune --verify``)."""
    out, seen = [], set()
    for index in np.argsort(energies, kind="stable"):
        if len(out) == GATE_CANDIDATES or energies[index] >= REJECTED:
            break
        values = [float(f"{_clip(p, p.from_search(c)):.4g}") for p, c in zip(parameters, population[index])]
        if tuple(values) in seen:
            continue
        seen.add(tuple(values))
        layer = layer_for(config, parameters, values)
        value, scores = cost(law, layer)
        if value < REJECTED:
            out.append({"values": values, "cost": value, "scores": scores, "layer": layer})
    return sorted(out, key=lambda entry: entry["cost"])
