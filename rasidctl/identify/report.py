"""What ``rasidctl identify`` prints and writes: the text, the JSON, the ``plant:`` fragment."""

from __future__ import annotations

from dataclasses import dataclass, field

from rasidctl.config import PDGains, PlantParams
from rasidctl.identify.fit import CHANNELS, NUISANCE, FitResult
from rasidctl.identify.identifiability import COMBINATIONS, IDENTIFIED
from rasidctl.method.model import analyse
from rasidctl.method.shaping import pd_beam_mode

UNITS = {"m1": "kg", "m2": "kg", "L": "m", "r": "m", "I": "kg m^2", "k": "N m/rad", "b": "N m s/rad",
         "accel_bias": "m/s^2", "coulomb": "N", "viscous": "N s/m", "accel_lag": "s"}
#: Shortest accelerometer lag ``drive_effects`` writes [s]; a shorter one is written as 0 (no pole): below
#: 10 us its phase is under 0.4 degrees at 100 Hz, and the ideal drive's fit gives 1e-11 s there.
NEGLIGIBLE_ACCEL_LAG = 1e-5
COMBINATION_UNITS = {"M": "kg", "mu": "kg", "g": "-", "w2": "1/s^2", "c": "1/s"}
#: What the fit cannot tell apart, whatever the experiment (docs/identification.md §2).
CANNOT_SEPARATE = (
    "L and r: geometry, taken from the configuration (a ruler measures them; the outputs depend only on "
    "the five combinations)",
    "a force constant k_f (amplifier force / commanded force) scales m1, m2, I, k, b together: the values "
    "are those of the commanded force, which is what the controller commands",
)


#: Share of the force limit beyond which the report warns that a move leaves the loop little room.
HEADROOM_WARNING = 0.8


def move_force(config, plant: PlantParams, nuisance: dict | None = None, trajectory: str = "55mm") -> dict | None:
    """How much of the amplifier ``trajectory`` takes on the identified model: the peak feed-forward
    force of its model reference on ``plant`` and on the configuration's [N], and with the identified
    friction at the move's peak speed (``F_c + c_v v_max``) added (``None``: no such move)."""
    from rasidctl.method.reference import plan_reference
    from rasidctl.method.trajectory import resolve

    try:
        move = resolve(trajectory, config)
        refs = [plan_reference(move, config.rates.control_hz, p, "model") for p in (plant, config.plant)]
    except Exception:  # noqa: BLE001 - a model without a stable model reference: nothing to say
        return None
    peaks = [float(abs(ref.force).max()) for ref in refs]
    nuisance = nuisance or {}
    speed = float(abs(refs[0].state[:, 2]).max())
    friction = nuisance.get("coulomb", 0.0) + nuisance.get("viscous", 0.0) * speed
    return {"trajectory": trajectory, "force_limit_N": config.actuator.force_limit,
            "identified_N": peaks[0], "nominal_N": peaks[1], "friction_N": friction,
            "needed_N": peaks[0] + friction}


