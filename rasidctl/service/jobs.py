"""Jobs of the service: a request checked up front, then queued, run and kept in the history.

A job request (``run`` / ``queue`` params, ``docs/api.md``) names a
trajectory (a preset, ``<N>mm`` or a CSV file the service can read), the
number of cycles, the control law and configuration overrides (a mapping
layered over the service's configuration, validated by the same schema).
:func:`prepare_job` applies every check ``rasidctl run`` applies before it
connects: the configuration, the trajectory's bounds, the design, and the
motion check of the whole move and its worst-case stops against the travel
relative to the start. The absolute check (from where the base is) runs when
the job starts, as in ``run``. A request that fails any check is refused
with a JSON-RPC error naming the cause; nothing is queued.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from rasidctl.config import Config, load_config
from rasidctl.config.schema import MAX_CYCLES
from rasidctl.errors import RasidctlError
from rasidctl.method.laws import LAWS, build_law
from rasidctl.method.trajectory import resolve
from rasidctl.motion_check import check_motion, model_reference
from rasidctl.runtime.emulator import with_embedded_link_timeout
from rasidctl.service.rpc import INVALID_PARAMS, RpcError, take

#: Longest trajectory text (a preset, ``<N>mm`` or a path) [characters].
MAX_TRAJECTORY_TEXT = 4096

JOB_PARAMS = {
    "trajectory": ((str,), "55mm"),
    "cycles": ((int,), None),
    "controller": ((str,), "vsc"),
    "config": ((dict,), None),
    "record": ((bool,), None),
}


@dataclass
class Job:
    """One job: its request, its state, and at the end its summary."""

    id: int
    request: dict
    config: Config
    law: Any
    trajectory_name: str
    motion: Any
    state: str = "queued"  # queued → running → done | failed | cancelled
    submitted: float = field(default_factory=time.time)
    started: float | None = None
    ended: float | None = None
    exit_code: int | None = None
    exit_reason: str | None = None
    summary: dict | None = None
    record: str | None = None

    def describe(self, with_summary: bool = False) -> dict:
        out = {"job": self.id, "state": self.state, "controller": self.law.name,
               "trajectory": self.trajectory_name, "cycles": self.request.get("cycles"),
               "submitted": self.submitted, "started": self.started, "ended": self.ended,
               "exit_code": self.exit_code, "exit_reason": self.exit_reason, "record": self.record}
        if with_summary:
            out["summary"] = self.summary
        return out


def prepare_job(job_id: int, params: dict, config_path: str | None, embedded: bool) -> Job:
    """Check a request as ``rasidctl run`` checks its flags; the :class:`Job` or a -32602 error."""
    request = take(params, JOB_PARAMS)
    trajectory = request["trajectory"]
    if not trajectory or len(trajectory) > MAX_TRAJECTORY_TEXT:
        raise RpcError(INVALID_PARAMS, f"invalid params: trajectory must be 1 to {MAX_TRAJECTORY_TEXT} characters")
    cycles = request["cycles"]
    if cycles is not None and not 1 <= cycles <= MAX_CYCLES:
        raise RpcError(INVALID_PARAMS, f"invalid params: cycles must be 1 to {MAX_CYCLES}")
    law_name = request["controller"]
    if law_name not in LAWS:
        raise RpcError(INVALID_PARAMS, f"invalid params: controller must be one of {', '.join(LAWS)}")
    overrides = [("request (config)", request["config"])] if request["config"] else []
    try:
        config = load_config(config_path, overrides, law=law_name)
        if embedded:
            config = with_embedded_link_timeout(config)
        plan = resolve(trajectory, config, cycles=cycles)
        law = build_law(config, law_name, plan)
        motion = model_reference(config, law.commanded, law.reference)
        check_motion(config, motion)
    except RasidctlError as exc:
        raise RpcError(INVALID_PARAMS, f"invalid params: {exc}", {"exit_code": int(exc.code)}) from None
    return Job(job_id, request, config, law, plan.name, motion)
