"""``rasidctl identify``: measure the beam, so the controller fits the machine.

The layers, lowest first:

* :mod:`.tick_model` — the pendulum model (Eq. 1–5) under the drive's PD
  loop, one tick as an exact linear map (:func:`rasidctl.method.drive_pd.lifted_tick`),
  simulated fast over a whole experiment;
* :mod:`.identifiability` — which parameters the sensors determine, and the
  combinations they determine when the geometry ``L``, ``r`` is given;
* :mod:`.excitation` — the multisine the drive's PD follows, scaled and
  checked against the limits before anything moves;
* :mod:`.data` — an experiment read from a frame log (encoder, accelerometer,
  camera, force, and the PD target the drive applied at every tick);
* :mod:`.fit` — the output-error fit (``scipy.optimize.least_squares``), its
  standard errors and the held-out NRMSE;
* :mod:`.experiment` — runs the excitation on the drive through the daemon;
* :mod:`.report` — the ``plant:`` YAML fragment, the JSON and the text.

docs/identification.md gives the method, the identifiability argument and the
measured accuracy.
"""
