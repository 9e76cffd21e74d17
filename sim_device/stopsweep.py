"""Measured sweep of the drive's safe stop (no I/O; the pure :class:`Drive`).

``python -m sim_device.stopsweep [--quick]`` prints the tables of
docs/emulator.md §2 "Safe stop": for jerk-limited moves with several speed
and acceleration limits, a stop is started at many instants of the move
(accelerating, cruising, braking) and measured on the true plant:

* distance: the largest excursion of the base past its position at the
  trigger, in the direction of motion [mm]; next to it the analytic bound
  :func:`bound` for the drive's own estimate at the stop start;
* peak |force| and ticks at the force limit during the stop;
* time to power-off; the largest beam deflection ``|x2 - x1|`` in the stop;
* the drift after power-off: the base's largest excursion in the
  ``drift_s`` after it and the centre-of-mass speed at power-off
  (frictionless: it drifts at that speed forever).

Triggers: ``disable`` (DISABLE received) and ``host death`` (the host stops
sending: the drive holds the last target for ``watchdog_ticks``, then
WATCHDOG starts the stop; scheduled setpoints ``lead`` ticks ahead are
followed first, as a host's bridge would be).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from firmware_protocol import Disable, DriveState, Enable, Estop, Hello, Setpoint

from .config import SimConfig, load_config, with_changes
from .drive import Drive
from .stop import stop_reach, stop_time
from .truth import TruthRow

__all__ = ["Move", "MOVES", "move_profile", "run_case", "bound", "host_death_bound", "plan_death_bound", "sweep", "main"]

SESSION = 0x57095


@dataclass(frozen=True)
class Move:
    """A jerk-limited move from rest: limits [m/s, m/s^2, m/s^3] and cruise [s]."""

    vmax: float
    amax: float
    jmax: float
    cruise: float = 0.05

    def segments(self) -> list[tuple[float, float]]:
        """``(jerk, duration)``: accelerate, cruise, brake to rest."""
        tj = self.amax / self.jmax
        ta = self.vmax / self.amax - tj
        if ta < 0:   # vmax reached before amax: triangular acceleration
            tj = math.sqrt(self.vmax / self.jmax)
            ta = 0.0
        j = self.jmax
        acc = [(j, tj), (0.0, ta), (-j, tj)]
        return acc + [(0.0, self.cruise)] + [(-jj, t) for jj, t in acc]


def move_profile(move: Move, rate: int) -> list[tuple[float, float, float]]:
    """``(x, v, a)`` at every tick of the move, then 0.2 s at rest [m, m/s, m/s^2]."""
    out = []
    x = v = a = 0.0
    T = 1.0 / rate
    segs = move.segments()
    t_seg = 0.0
    idx = 0
    total = sum(t for _, t in segs)
    n = int(total * rate) + int(0.2 * rate)
    for k in range(n):
        out.append((x, v, a))
        left = T
        while left > 1e-15:
            if idx >= len(segs):
                v = a = 0.0
                break
            j, dur = segs[idx]
            step = min(left, dur - t_seg)
            x += v * step + a * step * step / 2 + j * step ** 3 / 6
            v += a * step + j * step * step / 2
            a += j * step
            t_seg += step
            left -= step
            if t_seg >= dur - 1e-15:
                idx += 1
                t_seg = 0.0
    return out


def bound(cfg: SimConfig, v: float, a: float, emergency: bool = False) -> float:
    """Analytic bound of the stop distance from the drive's estimate ``(v, a)`` [m].

    ``stop_reach(v, a)`` (the profile in continuous time)
    + ``(|v| + a^2 / 2J) T`` (the discrete profile switches up to a tick
    off: a tick of travel at its top speed)
    + ``2 force_limit / kp``: the PD target keeps the start offset (at most
    ``force_limit / kp``), and the PD lags a deceleration ``A`` by
    ``m A / kp`` (< ``force_limit / kp`` whenever the stop is within the force
    limit), which it overshoots by at most as much at the landing.
    """
    d = cfg.drive
    A, J = (d.estop_decel, d.estop_jerk) if emergency else (d.stop_decel, d.stop_jerk)
    return (stop_reach(v, a, A, J) + (abs(v) + a * a / (2 * J)) / d.tick_rate
            + 2.0 * d.force_limit / d.kp)


def host_death_bound(cfg: SimConfig, v: float, a: float, lead: int) -> float:
    """Bound of the distance after the host's last frame, watchdog path [m].

    The drive follows the setpoints scheduled up to ``lead`` ticks ahead,
    holds the last one for ``watchdog_ticks`` (the PD brakes toward it), then
    stops from where it is; the speed never exceeds ``|v|`` (plus ``a`` over
    the lead), so ``(lead + watchdog_ticks + 1) (|v| + |a| lead T) T`` covers
    the first two, :func:`bound` the stop.
    """
    d = cfg.drive
    T = 1.0 / d.tick_rate
    vmax = abs(v) + abs(a) * lead * T
    return (lead + d.watchdog_ticks + 1) * vmax * T + bound(cfg, vmax, abs(a))


def plan_death_bound(cfg: SimConfig, plan_reach: float, v: float, a: float) -> float:
    """Bound of the distance after the host's last frame, plan path (protocol 1.1) [m].

    The drive follows the plan until it runs dry or the host has been silent
    for ``drive.host_silence``; the base stays within ``plan_reach`` (the
    plan's targets' farthest distance from the base at the last frame) plus
    the PD's offset from its target (at most ``force_limit / kp``), then the
    stop from its estimate ``(v, a)`` there is :func:`bound`.
    """
    d = cfg.drive
    return plan_reach + d.force_limit / d.kp + bound(cfg, v, a)


def _com_speed(cfg: SimConfig, row: TruthRow) -> float:
    """Centre-of-mass speed from a truth row [m/s] (``v1``, ``v2``)."""
    p = cfg.plant.params
    M = p.m1 + p.m2
    v1, v2 = row.v1, row.v2
    return v1 + p.m2 * p.r / (M * p.L) * (v2 - v1)


def run_case(cfg: SimConfig, move: Move, trigger_tick: int, kind: str = "disable",
             lead: int = 15, drift_s: float = 0.5) -> dict:
    """Run one move, trigger a stop at ``trigger_tick``, measure it on the truth rows."""
    d = Drive(cfg)
    d.receive(Hello(version_major=1, version_minor=0, session=SESSION))
    d.receive(Enable(session=SESSION))
    out: list = []
    d.tick(out)
    out.clear()
    k0 = d.tick_no
    ref = move_profile(move, cfg.drive.tick_rate)
    res = cfg.drive.encoder_resolution

    def schedule(i: int) -> None:
        """The target of the interval starting at run index ``i`` (= ref at its end)."""
        x = ref[min(i + 1, len(ref) - 1)][0]
        d.receive(Setpoint(for_tick=(d.tick_no - 1) & 0xFFFFFFFF,
                           position_counts=round(x / res), force_ff_mn=0,
                           apply_tick=(k0 + i) & 0xFFFFFFFF))

    for m in range(lead):
        schedule(m)
    rows = []
    off = None
    n_max = trigger_tick + int(5 * cfg.drive.tick_rate)
    while len(rows) < n_max:
        i = len(rows)
        if i < trigger_tick:
            schedule(i + lead)
        elif i == trigger_tick and kind == "disable":
            d.receive(Disable())
        elif i == trigger_tick and kind == "estop":
            d.receive(Estop())
        d.tick(out)
        out.clear()
        rows.append(d.row)
        if off is None and i > trigger_tick and d.state in (int(DriveState.DISABLED),
                                                            int(DriveState.FAULT)):
            off = i
        if off is not None and i - off >= drift_s * cfg.drive.tick_rate:
            break
    trig_row = rows[trigger_tick]
    rec = dict(d.stop.record)
    x0, v0 = trig_row.x1, trig_row.v1
    s = 1.0 if v0 >= 0 else -1.0
    seg = rows[trigger_tick:off + 1] if off is not None else rows[trigger_tick:]
    lim = cfg.drive.force_limit
    result = {
        "kind": kind, "trigger": trigger_tick, "v_true": v0, "a_ref": ref[min(trigger_tick, len(ref) - 1)][2],
        "v_est": rec.get("v0"), "a_est": rec.get("a0"), "stop_tick_offset": rec.get("tick", k0) - (k0 + trigger_tick),
        "distance": max(s * (r.x1 - x0) for r in seg),
        "rest_offset": s * (seg[-1].x1 - x0),
        "peak_force": max(abs(r.force) for r in seg),
        "ticks_at_limit": sum(1 for r in seg if abs(r.force) >= lim - 1e-9),
        "ticks_to_off": (off - trigger_tick) if off is not None else None,
        "max_deflection": max(abs(r.x2 - r.x1) for r in seg),
        "at_rest": rec.get("at_rest"), "hold_ticks": rec.get("hold_ticks"),
        "profile_ticks": rec.get("profile_ticks"),
    }
    if off is not None:
        after = rows[off:]
        result["drift"] = max(abs(r.x1 - rows[off].x1) for r in after)
        result["com_speed_off"] = _com_speed(cfg, rows[off])
    result["x_trigger"] = x0
    result["decel"] = rec.get("decel")
    result["fits_travel"] = rec.get("fits_travel")
    if kind == "host death":
        result["bound"] = host_death_bound(cfg, v0, result["a_ref"], lead)
    elif rec.get("v0") is not None:
        # the ESTOP limits: for ESTOP, and for a stop the travel needed them for
        result["bound"] = bound(cfg, rec["v0"], rec["a0"],
                                emergency=rec.get("decel") == cfg.drive.estop_decel)
    return result


MOVES = (Move(0.41, 5.0, 100.0), Move(0.5, 5.0, 100.0), Move(1.0, 5.0, 200.0),
         Move(1.0, 9.0, 1000.0), Move(0.2, 2.0, 50.0))
"""The 55 mm preset's limits (0.41 m/s is what it reaches), the configured
trajectory limits, the daemon's speed limit with the stop's and with
nearly the force limit's acceleration, a slow move."""

