"""Configuration: YAML documents → frozen, validated dataclasses.

The packaged ``defaults.yaml`` holds every key.  A user file (``--config``)
and command-line flags override it key by key, in that order.  The merged
document is validated exactly once, here; the rest of the package receives a
:class:`Config` whose values are known to be sane and never re-checks them.

Every problem is reported as a :class:`~rasidctl.errors.ConfigError` naming
the source (file or flag), the dotted key path and what is expected, e.g.::

    my.yaml: plant.m1: expected a number > 0 [kg], got -8

Units are SI throughout (see the comments in ``defaults.yaml``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

import yamlconf
from yamlconf.values import boolean, choice, integer, number, optional, path_text, vector

from rasidctl.config.files import parse_yaml, read_yaml_file
from rasidctl.config.values import cpu_list, priority, travel, weight_matrix, z_poles
from rasidctl.errors import ConfigError

DEFAULTS_SOURCE = "defaults"

# the field declarations of the schema engine (yamlconf.schema), which the
# emulator's configuration uses too
_spec = yamlconf.leaf
_section = yamlconf.section
_mapping_of = yamlconf.mapping_of


# --------------------------------------------------------------------------
# The schema.  Field order follows defaults.yaml.
# --------------------------------------------------------------------------



@dataclass(frozen=True)
class PlantParams:
    """Pendulum model parameters (paper Table 1), SI units."""

    m1: float = _spec(number(gt=0.0, le=1e4, unit="kg"), "base mass")
    m2: float = _spec(number(gt=0.0, le=1e4, unit="kg"), "beam + tip mass")
    L: float = _spec(number(gt=0.0, le=10.0, unit="m"), "beam length")
    r: float = _spec(number(gt=0.0, le=10.0, unit="m"), "joint to centre of mass")
    I: float = _spec(number(gt=0.0, le=1e5, unit="kg m^2"), "moment of inertia about the centre of mass")
    k: float = _spec(number(gt=0.0, le=1e9, unit="N m/rad"), "torsional stiffness")
    b: float = _spec(number(ge=0.0, le=1e6, unit="N m s/rad"), "torsional damping")

    def scaled(self, **factors: float) -> "PlantParams":
        """Return a copy with named parameters multiplied by ``factors``."""
        unknown = set(factors) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise KeyError(f"unknown plant parameter(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **{n: getattr(self, n) * f for n, f in factors.items()})

    def _check(self, fail: Callable[[str, str], None]) -> None:
        if self.r > self.L:
            fail("r", f"expected r <= L ({self.L:g} m): the centre of mass of beam and tip lies on the beam")


@dataclass(frozen=True)
class Rates:
    """Loop rates [Hz]."""

    control_hz: float = _spec(number(ge=1.0, le=65535.0, unit="Hz"), "host control rate (uint16 on the wire)")
    pd_hz: float = _spec(number(ge=1.0, le=65535.0, unit="Hz"), "drive PD loop rate (uint16 on the wire)")

    @property
    def control_period(self) -> float:
        """Host control period T [s]."""
        return 1.0 / self.control_hz

    @property
    def pd_substeps(self) -> int:
        """Number of PD-loop periods per control period."""
        return int(round(self.pd_hz / self.control_hz))

    def _check(self, fail: Callable[[str, str], None]) -> None:
        ratio = self.pd_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            fail("pd_hz", f"expected a whole multiple of control_hz ({self.control_hz:g} Hz)")


@dataclass(frozen=True)
class Actuator:
    """Amplifier limits."""

    force_limit: float = _spec(number(gt=0.0, le=2e6, unit="N"), "force saturation |F| <= limit")


@dataclass(frozen=True)
class PDGains:
    """RASID PD gains in continuous-time units.

    The drive computes ``F = kp (r - x1) + kd d/dt (r - x1)``; at a sample
    period ``T`` the discrete derivative gain of Eq. 13 is ``Kd = kd / T``.
    """

    kp: float = _spec(number(gt=0.0, le=1e9, unit="N/m"), "proportional gain")
    kd: float = _spec(number(ge=0.0, le=1e7, unit="N s/m"), "derivative gain")


#: The largest accelerometer offset ``drive.accel_bias`` takes [m/s²]: beyond it a sensor is
#: broken or mis-scaled, and subtracting a number would hide that (``identify`` refuses it).
MAX_ACCEL_BIAS = 2.0
#: Longest accelerometer lag a ``drive:`` section may give [s] (one tick; ``rasidctl identify``'s bound) ...
MAX_ACCEL_LAG = 1e-3
#: ... and the shortest but 0 (a pole at 160 kHz: 0.04 degrees at 100 Hz; shorter ones make the
#: estimator's matrix exponential inaccurate, and below 1e-50 s not finite).
MIN_ACCEL_LAG = 1e-6


@dataclass(frozen=True)
class DriveEffects:
    """What the drive does besides the beam, as ``rasidctl identify`` measures it (in the
    commanded force's units: a force constant ``k_f`` cannot be told from the masses,
    docs/identification.md §2). The beam is ``plant:``; these never go into its masses."""

    accel_bias: float = _spec(number(ge=-MAX_ACCEL_BIAS, le=MAX_ACCEL_BIAS, unit="m/s^2"),
                              "accelerometer offset, subtracted before the estimator fuses a reading")
    friction_coulomb: float = _spec(number(ge=0.0, le=1e4, unit="N"),
                                    "base Coulomb friction (the pre-motion check's force budget)")
    friction_viscous: float = _spec(number(ge=0.0, le=1e5, unit="N s/m"),
                                    "base viscous friction (the pre-motion check's force budget)")
    accel_lag: float = _spec(number(ge=0.0, le=MAX_ACCEL_LAG, unit="s"),
                             "accelerometer low-pass time constant, a state of the estimator (0: none)")

    def _check(self, fail: Callable[[str, str], None]) -> None:
        if 0.0 < self.accel_lag < MIN_ACCEL_LAG:
            fail("accel_lag", f"must be 0 (no pole) or at least {MIN_ACCEL_LAG:g} s, got {self.accel_lag:g}")


@dataclass(frozen=True)
class DesignParams:
    """Sliding-surface and switching-gain design settings."""

    q: tuple = _spec(weight_matrix(3), "state weight Q of the reduced (n-1) system")
    r: float = _spec(number(gt=0.0, le=1e12), "input weight")
    eps: float = _spec(number(gt=0.0, le=1e9), "Eq. 12 margin epsilon")
    method: str = _spec(choice("foh", "zoh"), "discretisation method of the design model")
    surface: str = _spec(choice("lqr", "poles"), "how the sliding surface is designed")
    sliding_poles: tuple | None = _spec(optional(z_poles(3)), "z-plane sliding poles")

    @property
    def q_matrix(self) -> np.ndarray:
        """Q as a 3x3 array."""
        return np.array(self.q, dtype=float)

    def _check(self, fail: Callable[[str, str], None]) -> None:
        if self.surface == "poles" and self.sliding_poles is None:
            fail("sliding_poles", "expected 3 poles because surface is 'poles'")


#: The control laws, by the name ``--controller`` and ``control.law`` take (built by
#: :func:`rasidctl.method.laws.build_law`; declared here so the configuration checks the name).
LAW_NAMES = ("vsc", "vsc-paper", "lqr", "pd", "pd-paper", "ff", "shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv")


#: The laws whose force feed-forward a learned correction adds to (``control.learning``).
LEARNING_LAWS = ("vsc", "lqr", "ff")


@dataclass(frozen=True)
class LearningParams:
    """Learning across the cycles of a repeated move (:mod:`rasidctl.method.learning`)."""

    enabled: bool = _spec(boolean, "learn a feed-forward force correction from each cycle's tip error as the "
                                   "camera measures it (vsc, lqr, ff; a repeated move)")
    gain: float = _spec(number(gt=0.0, le=1.0),
                        "learning gain: the estimate's gain once the cycles agree (1: each cycle's fit as it is)")
    q_filter_hz: float = _spec(number(ge=0.5, le=100.0, unit="Hz"),
                               "the correction's bandwidth: a zero-phase low-pass of its basis")
    max_correction_N: float = _spec(number(gt=0.0, le=1e4, unit="N"), "largest learned correction force")


@dataclass(frozen=True)
class ControlParams:
    """Settings of the control laws (:mod:`rasidctl.method.laws`)."""

    law: str | None = _spec(optional(choice(*LAW_NAMES)),
                            "the law run when no --controller names one (null: vsc; rasidctl commission writes it)")
    reaching_rate: float = _spec(number(gt=0.0, le=1.0), "VSC reaching rate lambda")
    reference: str = _spec(choice("model", "paper"), "reference of vsc and lqr")
    on_time: bool = _spec(boolean, "vsc, lqr: force and Eq. 13 for the instant the drive's PD meets the setpoint")
    lqr_q: tuple = _spec(vector(4, number(ge=0.0, le=1e12), "numbers from 0 to 1e12"), "LQR state weight diagonal")
    lqr_r: float = _spec(number(gt=0.0, le=1e12), "LQR input weight")
    setpoint_resolution: float = _spec(number(ge=0.0, le=1e-3, unit="m"), "setpoint quantum")
    pd_accel_ff: float | None = _spec(optional(number(ge=0.0, le=1e4, unit="kg")),
                                      "pd, shapers: acceleration feed-forward mass (null: plant m1 + m2)")
    pd_velocity_ff: float = _spec(number(ge=-1e5, le=1e5, unit="N s/m"), "pd, shapers: velocity feed-forward")
    shaper_hz: float | None = _spec(optional(number(ge=1.0, le=1000.0, unit="Hz")),
                                    "shapers: mode frequency (null: the beam mode under the drive's PD)")
    shaper_damping: float | None = _spec(optional(number(ge=0.0, le=0.4)),
                                         "shapers: mode damping ratio (null: the beam mode's under the drive's PD)")
    shaper_tolerance: float = _spec(number(gt=0.0, le=0.2), "shaper-ei: vibration tolerance at the mode")
    learning: LearningParams = _section(LearningParams, "learning across cycles (off by default)")


@dataclass(frozen=True)
class EstimatorParams:
    """Multirate Kalman filter settings (paper Table 2)."""

    camera_hz: float = _spec(number(gt=0.0, le=65535.0, unit="Hz"), "camera rate")
    camera_delay: float = _spec(number(ge=0.0, le=1.0, unit="s"), "camera delay")
    sensor_delay: float = _spec(number(ge=0.0, le=0.1, unit="s"), "encoder/accelerometer delay")
    input_noise: float = _spec(number(gt=0.0), "process noise scale")
    disturbance_noise: float = _spec(number(ge=0.0, le=1e6, unit="N/s^0.5"),
                                     "random-walk intensity of the disturbance force state (0: no such state)")
    disturbance_initial: float = _spec(number(gt=0.0, le=1e4, unit="N"),
                                       "initial standard deviation of the disturbance force")
    measurement_variances: tuple = _spec(
        vector(3, number(gt=0.0), "positive numbers"), "encoder, accelerometer, camera variances"
    )
    gate_sigma: float = _spec(number(gt=0.0), "innovation gate [standard deviations]")
    window: int = _spec(integer(ge=2, le=100_000, unit="ticks"), "ticks of history for late camera frames")
    accel_range: float = _spec(number(gt=0.0, unit="m/s^2"), "accelerometer range")

    def _check(self, fail: Callable[[str, str], None]) -> None:
        if self.window > 100_000:
            fail("window", "expected at most 100000 ticks")


@dataclass(frozen=True)
class SensorParams:
    """The simulated sensors of level 3 (truth, independent of the filter)."""

    encoder_resolution: float = _spec(number(gt=0.0, unit="m"), "encoder quantisation")
    accel_noise: float = _spec(number(ge=0.0, unit="m/s^2"), "accelerometer noise std")
    accel_range: float = _spec(number(gt=0.0, unit="m/s^2"), "accelerometer range")
    camera_noise: float = _spec(number(ge=0.0, unit="m"), "camera noise std")
    camera_hz: float = _spec(number(gt=0.0, le=65535.0, unit="Hz"), "camera rate")
    camera_delay: float = _spec(number(ge=0.0, le=1.0, unit="s"), "camera delay")
    sensor_delay: float = _spec(number(ge=0.0, le=0.1, unit="s"), "encoder/accelerometer delay")
    seed: int = _spec(integer(ge=0, le=2**63 - 1), "random seed")


#: Bounds of every trajectory, whichever way it is given (preset, ``<N>mm``,
#: CSV file); :mod:`rasidctl.method.trajectory` enforces them before it samples or
#: allocates anything.  The duration bound keeps the daemon's per-tick
#: reference (``Reference.rows()``, about 300 bytes a tick) and the planning
#: of the model-based reference bounded: 600 s at 1 kHz are 600 000 ticks,
#: about 180 MB of rows in the daemon and about 1 GB at the peak of planning.
MAX_MOVE_DISTANCE = 1.0  # m: ten times the drive's 100 mm of travel
MAX_TRAJECTORY_DURATION = 600.0  # s
MAX_TRAJECTORY_TICKS = 600_000  # control ticks (duration x rates.control_hz)
MAX_CYCLES = 10_000


@dataclass(frozen=True)
class TrajectoryPreset:
    """A named move; ``None`` limits fall back to the trajectory defaults."""

    distance: float = _spec(number(gt=0.0, le=MAX_MOVE_DISTANCE, unit="m"), "move distance")
    vmax: float | None = _spec(optional(number(gt=0.0, le=10.0, unit="m/s")), "velocity limit", None)
    amax: float | None = _spec(optional(number(gt=0.0, le=1e3, unit="m/s^2")), "acceleration limit", None)
    jmax: float | None = _spec(optional(number(gt=0.0, le=1e6, unit="m/s^3")), "jerk limit", None)
    dwell: float | None = _spec(
        optional(number(ge=0.0, le=MAX_TRAJECTORY_DURATION, unit="s")), "rest at each end", None
    )
    cycles: int | None = _spec(optional(integer(ge=1, le=MAX_CYCLES)), "number of cycles", None)


@dataclass(frozen=True)
class TrajectoryParams:
    """Defaults for jerk-limited moves and the named presets."""

    vmax: float = _spec(number(gt=0.0, le=10.0, unit="m/s"), "velocity limit")
    amax: float = _spec(number(gt=0.0, le=1e3, unit="m/s^2"), "acceleration limit")
    jmax: float = _spec(number(gt=0.0, le=1e6, unit="m/s^3"), "jerk limit")
    dwell: float = _spec(number(ge=0.0, le=MAX_TRAJECTORY_DURATION, unit="s"), "rest at each end")
    cycles: int = _spec(integer(ge=1, le=MAX_CYCLES), "number of 0 -> D -> 0 cycles")
    presets: Mapping[str, TrajectoryPreset] = _mapping_of(TrajectoryPreset, "named moves")


@dataclass(frozen=True)
class RealtimeParams:
    """Opt-in real-time hardening of the daemon (:mod:`rasidctl.runtime.realtime`)."""

    sched_priority: int | None = _spec(optional(priority), "SCHED_FIFO priority of the control thread")
    cpu_affinity: tuple | None = _spec(optional(cpu_list), "CPUs of the control thread")
    lock_memory: bool = _spec(boolean, "mlockall(MCL_CURRENT | MCL_FUTURE)")


@dataclass(frozen=True)
class RuntimeParams:
    """The daemon's timeouts, phases and safety limits (SI units)."""

    device: str | None = _spec(optional(path_text), "tty path of the drive")
    handshake_timeout: float = _spec(number(gt=0.0, le=60.0, unit="s"), "handshake timeout")
    enable_timeout: float = _spec(number(gt=0.0, le=60.0, unit="s"), "enable timeout")
    link_timeout: float = _spec(number(gt=0.0, le=10.0, unit="s"), "link-loss timeout")
    setpoint_lead: int = _spec(integer(ge=1), "ticks from a sample to its setpoint's action")
    bridge_ticks: int = _spec(integer(ge=0), "provisional planned setpoints beyond the lead")
    plan_ticks: int = _spec(integer(ge=0, le=4000, unit="ticks"),
                            "the drive's plan: open-loop targets kept this far beyond the lead (protocol 1.1)")
    settle: float = _spec(number(ge=0.0, le=60.0, unit="s"), "hold before the trajectory")
    final_hold: float = _spec(number(ge=0.0, le=60.0, unit="s"), "hold after the trajectory")
    stop_deceleration: float = _spec(number(gt=0.0, le=1000.0, unit="m/s^2"), "controlled-stop acceleration limit")
    stop_jerk: float = _spec(number(gt=0.0, le=1e6, unit="m/s^3"), "controlled-stop jerk limit")
    drive_stop_deceleration: float = _spec(number(gt=0.0, le=1000.0, unit="m/s^2"),
                                           "the drive's own safe stop: deceleration")
    drive_stop_jerk: float = _spec(number(gt=0.0, le=1e6, unit="m/s^3"), "the drive's own safe stop: jerk")
    max_sensor_gap: int = _spec(
        integer(ge=1, le=1000, unit="ticks"), "largest SENSOR tick jump bridged by prediction [ticks]"
    )
    tip_error_limit: float = _spec(number(gt=0.0, unit="m"), "tip following-error limit")
    base_error_limit: float = _spec(number(gt=0.0, unit="m"), "base following-error limit")
    travel: tuple = _spec(travel, "travel limits relative to the start")
    speed_limit: float = _spec(number(gt=0.0, unit="m/s"), "base speed limit")
    accel_limit: float = _spec(number(gt=0.0, unit="m/s^2"), "base acceleration a planned motion may ask for")
    saturation_limit: float = _spec(number(gt=0.0, unit="s"), "time at the force limit")
    outlier_limit: float = _spec(number(gt=0.0, le=1.0), "fraction of outlier ticks")
    sensor_reject_limit: float = _spec(number(gt=0.0, le=1.0), "fraction of ticks with a rejected reading")
    camera_stale: float = _spec(number(gt=0.0, unit="s"), "camera silence limit")
    camera_stale_policy: str = _spec(choice("warn", "trip"), "what a stale camera does")
    stats_interval: float = _spec(number(gt=0.0, le=3600.0, unit="s"), "stats log interval")
    realtime: RealtimeParams = _section(RealtimeParams, "real-time hardening (opt-in)")

    def _check(self, fail: Callable[[str, str], None]) -> None:
        if self.setpoint_lead > 16:
            fail("setpoint_lead", "expected at most 16 ticks (the drive schedules at most 16 ahead)")
        if self.setpoint_lead + self.bridge_ticks > 16:
            fail("bridge_ticks", "expected setpoint_lead + bridge_ticks <= 16 (the drive schedules at most 16 ahead)")


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    plant: PlantParams = _section(PlantParams, "pendulum model, Table 1")
    rates: Rates = _section(Rates, "loop rates")
    actuator: Actuator = _section(Actuator, "amplifier limits")
    pd: PDGains = _section(PDGains, "RASID PD gains")
    drive: DriveEffects = _section(DriveEffects, "the drive's effects besides the beam (identified)")
    design: DesignParams = _section(DesignParams, "surface and gain design")
    control: ControlParams = _section(ControlParams, "control laws")
    estimator: EstimatorParams = _section(EstimatorParams, "Kalman filter, Table 2")
    sensors: SensorParams = _section(SensorParams, "simulated sensors (level 3)")
    trajectory: TrajectoryParams = _section(TrajectoryParams, "trajectory defaults and presets")
    runtime: RuntimeParams = _section(RuntimeParams, "the daemon")

    def _check(self, fail: Callable[[str, str], None]) -> None:
        # a tick gap the daemon bridges must fit the estimator's history (else
        # the estimator restarts from one sample in the middle of a move)
        if self.estimator.window < self.runtime.max_sensor_gap + 3:
            fail("estimator.window", f"expected at least runtime.max_sensor_gap + 3 = "
                                     f"{self.runtime.max_sensor_gap + 3} ticks")


