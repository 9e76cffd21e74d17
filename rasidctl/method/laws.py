"""Which control law runs: ``--controller NAME`` for NAME in :data:`LAWS`.

Closed loop, on the estimate (each force becomes a setpoint by Eq. 13):

* ``vsc`` — ours: the paper's sliding surface and Eq. 12 gains, with a
  reaching rate ``λ < 1`` (``control.reaching_rate``) and the model-based
  reference with force feed-forward (``control.reference``);
* ``vsc-paper`` — exactly the paper's law: Eq. 9–12, ``λ = 1``, reference
  ``[x_d, x_d, ẋ_d, ẋ_d]``, no feed-forward;
* ``lqr`` — full state feedback on the same estimate (the paper's
  comparison), LQR gains from ``control.lqr_q``, ``control.lqr_r``.

``vsc`` and ``lqr`` act on time (``control.on_time``, the default): the
feed-forward force is the one for the instant the drive's PD meets the
setpoint, and Eq. 13 puts the setpoint at the base position of that instant
(:func:`rasidctl.method.pd_reference.plan_closed_loop`); without it (and always for
``vsc-paper``) the drive reaches each force one tick late, as in the paper.

The drive's PD alone (no feedback from the host; :mod:`rasidctl.method.pd_reference`):

* ``pd-paper`` — the paper's baseline: the tip trajectory sent straight to
  the drive's PD loop, ``x_d(k)`` for the interval of tick ``k``, reached one
  tick late, no feed-forward (:class:`~rasidctl.method.control.PDPassThrough`);
* ``pd`` — the fair PD, what a user of a rigid-axis servo would run: the
  setpoint on time (the target of the end of the interval) with
  acceleration and velocity feed-forward through the setpoint
  (``control.pd_accel_ff`` [kg], ``control.pd_velocity_ff`` [N s/m]), gains
  ``pd.kp``, ``pd.kd`` (the drive's);
* ``ff`` — model inversion (flatness): Eq. 13 of the model reference's force
  ``F_d`` along its base trajectory ``x1_d``, on time, open loop;
* ``shaper-zv``, ``shaper-zvd``, ``shaper-ei``, ``shaper-mzv`` — the tip
  trajectory input-shaped at a mode (:mod:`rasidctl.method.shaping`;
  ``control.shaper_hz``, ``control.shaper_damping``, default the beam mode
  under the drive's PD; ``control.shaper_tolerance`` for EI), advanced by the
  shaper's centroid, run on the fair ``pd``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rasidctl.config import LAW_NAMES, Config
from rasidctl.method.control import FeedForwardPD, LQRController, PDPassThrough, SetpointConverter, VSCController
from rasidctl.method.design import VSCDesign, design_vsc, lqr_gain
from rasidctl.errors import InputError
from rasidctl.method.pd_reference import on_time_lead, plan_closed_loop, plan_on_time
from rasidctl.method.reference import Reference, plan_reference
from rasidctl.method.shaping import Shaper, pd_beam_mode, shape_trajectory, shaper
from rasidctl.method.trajectory import Trajectory

#: The laws, closed loop first, then the drive's PD alone.
LAWS = LAW_NAMES  # (declared with the configuration, which checks control.law against it)
#: The law a run without ``--controller`` and without ``control.law`` runs.
DEFAULT_LAW = "vsc"


def law_of(controller: str | None, config) -> str:
    """The law a run runs.

    Parameters
    ----------
    controller : str or None
        ``--controller``, or a job's ``controller`` (it wins when given).
    config : Config
        The configuration (its ``control.law``).

    Returns
    -------
    str
        ``controller``, else ``control.law``, else :data:`DEFAULT_LAW`.
    """
    if controller is not None:
        return controller
    return config.control.law or DEFAULT_LAW


@dataclass
class Law:
    """A controller ready to run and the reference it tracks.

    Attributes
    ----------
    name : str
    controller : object
        ``step(state, ref, f_ff, x1_drive) -> (force, setpoint)``.
    reference : Reference
        What the daemon plays, tick by tick (its tip slots are what the tip is scored against).
    commanded : Trajectory
        The tip trajectory the law's motion follows — the shaped command for
        the shapers, the given trajectory otherwise (on the reference's time
        axis): what the pre-ENABLE motion check plans the base motion from.
    shaper : Shaper or None
        The shapers' impulse sequence.
    rejects_disturbance : bool
        Whether the loop subtracts the estimator's disturbance force ``d̂``
        (``estimator.disturbance_noise > 0``) from the law's feed-forward, so
        the base's total force is the law's: ``vsc`` and ``lqr``; not the
        paper's law, nor the laws of the drive's PD alone (they use no estimate).
    """

    name: str
    controller: object
    reference: Reference
    commanded: Trajectory | None = None
    shaper: Shaper | None = None
    rejects_disturbance: bool = False


def feedforward_mass(config: Config) -> float:
    """``m_ff`` [kg]: ``control.pd_accel_ff``, or the rigid moving mass ``m1 + m2``."""
    mass = config.control.pd_accel_ff
    return config.plant.m1 + config.plant.m2 if mass is None else mass


def shaper_mode(config: Config) -> tuple[float, float]:
    """The shapers' mode ``(frequency [Hz], damping ratio)``: ``control.shaper_hz`` and
    ``control.shaper_damping``, each defaulting to the beam mode under the drive's PD
    (:func:`rasidctl.method.shaping.pd_beam_mode`)."""
    ctl = config.control
    if ctl.shaper_hz is not None and ctl.shaper_damping is not None:
        return ctl.shaper_hz, ctl.shaper_damping
    frequency, damping = pd_beam_mode(config.plant, config.pd)
    return (frequency if ctl.shaper_hz is None else ctl.shaper_hz,
            damping if ctl.shaper_damping is None else ctl.shaper_damping)


def build_law(
    config: Config, name: str, trajectory: Trajectory, design: VSCDesign | None = None
) -> Law:
    """The controller ``name`` for ``config`` and its reference for ``trajectory``."""
    if name not in LAWS:
        raise InputError(f"unknown controller {name!r}; expected one of {', '.join(LAWS)}")
    rate = config.rates.control_hz
    ctl = config.control
    limit = config.actuator.force_limit

    def converter() -> SetpointConverter:
        return SetpointConverter(config.pd.kp, config.pd.kd, config.rates.control_period, ctl.setpoint_resolution)

    if name == "pd-paper":
        return Law(name, PDPassThrough(config.pd.kp, limit), plan_reference(trajectory, rate, config.plant, "paper"),
                   trajectory)
    if name in ("pd", "ff") or name.startswith("shaper-"):
        lead = on_time_lead(config.rates)
        mass, damping = feedforward_mass(config), ctl.pd_velocity_ff
        if name == "ff":
            reference = plan_on_time(trajectory, rate, config.plant, lead, "model")
            return Law(name, FeedForwardPD(converter(), limit), reference, trajectory)
        if name == "pd":
            reference = plan_on_time(trajectory, rate, config.plant, lead, "rigid", mass=mass, damping=damping)
            return Law(name, FeedForwardPD(converter(), limit), reference, trajectory)
        frequency, zeta = shaper_mode(config)
        impulses = shaper(name[len("shaper-"):], frequency, zeta, ctl.shaper_tolerance)
        move = shape_trajectory(trajectory, impulses, rate)
        reference = plan_on_time(move.tip, rate, config.plant, lead, "rigid", command=move.command,
                                 mass=mass, damping=damping)
        return Law(name, FeedForwardPD(converter(), limit), reference, move.command, impulses)
    design = design_vsc(config) if design is None else design
    if name == "vsc-paper":
        controller = VSCController(design, limit, converter(), reaching_rate=1.0)
        return Law(name, controller, plan_reference(trajectory, rate, config.plant, "paper"), trajectory)
    lead = on_time_lead(config.rates) if ctl.on_time else 0.0
    if ctl.reference == "model" and lead:
        reference = plan_closed_loop(trajectory, rate, config.plant, lead)
    else:
        reference = plan_reference(trajectory, rate, config.plant, ctl.reference)
    period = config.rates.control_period
    if name == "lqr":
        K = lqr_gain(design.discrete.Ad, design.discrete.Bd, np.diag(ctl.lqr_q), ctl.lqr_r)
        return Law(name, LQRController(K, limit, converter(), lead, period), reference, trajectory,
                   rejects_disturbance=True)
    controller = VSCController(design, limit, converter(), reaching_rate=ctl.reaching_rate, lead=lead, period=period)
    return Law(name, controller, reference, trajectory, rejects_disturbance=True)
