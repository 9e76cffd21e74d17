"""Which control law runs: ``--controller vsc | vsc-paper | lqr | pd``.

* ``vsc`` — ours: the paper's sliding surface and Eq. 12 gains, with a
  reaching rate ``λ < 1`` (``control.reaching_rate``) and the model-based
  reference with force feed-forward (``control.reference``);
* ``vsc-paper`` — exactly the paper's law: Eq. 9–12, ``λ = 1``, reference
  ``[x_d, x_d, ẋ_d, ẋ_d]``, no feed-forward;
* ``lqr`` — full state feedback on the same estimate (the paper's
  comparison), LQR gains from ``control.lqr_q``, ``control.lqr_r``;
* ``pd`` — the tip trajectory sent straight to the drive's PD loop (the
  paper's baseline).

Every law converts its force to a setpoint with Eq. 13 except ``pd``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rasidctl.config import Config
from rasidctl.control import LQRController, PDPassThrough, SetpointConverter, VSCController
from rasidctl.design import VSCDesign, design_vsc, lqr_gain
from rasidctl.errors import InputError
from rasidctl.reference import Reference, plan_reference
from rasidctl.trajectory import Trajectory

LAWS = ("vsc", "vsc-paper", "lqr", "pd")


@dataclass
class Law:
    """A controller ready to run and the reference it tracks."""

    name: str
    controller: object
    reference: Reference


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

    if name == "pd":
        return Law(name, PDPassThrough(config.pd.kp, limit), plan_reference(trajectory, rate, config.plant, "paper"))
    if name == "lqr":
        design = design_vsc(config) if design is None else design
        K = lqr_gain(design.discrete.Ad, design.discrete.Bd, np.diag(ctl.lqr_q), ctl.lqr_r)
        reference = plan_reference(trajectory, rate, config.plant, ctl.reference)
        return Law(name, LQRController(K, limit, converter()), reference)
    design = design_vsc(config) if design is None else design
    if name == "vsc-paper":
        controller = VSCController(design, limit, converter(), reaching_rate=1.0)
        return Law(name, controller, plan_reference(trajectory, rate, config.plant, "paper"))
    controller = VSCController(design, limit, converter(), reaching_rate=ctl.reaching_rate)
    return Law(name, controller, plan_reference(trajectory, rate, config.plant, ctl.reference))
