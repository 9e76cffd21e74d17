"""``rasidctl reproduce``: the paper's tables and figures, and ours, in one report.

Modules, one job each:

* :mod:`.runner` — :func:`reproduce`: runs the steps, writes the report,
  ``results.json`` and the figures;
* sections (each returns JSON-ready data): :mod:`.model_section` (Table 1,
  model facts, S/α/β), :mod:`.offline_section` (levels 1–3, effort sweeps),
  :mod:`.robustness_section` (Table 3), :mod:`.laws_section` (the four laws
  offline), :mod:`.delay_section` (error against loop delay),
  :mod:`.hil_section` (the daemon against the emulator);
* :mod:`.figures` — the PNGs; :mod:`.render`, :mod:`.render_paper`,
  :mod:`.render_beyond`, :mod:`.fmt` — the markdown, a pure function of the
  data;
* :mod:`.settings` (full vs ``--quick``), :mod:`.progress`,
  :mod:`.context`; the paper's values are :mod:`rasidctl.paper`.
"""

from rasidctl.reproduce.runner import OutputError, reproduce

__all__ = ["OutputError", "reproduce"]
