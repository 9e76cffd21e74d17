"""Configuration: packaged defaults, ``--config`` YAML overrides, validation.

The defaults live in ``sim_device/defaults.yaml`` (loaded relative to this
file). A user file overrides them key by key. Every value is validated once
here; errors are one line naming the source and the key path::

    bad.yaml: plant.m2: expected a number > 0 [kg], got -1
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

# the bounded YAML reader rasidctl uses too (no physics, no project imports):
# both read a document the same way
import yamlconf

from .errors import ConfigError, cut, quote
from .faults import FaultSpec, parse_fault
from .plant import PlantParams
from .profile import PROFILES, Profile, RealisticParams, parse_profile

__all__ = ["DEFAULTS_PATH", "SimConfig", "PlantConfig", "DriveConfig", "AccelConfig",
           "CameraConfig", "UsbConfig", "ClockConfig", "load_config", "parse_true",
           "TRUE_PARAMS", "with_changes"]

DEFAULTS_PATH = Path(__file__).with_name("defaults.yaml")


@dataclass(frozen=True)
class PlantConfig:
    """``plant:`` section (see defaults.yaml for meanings and units)."""

    params: PlantParams
    small_angle: bool
    substeps: int
    x1_0: float
    theta_0: float


@dataclass(frozen=True)
class DriveConfig:
    """``drive:`` section."""

    tick_rate: int
    pd_substeps: int
    kp: float
    kd: float
    force_limit: float
    encoder_resolution: float
    watchdog_ticks: int
    travel_min: float
    travel_max: float
    stop_decel: float
    estop_decel: float
    stop_jerk: float
    estop_jerk: float
    stop_hold: float
    stop_hold_max: float
    rest_speed: float
    rest_force: float
    rest_ticks: int
    stop_margin: float
    status_every: int
    start_tick: int
    device_serial: int
    device_name: str


@dataclass(frozen=True)
class AccelConfig:
    """``accelerometer:`` section."""

    noise_std: float
    range_g: float
    bits: int


@dataclass(frozen=True)
class CameraConfig:
    """``camera:`` section."""

    rate: float
    delay: float
    noise_std: float


@dataclass(frozen=True)
class UsbConfig:
    """``usb:`` section."""

    latency: float
    jitter: float
    jitter_dist: str
    rx_latency: float


@dataclass(frozen=True)
class ClockConfig:
    """``clock:`` section."""

    mode: str
    lockstep_timeout: float
    linger: float
    spin: float
    freeze_threshold: float
    rt_priority: int


@dataclass(frozen=True)
class SimConfig:
    """The whole validated configuration."""

    seed: int
    plant: PlantConfig
    drive: DriveConfig
    accelerometer: AccelConfig
    camera: CameraConfig
    usb: UsbConfig
    clock: ClockConfig
    faults: tuple[FaultSpec, ...] = field(default=())
    profile: Profile = field(default=Profile("ideal", PROFILES["ideal"]))
    realistic: RealisticParams | None = None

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


# ---------------------------------------------------------------------------
# validators: value -> cleaned value, or raise _Bad(expectation)
# ---------------------------------------------------------------------------

class _Bad(Exception):
    pass


def _num(lo: float | None = None, lo_open: bool = False, hi: float | None = None,
         unit: str = "") -> Callable[[Any], float]:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    text = "a number" + (" " + " and ".join(parts) if parts else "") + (f" [{unit}]" if unit else "")

    suffix = f" [{unit}]" if unit else ""

    def check(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _Bad(text)
        v = float(v)
        # a number out of range is told the bound it crossed
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise _Bad(f"a number {'>' if lo_open else '>='} {lo:g}{suffix}")
        if hi is not None and v > hi:
            raise _Bad(f"a number <= {hi:g}{suffix}")
        return v
    check.text = text
    return check


def _int(lo: int, hi: int, unit: str = "") -> Callable[[Any], int]:
    text = f"an integer in [{lo}, {hi}]" + (f" [{unit}]" if unit else "")

    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _Bad(text)
        return int(v)
    return check


def _bool(v):
    if not isinstance(v, bool):
        raise _Bad("true or false")
    return v


def _choice(*options: str):
    def check(v):
        if v not in options:
            raise _Bad("one of " + ", ".join(options))
        return v
    return check


def _name(v):
    if not isinstance(v, str) or not v or len(v) > 8 or not v.isascii() or "\0" in v:
        raise _Bad("1 to 8 ASCII characters")
    return v


POS = dict(lo=0.0, lo_open=True)
NONNEG = dict(lo=0.0)

SCHEMA: dict[str, dict[str, Callable]] = {
    "plant": {
        # the upper bounds are rasidctl's (rasidctl/config/schema.py, PlantParams)
        "m1": _num(**POS, hi=1e4, unit="kg"), "m2": _num(**POS, hi=1e4, unit="kg"),
        "L": _num(**POS, hi=10.0, unit="m"), "r": _num(**POS, hi=10.0, unit="m"),
        "I": _num(**POS, hi=1e5, unit="kg m^2"), "k": _num(**POS, hi=1e9, unit="N m/rad"),
        "b": _num(**NONNEG, hi=1e6, unit="N m s/rad"),
        "small_angle": _bool, "substeps": _int(1, 100),
        "x1_0": _num(unit="m"), "theta_0": _num(lo=-1.5, hi=1.5, unit="rad"),
    },
    "drive": {
        "tick_rate": _int(1, 6553, "Hz"), "pd_substeps": _int(1, 100),
        "kp": _num(**NONNEG, unit="N/m"), "kd": _num(**NONNEG, unit="N s/m"),
        "force_limit": _num(**POS, hi=2.0e6, unit="N"),
        "encoder_resolution": _num(lo=1e-9, hi=1e-3, unit="m"),
        "watchdog_ticks": _int(1, 65535, "tick"),
        "travel_min": _num(unit="m"), "travel_max": _num(unit="m"),
        "stop_decel": _num(**POS, hi=1000.0, unit="m/s^2"),
        "estop_decel": _num(**POS, hi=1000.0, unit="m/s^2"),
        "stop_jerk": _num(**POS, hi=1.0e6, unit="m/s^3"),
        "estop_jerk": _num(**POS, hi=1.0e6, unit="m/s^3"),
        "stop_hold": _num(**NONNEG, hi=10.0, unit="s"),
        "stop_hold_max": _num(**NONNEG, hi=10.0, unit="s"),
        "rest_speed": _num(**POS, hi=1.0, unit="m/s"), "rest_force": _num(**POS, unit="N"),
        "rest_ticks": _int(1, 10000, "tick"), "stop_margin": _num(**NONNEG, unit="m"),
        "status_every": _int(1, 1000000, "tick"), "start_tick": _int(0, 2 ** 32 - 1, "tick"),
        "device_serial": _int(0, 2 ** 32 - 1), "device_name": _name,
    },
    "accelerometer": {
        "noise_std": _num(**NONNEG, unit="m/s^2"), "range_g": _num(**POS, hi=60.0, unit="g"),
        "bits": _int(8, 24),
    },
    "camera": {
        "rate": _num(**NONNEG, unit="Hz"), "delay": _num(**NONNEG, hi=10.0, unit="s"),
        "noise_std": _num(**NONNEG, unit="m"),
    },
    "usb": {
        "latency": _num(**NONNEG, hi=1.0, unit="s"), "jitter": _num(**NONNEG, hi=1.0, unit="s"),
        "jitter_dist": _choice("uniform", "normal"),
        "rx_latency": _num(**NONNEG, hi=1.0, unit="s"),
    },
    "clock": {
        "mode": _choice("realtime", "lockstep"),
        "lockstep_timeout": _num(lo=0.0001, hi=60.0, unit="s"),
        "linger": _num(**NONNEG, hi=10.0, unit="s"),
        "spin": _num(**NONNEG, hi=0.01, unit="s"),
        "freeze_threshold": _num(lo=0.0001, hi=10.0, unit="s"),
        "rt_priority": _int(0, 99),
    },
    # values of the model errors of the non-ideal profiles (sim_device/profile.py);
    # they act only on the effects the profile turns on
    "realistic": {
        "friction_coulomb": _num(**NONNEG, hi=1e4, unit="N"),
        "friction_static": _num(**NONNEG, hi=1e4, unit="N"),
        "friction_viscous": _num(**NONNEG, hi=1e5, unit="N s/m"),
        "cogging_amplitude": _num(**NONNEG, hi=1e4, unit="N"),
        "cogging_pitch": _num(lo=1e-4, hi=10.0, unit="m"),
        "cogging_phase": _num(lo=-10.0, hi=10.0, unit="rad"),
        "force_constant": _num(**POS, hi=2.0),
        "mode2_frequency": _num(lo=1.0, hi=5000.0, unit="Hz"),
        "mode2_damping": _num(**NONNEG, hi=0.99),
        "mode2_participation": _num(lo=-2.0, hi=2.0),
        "mode2_effective_mass": _num(**POS, hi=1e4, unit="kg"),
        "accel_bias": _num(lo=-100.0, hi=100.0, unit="m/s^2"),
        "accel_bandwidth": _num(lo=1.0, hi=1e5, unit="Hz"),
        "accel_filter_order": _int(1, 2),
        "accel_damping": _num(lo=0.1, hi=10.0),
        "camera_jitter": _num(**NONNEG, hi=10.0, unit="s"),
    },
}
TOP = ("seed", "faults", "profile")
TRUE_PARAMS = PlantParams.names()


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


_got = yamlconf.brief  # a value quoted in a message: at most ~80 characters


def _merge(base: dict, data: Any, source: str) -> None:
    if data is None:
        return
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of sections at the top level")
    for key, value in data.items():
        if key == "seed":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{source}: seed: expected an integer >= 0, got {_got(value)}")
            base["seed"] = value
        elif key == "profile":
            base["profile"] = parse_profile(value, f"{source}: profile")
        elif key == "faults":
            if value is None:
                value = []
            if not isinstance(value, list):
                raise ConfigError(f"{source}: faults: expected a list, got {_got(value)}")
            base["faults"] = list(value)
        elif key in SCHEMA:
            if value is None:
                continue
            if not isinstance(value, dict):
                raise ConfigError(f"{source}: {key}: expected a mapping, got {_got(value)}")
            for sub, v in value.items():
                check = SCHEMA[key].get(sub)
                if check is None:
                    raise ConfigError(f"{source}: {key}.{yamlconf.shorten(str(sub), 100)}: unknown key (known: "
                                      + ", ".join(SCHEMA[key]) + ")")
                try:
                    base[key][sub] = check(v)
                except _Bad as bad:
                    raise ConfigError(f"{source}: {key}.{sub}: expected {bad}, got {_got(v)}") from None
        else:
            raise ConfigError(f"{source}: {yamlconf.shorten(str(key), 100)}: unknown key (known: "
                              + ", ".join(list(SCHEMA) + list(TOP)) + ")")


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
                      f"{MAX_FAULT_TEXT} characters, got {_got(item)}")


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
            raise ConfigError(f"--true {yamlconf.shorten(item, 100)}: unknown parameter {_got(name)} "
                              f"(known: {', '.join(TRUE_PARAMS)})")
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"--true {yamlconf.shorten(item, 100)}: {_got(text)} is not a number") from None
        try:
            out[name] = SCHEMA["plant"][name](value)
        except _Bad as bad:
            raise ConfigError(f"--true {shown}: {name}: expected {bad}") from None
    return out


def load_config(path: str | Path | None = None, *, clock: str | None = None,
                true: list[str] | tuple[str, ...] = (), faults: list[str] | tuple[str, ...] = (),
                seed: int | None = None, profile: str | None = None) -> SimConfig:
    """Defaults, then ``path``, then command-line overrides; validated.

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
    base: dict[str, Any] = {s: {} for s in SCHEMA}
    base["seed"] = 1
    base["faults"] = []
    base["profile"] = Profile("ideal", PROFILES["ideal"])
    _merge(base, _read_yaml(DEFAULTS_PATH, str(DEFAULTS_PATH)), "defaults.yaml")
    missing = [f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s] if k not in base[s]]
    if missing:  # pragma: no cover - packaging error
        raise ConfigError(f"defaults.yaml: missing keys {', '.join(missing)}")
    source = "defaults"
    if path is not None:
        source = str(path)
        _merge(base, _read_yaml(Path(path), source), source)
    file_faults = []
    for i, item in enumerate(base["faults"]):
        _check_fault_item(item, f"{source}: faults[{i}]")
        file_faults.append(parse_fault(item, f"{source}: faults[{i}]"))
    cli_faults = [parse_fault(item, f"--fault {cut(item)}") for item in faults]
    if clock is not None:
        base["clock"]["mode"] = _choice("realtime", "lockstep")(clock)
    base["plant"].update(parse_true(list(true)))
    if seed is not None:
        base["seed"] = seed
    if profile is not None:
        base["profile"] = parse_profile(profile, "--profile")
    return _build(base, source, tuple(file_faults + cli_faults))


