"""The paper's method: the pendulum model (Eq. 1–5), the design (discretisation,
regular form, LQR surface, Eq. 12 gains), the trajectory, the references, the
control laws with Eq. 13 and their competitors, the drive's PD lift and the
time-optimal stop. Pure computation: no I/O, no configuration files, no
wire (the estimator, also the paper's, is :mod:`rasidctl.estimator`)."""
