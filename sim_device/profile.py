"""Drive profiles: which model errors the emulated machine has.

``ideal`` (the default) is the paper's model exactly: a frictionless base, an
ideal current-mode amplifier, one flexible mode, ideal sensors apart from
their noise -- the emulator as it always was, bit for bit. ``realistic``
adds every effect below; any ``+``-joined list of effect names turns on
just those (``friction``, ``mode2+accel-filter``), which is how each effect
is measured alone.

=================  ===========================================================
effect             what the true machine then has
=================  ===========================================================
friction           Coulomb + viscous friction on the base with stiction
                   (stick-slip; :mod:`sim_device.flexplant`)
cogging            a force ripple periodic in the base position (the linear
                   motor's cogging: amplitude, magnetic pitch, phase)
force-constant     the amplifier delivers ``k_f F_cmd``, ``k_f != 1``
mode2              a second flexible beam mode (frequency, damping, tip
                   participation, effective mass), coupled to the base
accel-bias         a constant accelerometer bias
accel-filter       the accelerometer's low-pass (its bandwidth; one pole, or two)
camera-jitter      the camera's delay varies frame to frame (whole ticks)
=================  ===========================================================

The values of the effects live in the ``realistic:`` section of
``sim_device/defaults.yaml`` (each with its source in docs/emulator.md) and
can be overridden key by key in a ``--config`` file; they act only when the
profile turns their effect on. Nothing of this is announced to the host:
HELLO_ACK is the same under every profile.
"""

from __future__ import annotations

from dataclasses import dataclass

from yamlconf import leaf
from yamlconf.values import integer, number

from .errors import ConfigError, quote

__all__ = ["EFFECTS", "PROFILES", "EFFECT_KEYS", "Profile", "RealisticParams",
           "parse_profile", "effect_values", "MAX_PROFILE_TEXT"]

#: Every effect name, in the order of the table above.
EFFECTS = ("friction", "cogging", "force-constant", "mode2", "accel-bias", "accel-filter",
           "camera-jitter")

#: The ``realistic:`` keys each effect uses.
EFFECT_KEYS = {
    "friction": ("friction_coulomb", "friction_static", "friction_viscous"),
    "cogging": ("cogging_amplitude", "cogging_pitch", "cogging_phase"),
    "force-constant": ("force_constant",),
    "mode2": ("mode2_frequency", "mode2_damping", "mode2_participation", "mode2_effective_mass"),
    "accel-bias": ("accel_bias",),
    "accel-filter": ("accel_bandwidth", "accel_filter_order", "accel_damping"),
    "camera-jitter": ("camera_jitter",),
}

#: Named profiles and the effects they turn on.
PROFILES = {"ideal": frozenset(), "realistic": frozenset(EFFECTS)}

#: Longest profile text accepted [characters] (``+``-joined names of all effects fit).
MAX_PROFILE_TEXT = 160