def _build(base: dict, source: str, faults: tuple) -> SimConfig:
    p = dict(base["plant"])
    params = PlantParams(**{n: p.pop(n) for n in TRUE_PARAMS})
    d = base["drive"]
    if d["travel_min"] >= d["travel_max"]:
        raise ConfigError(f"{source}: drive.travel_min: must be below drive.travel_max "
                          f"({d['travel_min']} >= {d['travel_max']})")
    if d["stop_hold_max"] < d["stop_hold"]:
        raise ConfigError(f"{source}: drive.stop_hold_max: must be >= drive.stop_hold "
                          f"({d['stop_hold_max']} < {d['stop_hold']})")
    if d["tick_rate"] * d["pd_substeps"] > 65535:
        raise ConfigError(f"{source}: drive.pd_substeps: tick_rate x pd_substeps must fit "
                          "uint16 (pd_rate_hz)")
    res = d["encoder_resolution"]
    for key in ("travel_min", "travel_max"):
        if abs(d[key] / res) >= 2 ** 31:
            raise ConfigError(f"{source}: drive.{key}: does not fit int32 encoder counts")
    if d["force_limit"] * 1000 >= 2 ** 31:
        raise ConfigError(f"{source}: drive.force_limit: does not fit int32 mN")
    if not d["travel_min"] <= p["x1_0"] <= d["travel_max"]:
        raise ConfigError(f"{source}: plant.x1_0: must lie within the travel limits")
    cam = base["camera"]
    delay_ticks = cam["delay"] * d["tick_rate"]
    if abs(delay_ticks - round(delay_ticks)) > 1e-6:
        raise ConfigError(f"{source}: camera.delay: must be a whole number of ticks "
                          f"(1/{d['tick_rate']} s), got {quote(cam['delay'])}")
    if cam["rate"] > d["tick_rate"]:
        raise ConfigError(f"{source}: camera.rate: cannot exceed drive.tick_rate")
    usb = base["usb"]
    if usb["jitter"] > usb["latency"]:
        raise ConfigError(f"{source}: usb.jitter: cannot exceed usb.latency")
    realistic = _check_realistic(base, params, source)
    return SimConfig(
        seed=base["seed"],
        plant=PlantConfig(params=params, **p),
        drive=DriveConfig(**d),
        accelerometer=AccelConfig(**base["accelerometer"]),
        camera=CameraConfig(**cam),
        usb=UsbConfig(**usb),
        clock=ClockConfig(**base["clock"]),
        faults=faults,
        profile=base["profile"],
        realistic=realistic,
    )


