"""The 1 kHz controller daemon: link, handshake, device-clocked loop, safety.

* :mod:`.units` — device units ↔ SI, in one place;
* :mod:`.link` — the serial link: pyserial, an asyncio reader, framing,
  statistics and the post-mortem ring of recent frames;
* :mod:`.session` — handshake, constants check, enable/disable;
* :mod:`.loop` — one SENSOR frame is one tick: estimator → law → Eq. 13 →
  SETPOINT; phases; safety monitors;
* :mod:`.telemetry` — the per-tick recording through a writer thread;
* :mod:`.emulator` — the embedded ``rasid-sim`` on a pty and its scoring;
* :mod:`.daemon` — ``rasidctl run`` from start to exit code.
"""
