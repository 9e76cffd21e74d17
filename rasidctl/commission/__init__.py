"""Commissioning: from a new machine to its best controller in one command.

:mod:`~rasidctl.commission.candidates` builds each law's configuration on
the identified plant, :mod:`~rasidctl.commission.verify` runs each in the
loop on the drive (a short move, then the full one), and
:mod:`~rasidctl.commission.report` chooses, prints and writes the result
(``rasidctl commission``; docs/commissioning.md).
"""
