"""The tick: everything between a sample and a setpoint (:mod:`.pipeline`), the drive's
scheduled targets it predicts with (:mod:`.schedule`), and the record one tick leaves (:mod:`.row`).

The one pipeline the offline simulation, the daemon and ``rasidctl replay`` run
(``shared/DESIGN.md`` §2); it does no I/O.
"""