@dataclass(frozen=True)
class RealisticParams:
    """The ``realistic:`` section: values of every effect (SI units).

    Attributes
    ----------
    friction_coulomb, friction_static : float
        Sliding (Coulomb) friction and breakaway (static) friction [N],
        ``static >= coulomb``.
    friction_viscous : float
        Viscous friction coefficient [N s/m].
    cogging_amplitude : float
        Peak of the cogging force [N].
    cogging_pitch : float
        Its spatial period [m] (the motor's magnetic pitch).
    cogging_phase : float
        Phase at ``x1 = 0`` [rad]: ``F_cog = A sin(2 pi x1 / pitch + phase)``.
    force_constant : float
        ``k_f``: applied force / commanded force (1 = ideal amplifier).
    mode2_frequency : float
        Undamped frequency of the second mode with the base held [Hz].
    mode2_damping : float
        Its damping ratio.
    mode2_participation : float
        Tip participation ``p``: with the base held, ``q'' + 2 zeta w q' + w^2 q
        = -p x1''`` for the mode's tip displacement ``q``.
    mode2_effective_mass : float
        Its effective (participating) mass ``m_eff`` [kg]; the modal mass at the
        tip coordinate is ``m_eff / p^2``.
    accel_bias : float
        Constant bias of the accelerometer [m/s^2].
    accel_bandwidth : float
        Corner frequency of its low-pass [Hz] (order 2: the natural frequency).
    accel_filter_order : int
        1: one pole (the ADXL50's demodulator pole); 2: a two-pole post filter.
    accel_damping : float
        Damping ratio of a second-order low-pass (0.7071: Butterworth).
    camera_jitter : float
        Half-width of the camera delay's uniform jitter [s] (whole ticks).
    """

    friction_coulomb: float = leaf(number(ge=0.0, le=1e4, unit="N"), "sliding friction")
    friction_static: float = leaf(number(ge=0.0, le=1e4, unit="N"), "breakaway friction")
    friction_viscous: float = leaf(number(ge=0.0, le=1e5, unit="N s/m"), "viscous friction")
    cogging_amplitude: float = leaf(number(ge=0.0, le=1e4, unit="N"), "cogging peak")
    cogging_pitch: float = leaf(number(ge=1e-4, le=10.0, unit="m"), "cogging period")
    cogging_phase: float = leaf(number(ge=-10.0, le=10.0, unit="rad"), "cogging phase at x1 = 0")
    force_constant: float = leaf(number(gt=0.0, le=2.0), "applied / commanded force")
    mode2_frequency: float = leaf(number(ge=1.0, le=5000.0, unit="Hz"), "second mode, base held")
    mode2_damping: float = leaf(number(ge=0.0, le=0.99), "its damping ratio")
    mode2_participation: float = leaf(number(ge=-2.0, le=2.0), "its tip participation")
    mode2_effective_mass: float = leaf(number(gt=0.0, le=1e4, unit="kg"), "its effective mass")
    accel_bias: float = leaf(number(ge=-100.0, le=100.0, unit="m/s^2"), "accelerometer bias")
    accel_bandwidth: float = leaf(number(ge=1.0, le=1e5, unit="Hz"), "accelerometer low-pass corner")
    accel_filter_order: int = leaf(integer(ge=1, le=2), "its order")
    accel_damping: float = leaf(number(ge=0.1, le=10.0), "damping ratio of an order-2 low-pass")
    camera_jitter: float = leaf(number(ge=0.0, le=10.0, unit="s"), "camera delay jitter half-width")

    def _check(self, fail) -> None:
        """The rules within the section (the others, which need the plant and the
        camera, are :meth:`sim_device.config.SimConfig._check`'s)."""
        if self.friction_static < self.friction_coulomb:
            fail("friction_static", "must be >= realistic.friction_coulomb "
                                    f"({self.friction_static:g} < {self.friction_coulomb:g})")
        if abs(self.mode2_participation) < 1e-3:
            fail("mode2_participation", "must be at least 1e-3 in magnitude "
                                        "(a mode the base does not excite; turn mode2 off instead)")


@dataclass(frozen=True)
class Profile:
    """A validated profile: its text and the effects it turns on.

    Attributes
    ----------
    name : str
        As given (``ideal``, ``realistic`` or ``effect+effect...``).
    effects : frozenset of str
        Subset of :data:`EFFECTS`.
    """

    name: str
    effects: frozenset

    def has(self, effect: str) -> bool:
        """The profile turns ``effect`` on."""
        return effect in self.effects

    @property
    def ideal(self) -> bool:
        """No effect on: the emulator of the paper's model, unchanged."""
        return not self.effects


def parse_profile(text, source: str = "--profile") -> Profile:
    """Parse a profile name (``ideal``, ``realistic``) or ``+``-joined effect names.

    Raises
    ------
    ConfigError
        Not a string, too long, empty parts, an unknown name, or ``ideal`` /
        ``realistic`` combined with anything.
    """
    known = ", ".join(list(PROFILES) + list(EFFECTS))
    if not isinstance(text, str):
        raise ConfigError(f"{source}: expected a profile name, got {quote(text)}")
    if len(text) > MAX_PROFILE_TEXT:
        raise ConfigError(f"{source}: profile {quote(text)} is longer than {MAX_PROFILE_TEXT} characters")
    name = text.strip()
    if name in PROFILES:
        return Profile(name, PROFILES[name])
    parts = [p.strip() for p in name.split("+")]
    effects = set()
    for part in parts:
        if part in PROFILES:
            raise ConfigError(f"{source}: profile {quote(text)}: {part!r} is a profile of its own "
                              "and cannot be combined (use one profile, or a list of effects)")
        if part not in EFFECTS:
            what = "empty effect name" if not part else f"unknown effect {quote(part)}"
            raise ConfigError(f"{source}: profile {quote(text)}: {what} (known: {known})")
        effects.add(part)
    return Profile(name, frozenset(effects))


def effect_values(profile: Profile, params: RealisticParams) -> dict:
    """``{key: value}`` of the ``realistic:`` values the profile's effects use."""
    return {key: getattr(params, key) for e in EFFECTS if profile.has(e) for key in EFFECT_KEYS[e]}
