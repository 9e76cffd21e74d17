"""``rasidctl reproduce``: the paper's tables and figures, and ours, in one report.

Modules, one job each:

* :mod:`.runner` — :func:`reproduce`: runs the steps, writes the report,
  ``results.json`` and the figures;
* one module per report section, each with its run (JSON-ready data) and
  its render (Markdown, a pure function of that data):
  :mod:`.model_section` (Table 1, model facts, S/α/β), :mod:`.offline_section`
  (levels 1–3, effort sweeps, Figure 6), :mod:`.robustness_section` (Table 3),
  :mod:`.laws_section` (the laws offline), :mod:`.delay_section` (error
  against loop delay), :mod:`.hil_section` (the daemon against the emulator:
  lockstep, realtime, the reaching-rate margin), :mod:`.bakeoff_section`
  (every law in the loop against its competitors);
* :mod:`.render` — the report assembled from the sections, and the README's
  headline; :mod:`.fmt` — number formats and the cells the sections share;
  :mod:`.figures` — the PNGs;
* :mod:`.settings` (full vs ``--quick``), :mod:`.progress`,
  :mod:`.context`; the paper's values are :mod:`rasidctl.method.paper`.
"""

from rasidctl.reproduce.runner import OutputError, reproduce

__all__ = ["OutputError", "reproduce"]
