"""rasidctl — sliding-mode tip control of a flexible beam on a RASID drive.

The package follows the paper in ``shared/paper`` ("Sliding mode control of a
non-collocated flexible system"): a pendulum model of the beam (Eq. 1–5), a
sliding surface designed by LQR in regular form (Eq. 6–7), switched gains
(Eq. 12), the force converted into PD position setpoints (Eq. 13) and a
multirate Kalman filter.  SI units are used everywhere inside the package;
device units appear only at the wire (``firmware_protocol``).
"""

import os

# Every matrix in rasidctl is tiny (4x4 to 10x7): BLAS worker threads only add
# contention, and with one process per core (sweeps) they oversubscribe the
# machine — benchmarks/bench_sim.py measured the 1 % robustness sweep at
# 19.5 s with OpenBLAS threads and 4.7 s without.  This takes effect when
# rasidctl is imported before numpy (the CLI, the daemon, worker processes);
# a value the user set wins.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from rasidctl.errors import ConfigError, DesignError, ExitCode, InputError, RasidctlError  # noqa: E402

__version__ = "0.1.0"

__all__ = ["ConfigError", "DesignError", "ExitCode", "InputError", "RasidctlError", "__version__"]