KINDS = ("disable", "estop", "host death")


def sweep(cfg: SimConfig, kind: str, move: Move, step: int) -> list[dict]:
    """Stops triggered every ``step`` ticks over the move."""
    c = with_changes(cfg, drive={"watchdog_ticks": 20}) if kind == "host death" else cfg
    n_move = len(move_profile(move, cfg.drive.tick_rate)) - int(0.2 * cfg.drive.tick_rate)
    return [run_case(c, move, t, kind) for t in range(20, n_move, step)]


def _row(move: Move, results: list[dict]) -> str:
    worst = max(results, key=lambda r: r["distance"])
    return (f"| {move.vmax:g}, {move.amax:g}, {move.jmax:g} | {len(results)} "
            f"| {1e3 * worst['distance']:.2f} (v {worst['v_true']:.3f}, a {worst['a_ref']:+.2f}) "
            f"| {1e3 * max(r['distance'] - r['bound'] for r in results):+.2f} "
            f"| {max(r['peak_force'] for r in results):.1f} "
            f"| {max(r['ticks_at_limit'] for r in results)} "
            f"| {max(r['ticks_to_off'] or 10**9 for r in results)} "
            f"| {1e6 * max(r['max_deflection'] for r in results):.0f} "
            f"| {1e3 * max(r.get('drift', math.inf) for r in results):.3f} "
            f"| {1e3 * max(abs(r.get('com_speed_off', math.inf)) for r in results):.3f} "
            f"| {sum(1 for r in results if not r['at_rest'])} |")


