"""Configuration: packaged defaults, ``--config`` YAML overrides, validation.

The defaults live in ``sim_device/defaults.yaml`` (loaded relative to this
file). A user file, then the command-line flags, override them key by key.
The schema below is declared with :mod:`yamlconf`'s engine — the one
``rasidctl`` declares its own with — so the two programs read a document the
same way: the same YAML, the same layering, the same one-line errors naming
the source and the key path::

    bad.yaml: plant.m2: expected a number > 0 [kg], got -1

Every value is validated once, when the layers are built.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

# the bounded YAML reader and the schema engine rasidctl uses too (no physics,
# no project imports): both read a document the same way
import yamlconf
from yamlconf import leaf, located, section
from yamlconf.values import Invalid, boolean, choice, integer, number

from .errors import ConfigError, cut, quote
from .faults import FaultSpec, parse_fault
from .plant import PlantParams
from .profile import Profile, RealisticParams, parse_profile

__all__ = ["DEFAULTS_PATH", "SimConfig", "PlantConfig", "DriveConfig", "AccelConfig",
           "CameraConfig", "UsbConfig", "ClockConfig", "load_config", "parse_true",
           "TRUE_PARAMS", "with_changes"]

DEFAULTS_PATH = Path(__file__).with_name("defaults.yaml")
#: The defaults' name in messages.
DEFAULTS_SOURCE = "defaults.yaml"
TRUE_PARAMS = PlantParams.names()

Fail = Callable[[str, str], None]


def _device_name(value: Any) -> str:
    if not isinstance(value, str) or not value or len(value) > 8 or not value.isascii() or "\0" in value:
        raise Invalid("1 to 8 ASCII characters")
    return value


#: Longest fault spec string, or text value of a fault mapping [characters].
MAX_FAULT_TEXT = 256


def _check_fault_item(item: Any, where: str) -> None:
    """A fault entry of a file is a short spec string or a mapping of short
    scalars, so that :func:`parse_fault`'s messages, which quote it, stay short."""
    def short(value: Any) -> bool:
        return not isinstance(value, str) or len(value) <= MAX_FAULT_TEXT

    scalar = (str, int, float, bool, type(None))
    if isinstance(item, str) and short(item):
        return
    if isinstance(item, dict) and all(isinstance(k, scalar) and isinstance(v, scalar) and short(k) and short(v)
                                      for k, v in item.items()):
        return
    raise ConfigError(f"{where}: expected a spec string or a mapping of values, each at most "
                      f"{MAX_FAULT_TEXT} characters, got {quote(item)}")


def _parse_faults(value: Any, where: str) -> tuple[FaultSpec, ...]:
    """``faults:``: ``null`` or a list of spec strings or mappings (:func:`parse_fault`)."""
    if value is None:
        return ()
    if not isinstance(value, list):
        raise ConfigError(f"{where}: expected a list, got {quote(value)}")
    specs = []
    for index, item in enumerate(value):
        _check_fault_item(item, f"{where}[{index}]")
        specs.append(parse_fault(item, f"{where}[{index}]"))
    return tuple(specs)


@dataclass(frozen=True)
class PlantConfig:
    """``plant:`` section: the true machine (defaults.yaml gives meanings and units).

    The upper bounds of the parameters are rasidctl's (``rasidctl/config/schema.py``,
    ``PlantParams``); ``params`` holds the seven of them as the plant takes them.
    """

    m1: float = leaf(number(gt=0.0, le=1e4, unit="kg"), "base mass")
    m2: float = leaf(number(gt=0.0, le=1e4, unit="kg"), "beam + tip mass")
    L: float = leaf(number(gt=0.0, le=10.0, unit="m"), "pivot to tip")
    r: float = leaf(number(gt=0.0, le=10.0, unit="m"), "pivot to the beam's centre of mass")
    I: float = leaf(number(gt=0.0, le=1e5, unit="kg m^2"), "beam inertia about its centre of mass")  # noqa: E741
    k: float = leaf(number(gt=0.0, le=1e9, unit="N m/rad"), "torsional stiffness")
    b: float = leaf(number(ge=0.0, le=1e6, unit="N m s/rad"), "torsional damping")
    small_angle: bool = leaf(boolean, "linearised pendulum")
    substeps: int = leaf(integer(ge=1, le=100), "plant steps per PD sub-step")
    x1_0: float = leaf(number(unit="m"), "initial base position")
    theta_0: float = leaf(number(ge=-1.5, le=1.5, unit="rad"), "initial beam angle")
    params: PlantParams = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", PlantParams(**{n: getattr(self, n) for n in TRUE_PARAMS}))


