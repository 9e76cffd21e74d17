"""rasidctl — sliding-mode tip control of a flexible beam on a RASID drive.

The package follows the paper in ``shared/paper`` ("Sliding mode control of a
non-collocated flexible system"): a pendulum model of the beam (Eq. 1–5), a
sliding surface designed by LQR in regular form (Eq. 6–7), switched gains
(Eq. 12), the force converted into PD position setpoints (Eq. 13) and a
multirate Kalman filter.  SI units are used everywhere inside the package;
device units appear only at the wire (``firmware_protocol``).
"""

from rasidctl.errors import ConfigError, DesignError, RasidctlError

__version__ = "0.1.0"

__all__ = ["ConfigError", "DesignError", "RasidctlError", "__version__"]