def analytic_table(cfg: SimConfig) -> list[str]:
    """Worst case over an envelope |v| <= v, |a| <= a: at (v, +a) [mm, ms]."""
    d = cfg.drive
    lines = ["| envelope | stop reach [mm] | bound [mm] | profile time [ms] "
             "| ESTOP bound [mm] | host death, watchdog 20, lead 15 [mm] |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, v, a in (("55 mm preset: 0.412 m/s, 5 m/s^2", 0.412, 5.0),
                       ("trajectory limits: 0.5 m/s, 5 m/s^2", 0.5, 5.0),
                       ("speed limit 1 m/s, 5 m/s^2", 1.0, 5.0),
                       ("speed limit 1 m/s, force limit 9.5 m/s^2", 1.0, 9.5)):
        reach = stop_reach(v, a, d.stop_decel, d.stop_jerk)
        c20 = with_changes(cfg, drive={"watchdog_ticks": 20})
        lines.append(f"| {name} | {1e3 * reach:.2f} | {1e3 * bound(cfg, v, a):.2f} "
                     f"| {1e3 * stop_time(v, a, d.stop_decel, d.stop_jerk):.0f} "
                     f"| {1e3 * bound(cfg, v, a, emergency=True):.2f} "
                     f"| {1e3 * host_death_bound(c20, v, a, 15):.2f} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_device.stopsweep",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="two moves, a trigger every 10 ticks")
    ap.add_argument("--jerk", type=float, help="drive.stop_jerk to sweep with (default: configured)")
    args = ap.parse_args(argv)
    cfg = load_config()
    if args.jerk is not None:
        cfg = with_changes(cfg, drive={"stop_jerk": args.jerk})
    d = cfg.drive
    print(f"stop_decel {d.stop_decel:g} m/s^2, stop_jerk {d.stop_jerk:g} m/s^3, "
          f"estop {d.estop_decel:g} m/s^2 / {d.estop_jerk:g} m/s^3, force limit {d.force_limit:g} N")
    print("\n## Analytic worst case (at +v, +a: still accelerating in the direction of motion)")
    print("\n".join(analytic_table(cfg)))
    moves = MOVES[:2] if args.quick else MOVES
    step = 10 if args.quick else 3
    for kind in KINDS:
        print(f"\n## Measured: {kind}" + (" (watchdog_ticks 20, setpoints scheduled 15 ticks "
                                           "ahead, then none)" if kind == "host death" else ""))
        print("| move (vmax, amax, jmax) | stops | max distance [mm] (at v, a) "
              "| max (distance - bound) [mm] | peak force [N] | ticks at limit "
              "| max ticks to power-off | max deflection [um] | max drift in 0.5 s [mm] "
              "| max CoM speed at power-off [mm/s] | not at rest at power-off |")
        print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for mv in moves:
            print(_row(mv, sweep(cfg, kind, mv, step)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