@dataclass(frozen=True)
class DriveConfig:
    """``drive:`` section."""

    tick_rate: int = leaf(integer(ge=1, le=6553, unit="Hz"), "SENSOR rate")
    pd_substeps: int = leaf(integer(ge=1, le=100), "PD sub-steps per tick")
    kp: float = leaf(number(ge=0.0, unit="N/m"), "PD proportional gain")
    kd: float = leaf(number(ge=0.0, unit="N s/m"), "PD derivative gain")
    force_limit: float = leaf(number(gt=0.0, le=2.0e6, unit="N"), "amplifier clamp")
    encoder_resolution: float = leaf(number(ge=1e-9, le=1e-3, unit="m"), "encoder count")
    watchdog_ticks: int = leaf(integer(ge=1, le=65535, unit="tick"), "ticks without a setpoint")
    travel_min: float = leaf(number(unit="m"), "lower travel limit")
    travel_max: float = leaf(number(unit="m"), "upper travel limit")
    stop_decel: float = leaf(number(gt=0.0, le=1000.0, unit="m/s^2"), "safe stop deceleration")
    estop_decel: float = leaf(number(gt=0.0, le=1000.0, unit="m/s^2"), "ESTOP deceleration")
    stop_jerk: float = leaf(number(gt=0.0, le=1.0e6, unit="m/s^3"), "safe stop jerk")
    estop_jerk: float = leaf(number(gt=0.0, le=1.0e6, unit="m/s^3"), "ESTOP jerk")
    stop_hold: float = leaf(number(ge=0.0, le=10.0, unit="s"), "least hold at rest")
    stop_hold_max: float = leaf(number(ge=0.0, le=10.0, unit="s"), "longest hold")
    rest_speed: float = leaf(number(gt=0.0, le=1.0, unit="m/s"), "at rest: speed below")
    rest_force: float = leaf(number(gt=0.0, unit="N"), "at rest: force below")
    rest_ticks: int = leaf(integer(ge=1, le=10000, unit="tick"), "at rest: for this many ticks")
    stop_margin: float = leaf(number(ge=0.0, unit="m"), "a stop's distance to a travel limit")
    status_every: int = leaf(integer(ge=1, le=1000000, unit="tick"), "STATUS period")
    start_tick: int = leaf(integer(ge=0, le=2 ** 32 - 1, unit="tick"), "first tick counter value")
    device_serial: int = leaf(integer(ge=0, le=2 ** 32 - 1), "serial number")
    device_name: str = leaf(_device_name, "name")
    plan_depth: int = leaf(integer(ge=0, le=4080, unit="tick"),
                           "plan depth, a multiple of 16 (protocol 1.1; 0: no plan)")
    host_silence: float = leaf(number(gt=0.0, le=10.0, unit="s"),
                               "with a plan: no host frame for this long -> WATCHDOG")

    def _check(self, fail: Fail) -> None:
        if self.travel_min >= self.travel_max:
            fail("travel_min", f"must be below drive.travel_max ({self.travel_min} >= {self.travel_max})")
        if self.stop_hold_max < self.stop_hold:
            fail("stop_hold_max", f"must be >= drive.stop_hold ({self.stop_hold_max} < {self.stop_hold})")
        if self.tick_rate * self.pd_substeps > 65535:
            fail("pd_substeps", "tick_rate x pd_substeps must fit uint16 (pd_rate_hz)")
        if self.plan_depth % 16:
            fail("plan_depth", f"must be a multiple of 16 ticks (HELLO_ACK.plan_blocks), got {self.plan_depth}")
        for key in ("travel_min", "travel_max"):
            if abs(getattr(self, key) / self.encoder_resolution) >= 2 ** 31:
                fail(key, "does not fit int32 encoder counts")
        if self.force_limit * 1000 >= 2 ** 31:
            fail("force_limit", "does not fit int32 mN")


@dataclass(frozen=True)
class AccelConfig:
    """``accelerometer:`` section."""

    noise_std: float = leaf(number(ge=0.0, unit="m/s^2"), "noise")
    range_g: float = leaf(number(gt=0.0, le=60.0, unit="g"), "full scale")
    bits: int = leaf(integer(ge=8, le=24), "ADC bits")


@dataclass(frozen=True)
class CameraConfig:
    """``camera:`` section."""

    rate: float = leaf(number(ge=0.0, unit="Hz"), "frame rate (0: no camera)")
    delay: float = leaf(number(ge=0.0, le=10.0, unit="s"), "capture to frame")
    noise_std: float = leaf(number(ge=0.0, unit="m"), "noise")