def _defaults_document() -> dict:
    text = resources.files("rasidctl.config").joinpath("defaults.yaml").read_text(encoding="utf-8")
    return parse_yaml(text, DEFAULTS_SOURCE)


#: The top-level key of a document holding each law's tuned parameters.
TUNED_KEY = "tuned"


def load_config(
    path: str | Path | None = None,
    overrides: Iterable[tuple[str, Mapping]] = (),
    law: str | None = None,
    document: Mapping | None = None,
) -> Config:
    """Load the defaults, apply a user file and overrides, validate once.

    Parameters
    ----------
    path : str or Path, optional
        A YAML file whose keys override the packaged defaults key by key.
    overrides : iterable of (source, mapping)
        Nested mappings applied last, in order (e.g. one per command-line
        flag); ``source`` names the origin in error messages, e.g.
        ``"command line (--q)"``.
    law : str, optional
        The control law that will run: its tuned parameters (``tuned: {law:
        {…}}`` in the defaults, and in the file, which may override them; as
        ``rasidctl tune`` writes them) are applied right after the defaults,
        below the file and the flags. Layers: defaults ← tuned[law] ← file ←
        flags. The other laws' tuned sections are not applied.
    document : mapping, optional
        The file's contents, read before (the service keeps the document it
        validated at start or ``reload``); ``path`` then only names it.

    Returns
    -------
    Config
        The frozen, validated configuration.

    Raises
    ------
    ConfigError
        On any problem, naming the source, the key path and what is expected.
    """
    given = document is not None
    user = dict(document) if given else read_yaml_file(path) if path is not None else {}
    document = _defaults_document()
    tuned = _tuned_sections(document.pop(TUNED_KEY, None), DEFAULTS_SOURCE)
    user_tuned = _tuned_sections(user.pop(TUNED_KEY, None), str(path) if path is not None else "document")
    layers = yamlconf.Layers(document, DEFAULTS_SOURCE)
    if law is not None:
        for source, sections in ((f"{DEFAULTS_SOURCE} ({TUNED_KEY}.{law})", tuned),
                                 (f"{path} ({TUNED_KEY}.{law})", user_tuned)):
            if law in sections:
                layers.apply(sections[law], source)
    if path is not None or given:  # (a document without a name is named "document")
        layers.apply(user, str(path) if path is not None else "document")
    for source, mapping in overrides:
        layers.apply(mapping, source)
    try:
        return layers.build(Config)
    except yamlconf.DocumentError as exc:
        raise ConfigError(exc.source, exc.path, exc.problem) from None


def tuned_section(law: str) -> dict:
    """The packaged ``tuned:`` values of ``law`` (``{}`` if it has none): what
    ``load_config(law=law)`` applies right after the defaults."""
    return dict(_tuned_sections(_defaults_document().get(TUNED_KEY), DEFAULTS_SOURCE).get(law, {}))


def _tuned_sections(value: Any, source: str) -> dict:
    """``tuned:`` as a mapping of law name → mapping of overrides (checked shape only;
    the applied section is validated like everything else)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(source, TUNED_KEY, f"expected a mapping of law names to sections, got {yamlconf.brief(value)}")
    for name, section in value.items():
        if not isinstance(name, str) or not isinstance(section, Mapping):
            raise ConfigError(source, f"{TUNED_KEY}.{name}", f"expected a mapping of sections, got {yamlconf.brief(section)}")
    return dict(value)


def config_to_dict(config: Any) -> Any:
    """Plain-data (JSON/YAML-ready) view of a config object (:func:`yamlconf.to_plain`)."""
    return yamlconf.to_plain(config)