@dataclass
class Identification:
    """A finished identification: the fit, its held-out check and where the data came from."""

    fit: FitResult
    nominal: PlantParams
    pd: PDGains
    fit_percent: dict
    nominal_fit_percent: dict
    estimation_source: str
    validation_source: str
    notes: list = field(default_factory=list)
    excitation: dict | None = None
    #: ``{"trajectory", "force_limit_N", "identified_N", "nominal_N"}``: the peak feed-forward force
    #: of that move on each model (:func:`move_force`), or ``None``
    move_force: dict | None = None

    def clamped_hz(self) -> float:
        return analyse(self.fit.plant).clamped_frequency_hz

    def as_dict(self) -> dict:
        p = self.fit.plant
        try:
            mode_hz, mode_zeta = pd_beam_mode(p, self.pd)
        except Exception:  # noqa: BLE001 - no oscillatory mode under the PD
            mode_hz = mode_zeta = None
        analysis = analyse(p)
        return {
            "parameters": {n: float(getattr(p, n)) for n in IDENTIFIED},
            "stderr": {n: self.fit.stderr[n] for n in IDENTIFIED},
            "relative_stderr": self.fit.relative_stderr(),
            "fixed": {"L": p.L, "r": p.r},
            "nominal": {n: float(getattr(self.nominal, n)) for n in IDENTIFIED},
            "combinations": self.fit.combinations,
            "nuisance": self.fit.nuisance,
            "drive": self.drive_effects(),
            "nuisance_stderr": {n: self.fit.stderr[n] for n in NUISANCE},
            "fit_percent": self.fit_percent,
            "nominal_fit_percent": self.nominal_fit_percent,
            "residual_rms": self.fit.sigma,
            "clamped_frequency_hz": analysis.clamped_frequency_hz,
            "mode_frequency_hz": analysis.mode_frequency_hz,
            "pd_beam_mode_hz": mode_hz,
            "pd_beam_mode_damping": mode_zeta,
            "estimation": self.estimation_source,
            "validation": self.validation_source,
            "fit": {"start": self.fit.start, "cost_start": self.fit.cost_start, "cost": self.fit.cost,
                    "evaluations": self.fit.evaluations, "outliers": self.fit.outliers},
            "excitation": self.excitation,
            "move_force": self.move_force,
            "cannot_separate": list(CANNOT_SEPARATE),
            "notes": list(self.notes),
        }

    def text(self) -> str:
        d = self.as_dict()
        lines = [f"identified from {self.estimation_source}", f"  held out: {self.validation_source}", "",
                 f"  {'parameter':<10} {'nominal':>12} {'identified':>12} {'± 1 sigma':>11}  unit"]
        for n in IDENTIFIED:
            rel = d["relative_stderr"][n]
            lines.append(f"  {n:<10} {d['nominal'][n]:>12.6g} {d['parameters'][n]:>12.6g} "
                         f"{100 * rel:>10.2f}%  {UNITS[n]}")
        for n in ("L", "r"):
            lines.append(f"  {n:<10} {'':>12} {d['fixed'][n]:>12.6g} {'fixed':>11}  {UNITS[n]}")
        lines.append("")
        lines.append("  combinations (what the sensors determine): " + ", ".join(
            f"{n} = {d['combinations'][n]:.5g} {COMBINATION_UNITS[n]}" for n in COMBINATIONS))
        lines.append(f"  clamped beam frequency  {d['clamped_frequency_hz']:.2f} Hz (the paper measured 23 Hz)")
        if d["pd_beam_mode_hz"] is not None:
            lines.append(f"  beam mode under the PD  {d['pd_beam_mode_hz']:.2f} Hz, damping "
                         f"{d['pd_beam_mode_damping']:.3f}")
        lines.append("  nuisance                " + ", ".join(
            f"{n} {d['nuisance'][n]:.3g} ± {d['nuisance_stderr'][n]:.2g} {UNITS[n]}" for n in NUISANCE))
        lines.append("")
        lines.append("  held-out fit (NRMSE %)  " + ", ".join(
            f"{c} {d['fit_percent'].get(c, float('nan')):.1f}" for c in CHANNELS))
        lines.append("  ... nominal model       " + ", ".join(
            f"{c} {d['nominal_fit_percent'].get(c, float('nan')):.1f}" for c in CHANNELS))
        if self.move_force is not None:
            m = self.move_force
            lines.append(f"  the {m['trajectory']} move needs  {m['identified_N']:.1f} N of feed-forward at its peak "
                         f"on this model ({m['nominal_N']:.1f} N on the nominal one), {m['needed_N']:.1f} N with the "
                         f"friction; the amplifier's limit is {m['force_limit_N']:g} N")
            if m["needed_N"] > HEADROOM_WARNING * m["force_limit_N"]:
                lines.append(f"  warning: that leaves the loop less than {100 * (1 - HEADROOM_WARNING):.0f} % of the "
                             "amplifier for its feedback on this move (docs/identification.md section 5)")
        for note in self.notes:
            lines.append(f"  note: {note}")
        for item in CANNOT_SEPARATE:
            lines.append(f"  not identified: {item}")
        return "\n".join(lines)

    def drive_effects(self) -> dict:
        """The ``drive:`` section (:class:`rasidctl.config.DriveEffects`) of what the fit measured
        besides the beam: the accelerometer's bias and the base friction (a friction the fit finds
        negative, which no drive has, as 0)."""
        nuisance = self.fit.nuisance
        lag = float(nuisance["accel_lag"])
        return {"accel_bias": float(nuisance["accel_bias"]),
                "friction_coulomb": max(0.0, float(nuisance["coulomb"])),
                "friction_viscous": max(0.0, float(nuisance["viscous"])),
                "accel_lag": lag if lag >= NEGLIGIBLE_ACCEL_LAG else 0.0}

    def yaml_fragment(self) -> str:
        """A ``plant:`` and a ``drive:`` section ``--config`` accepts as they are, the
        uncertainty in comments."""
        d = self.as_dict()
        fits = ", ".join(f"{c} {d['fit_percent'].get(c, float('nan')):.1f} %" for c in CHANNELS)
        lines = [
            "# rasidctl identify: the pendulum model (Eq. 1-5) fitted to the drive's own measurements",
            f"# estimation: {self.estimation_source}",
            f"# held out:   {self.validation_source}",
            f"# held-out fit (NRMSE): {fits}",
            f"# clamped beam frequency {d['clamped_frequency_hz']:.2f} Hz; standard errors are 1 sigma",
            "# from the fit's Jacobian (white residuals assumed; docs/identification.md section 5)",
            *[f"# note: {note}" for note in self.notes],
            *[f"# not identified: {item}" for item in CANNOT_SEPARATE],
            "plant:",
        ]
        for n in ("m1", "m2", "L", "r", "I", "k", "b"):
            if n in IDENTIFIED:
                value = d["parameters"][n]
                comment = (f"# {UNITS[n]}  +- {d['stderr'][n]:.3g} ({100 * d['relative_stderr'][n]:.2f} %), "
                           f"nominal {d['nominal'][n]:.6g}")
            else:
                value = d["fixed"][n]
                comment = f"# {UNITS[n]}  fixed (geometry, not identified)"
            lines.append(f"  {n}: {value!r:<24} {comment}")
        lines.append("drive:                        # what the drive does besides the beam (commanded-force units)")
        stderr = d["nuisance_stderr"]
        for key, name in (("accel_bias", "accel_bias"), ("friction_coulomb", "coulomb"),
                          ("friction_viscous", "viscous"), ("accel_lag", "accel_lag")):
            lines.append(f"  {key}: {d['drive'][key]!r:<24} # {UNITS[name]}  +- {stderr[name]:.3g}")
        lines.append(f"  # accel_lag: the estimator reads the accelerometer through a pole of this time constant "
                     f"(0 below {1e6 * NEGLIGIBLE_ACCEL_LAG:g} us; docs/estimator.md)")
        return "\n".join(lines) + "\n"