@dataclass(frozen=True)
class UsbConfig:
    """``usb:`` section."""

    latency: float = leaf(number(ge=0.0, le=1.0, unit="s"), "drive -> host delay")
    jitter: float = leaf(number(ge=0.0, le=1.0, unit="s"), "its jitter half-width")
    jitter_dist: str = leaf(choice("uniform", "normal"), "its distribution")
    rx_latency: float = leaf(number(ge=0.0, le=1.0, unit="s"), "host -> drive delay")

    def _check(self, fail: Fail) -> None:
        if self.jitter > self.latency:
            fail("jitter", "cannot exceed usb.latency")


@dataclass(frozen=True)
class ClockConfig:
    """``clock:`` section."""

    mode: str = leaf(choice("realtime", "lockstep"), "clock")
    lockstep_timeout: float = leaf(number(ge=0.0001, le=60.0, unit="s"), "lockstep: advance anyway after")
    linger: float = leaf(number(ge=0.0, le=10.0, unit="s"), "ticking on after power-off")
    spin: float = leaf(number(ge=0.0, le=0.01, unit="s"), "realtime: spin before a deadline")
    freeze_threshold: float = leaf(number(ge=0.0001, le=10.0, unit="s"), "realtime: a freeze")
    rt_priority: int = leaf(integer(ge=0, le=99), "SCHED_FIFO priority (0: normal)")


@dataclass(frozen=True)
class SimConfig:
    """The whole validated configuration."""

    seed: int = leaf(integer(ge=0, le=2 ** 64 - 1), "master seed")
    profile: Profile = located(parse_profile, "model errors of the true machine")
    plant: PlantConfig = section(PlantConfig, "the true machine")
    drive: DriveConfig = section(DriveConfig, "the drive")
    accelerometer: AccelConfig = section(AccelConfig, "the tip accelerometer")
    camera: CameraConfig = section(CameraConfig, "the camera")
    usb: UsbConfig = section(UsbConfig, "the link")
    clock: ClockConfig = section(ClockConfig, "the emulator's clock")
    realistic: RealisticParams = section(RealisticParams, "values of the profiles' model errors")
    faults: tuple[FaultSpec, ...] = located(_parse_faults, "fault injection")

    @property
    def tick_period(self) -> float:
        """Device tick [s]."""
        return 1.0 / self.drive.tick_rate

    @property
    def latency_ticks(self) -> int:
        """Drive -> host latency in whole ticks (lockstep)."""
        return int(round(self.usb.latency * self.drive.tick_rate))

    @property
    def camera_delay_ticks(self) -> int:
        """Camera capture -> emission delay in ticks."""
        return int(round(self.camera.delay * self.drive.tick_rate))

    def _check(self, fail: Fail) -> None:
        """The rules across sections."""
        d, cam, r = self.drive, self.camera, self.realistic
        if not d.travel_min <= self.plant.x1_0 <= d.travel_max:
            fail("plant.x1_0", "must lie within the travel limits")
        delay_ticks = cam.delay * d.tick_rate
        if abs(delay_ticks - round(delay_ticks)) > 1e-6:
            fail("camera.delay", f"must be a whole number of ticks (1/{d.tick_rate} s), got {quote(cam.delay)}")
        if cam.rate > d.tick_rate:
            fail("camera.rate", "cannot exceed drive.tick_rate")
        if self.clock.mode != "lockstep" and any(f.kind == "hostpause" for f in self.faults):
            fail("faults", "hostpause needs --clock lockstep (a realtime host stall is the host's own: "
                           "freeze it with SIGSTOP)")
        # the mass matrix of (x1, theta, q) must stay positive definite
        p = self.plant.params
        free = p.m1 + p.m2 - (p.m2 * p.r) ** 2 / (p.I + p.m2 * p.r ** 2)
        if r.mode2_effective_mass >= free:
            fail("realistic.mode2_effective_mass", f"must be below {free:.4g} kg (the mass not yet taken by "
                                                   f"the first mode), got {r.mode2_effective_mass:g}")
        jitter_ticks = r.camera_jitter * d.tick_rate
        if abs(jitter_ticks - round(jitter_ticks)) > 1e-6:
            fail("realistic.camera_jitter", f"must be a whole number of ticks (1/{d.tick_rate} s), "
                                            f"got {quote(r.camera_jitter)}")
        if r.camera_jitter > cam.delay + 1e-12:
            fail("realistic.camera_jitter", f"cannot exceed camera.delay ({r.camera_jitter:g} > {cam.delay:g})")