def _check_realistic(base: dict, params: PlantParams, source: str) -> RealisticParams:
    """The ``realistic:`` values, with the checks that need other sections."""
    r = RealisticParams(**base["realistic"])
    where = f"{source}: realistic"
    if r.friction_static < r.friction_coulomb:
        raise ConfigError(f"{where}.friction_static: must be >= realistic.friction_coulomb "
                          f"({r.friction_static:g} < {r.friction_coulomb:g})")
    if abs(r.mode2_participation) < 1e-3:
        raise ConfigError(f"{where}.mode2_participation: must be at least 1e-3 in magnitude "
                          "(a mode the base does not excite; turn mode2 off instead)")
    # the mass matrix of (x1, theta, q) must stay positive definite
    free = params.m1 + params.m2 - (params.m2 * params.r) ** 2 / (params.I + params.m2 * params.r ** 2)
    if r.mode2_effective_mass >= free:
        raise ConfigError(f"{where}.mode2_effective_mass: must be below {free:.4g} kg "
                          f"(the mass not yet taken by the first mode), got {r.mode2_effective_mass:g}")
    rate = base["drive"]["tick_rate"]
    ticks = r.camera_jitter * rate
    if abs(ticks - round(ticks)) > 1e-6:
        raise ConfigError(f"{where}.camera_jitter: must be a whole number of ticks "
                          f"(1/{rate} s), got {quote(r.camera_jitter)}")
    if r.camera_jitter > base["camera"]["delay"] + 1e-12:
        raise ConfigError(f"{where}.camera_jitter: cannot exceed camera.delay "
                          f"({r.camera_jitter:g} > {base['camera']['delay']:g})")
    return r


def with_changes(cfg: SimConfig, **sections: dict) -> SimConfig:
    """Copy of ``cfg`` with some section fields replaced (tests, benchmark).

    ``with_changes(cfg, drive={"watchdog_ticks": 10})``; ``plant`` may carry
    parameter names too; ``profile="friction+mode2"`` sets the profile
    (the ``realistic`` section's values are not re-validated).
    """
    out = cfg
    for name, changes in sections.items():
        if name == "profile":
            out = replace(out, profile=parse_profile(changes, "profile"))
            continue
        sec = getattr(out, name)
        if name == "plant":
            pnames = {k: v for k, v in changes.items() if k in TRUE_PARAMS}
            rest = {k: v for k, v in changes.items() if k not in TRUE_PARAMS}
            sec = replace(sec, params=replace(sec.params, **pnames), **rest)
        else:
            sec = replace(sec, **changes)
        out = replace(out, **{name: sec})
    return out
