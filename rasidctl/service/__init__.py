"""``rasidctl serve``: the long-running motion service and its local API.

* :mod:`~rasidctl.service.service` — the service: the drive, the queue, the
  history, the fault latch, one job at a time through the daemon's run;
* :mod:`~rasidctl.service.drive` — the drive connection kept between jobs;
* :mod:`~rasidctl.service.jobs` — a job request checked as ``run`` checks its flags;
* :mod:`~rasidctl.service.server` — the Unix socket, JSON-RPC 2.0 per line;
* :mod:`~rasidctl.service.rpc` — the wire format and its bounds;
* :mod:`~rasidctl.service.telemetry` — decimated live rows and events, drop and count;
* :mod:`~rasidctl.service.latch` — the fault latch, kept across restarts;
* :mod:`~rasidctl.service.notify` — a job's notifications inside the service;
* :mod:`~rasidctl.service.client` — the blocking client of the CLI.

The API is ``docs/api.md``.
"""