def _read_yaml(path: Path, source: str) -> Any:
    """The file as a mapping, read by :mod:`yamlconf` (as rasidctl
    reads its own): a regular file of at most 256 KiB, bounded depth, aliases
    and scalars, duplicate keys refused, ``1e4`` a float; one-line errors."""
    try:
        text = yamlconf.read_text(path, yamlconf.MAX_CONFIG_BYTES, "a YAML file")
    except yamlconf.FileRefused as exc:
        raise ConfigError(f"{source}: cannot read: {exc.problem}") from None
    try:
        return yamlconf.parse_yaml(text, source)
    except yamlconf.DocumentError as exc:
        raise ConfigError(f"{source}: {exc.problem}") from None


_PLANT_PARSERS = {f.name: f.metadata["parse"] for f in dataclasses.fields(PlantConfig) if f.init}


def parse_true(items: list[str] | tuple[str, ...]) -> dict[str, float]:
    """Parse ``--true name=value`` overrides of the true plant parameters.

    Raises
    ------
    ConfigError
        Unknown name, not ``name=value``, not a number, or an impossible
        value (non-positive mass, length, inertia or stiffness; negative b).
    """
    out: dict[str, float] = {}
    for item in items:
        shown = cut(item)
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq:
            raise ConfigError(f"--true {shown}: expected name=value")
        if name not in TRUE_PARAMS:
            raise ConfigError(f"--true {yamlconf.shorten(item, 100)}: unknown parameter {quote(name)} "
                              f"(known: {', '.join(TRUE_PARAMS)})")
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"--true {yamlconf.shorten(item, 100)}: {quote(text)} is not a number") from None
        try:
            out[name] = _PLANT_PARSERS[name](value)
        except Invalid as bad:
            raise ConfigError(f"--true {shown}: {name}: expected {bad}") from None
    return out


def load_config(path: str | Path | None = None, *, clock: str | None = None,
                true: list[str] | tuple[str, ...] = (), faults: list[str] | tuple[str, ...] = (),
                seed: int | None = None, profile: str | None = None) -> SimConfig:
    """Defaults, then ``path``, then command-line overrides; validated once.

    Parameters
    ----------
    path : path, optional
        YAML file overriding the defaults key by key.
    clock : {"realtime", "lockstep"}, optional
        ``--clock``.
    true : list of str
        ``--true name=value`` items.
    faults : list of str
        ``--fault`` spec strings (appended to the file's ``faults``).
    seed : int, optional
        ``--seed``.
    profile : str, optional
        ``--profile`` (:func:`sim_device.profile.parse_profile`); overrides the
        file's ``profile:``.

    Raises
    ------
    ConfigError
        One line naming the source and key path.
    """
    layers = yamlconf.Layers(_read_yaml(DEFAULTS_PATH, DEFAULTS_SOURCE), DEFAULTS_SOURCE)
    if path is not None:
        layers.apply(_read_yaml(Path(path), str(path)), str(path))
    # each flag is checked with its own message first, then layered like a file
    if clock is not None:
        layers.apply({"clock": {"mode": clock}}, "--clock")
    if true:
        layers.apply({"plant": parse_true(list(true))}, "--true")
    if seed is not None:
        layers.apply({"seed": seed}, "--seed")
    if profile is not None:
        parse_profile(profile, "--profile")
        layers.apply({"profile": profile}, "--profile")
    cli_faults = tuple(parse_fault(item, f"--fault {cut(item)}") for item in faults)
    try:
        cfg = layers.build(SimConfig)
    except yamlconf.DocumentError as exc:
        raise ConfigError(str(exc)) from None
    return dataclasses.replace(cfg, faults=cfg.faults + cli_faults) if cli_faults else cfg


def with_changes(cfg: SimConfig, **sections: dict) -> SimConfig:
    """Copy of ``cfg`` with some section fields replaced (tests, benchmark).

    ``with_changes(cfg, drive={"watchdog_ticks": 10})``; ``plant={"m2": 3.0}``
    changes ``plant.params`` too; ``profile="friction+mode2"`` sets the
    profile. The values are not re-validated.
    """
    out = cfg
    for name, changes in sections.items():
        if name == "profile":
            out = dataclasses.replace(out, profile=parse_profile(changes, "profile"))
            continue
        out = dataclasses.replace(out, **{name: dataclasses.replace(getattr(out, name), **changes)})
    return out
