"""Number formatting and markdown tables of the report (pure functions)."""

from __future__ import annotations

import re
from rasidctl.method import paper
from rasidctl.studies.bakeoff import AT_LIMIT_N

#: What a cell shows for a number that does not exist (a diverged or failed run).
MISSING = "—"

_EXPONENT = re.compile(r"e([+-])0*(\d)")


def g(value, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits, short exponents (``3.2e-7``)."""
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    text = f"{float(value):.{digits}g}"
    return _EXPONENT.sub(lambda m: f"e{'-' if m.group(1) == '-' else ''}{m.group(2)}", text)


def fixed(value, decimals: int) -> str:
    """``value`` with a fixed number of decimals."""
    return MISSING if value is None else f"{float(value):.{decimals}f}"


def signed_pct(fraction, decimals: int = 3) -> str:
    """A relative error as a signed percentage: ``+0.021 %``."""
    return MISSING if fraction is None else f"{100.0 * float(fraction):+.{decimals}f} %"


def pct_range(bounds) -> str:
    """``(29, 180)`` → ``29 %–180 %``; ``None`` → "nominal fails"."""
    if bounds is None:
        return "nominal fails"
    return f"{g(bounds[0], 4)} %–{g(bounds[1], 4)} %"


def span(values, digits: int = 3, unit: str = "") -> str:
    """``min–max`` of the numbers in ``values`` (one number if they agree)."""
    numbers = [v for v in values if v is not None]
    if not numbers:
        return MISSING
    lo, hi = g(min(numbers), digits), g(max(numbers), digits)
    text = lo if lo == hi else f"{lo}–{hi}"
    return f"{text} {unit}".rstrip()


def roots(pairs, digits: int = 5) -> str:
    """Roots given as ``[re, im]`` pairs: ``0, 0, −6.947 ± 212.61j`` (conjugates once)."""
    values = [complex(re_, im) for re_, im in pairs]
    parts, used = [], set()
    for i, v in enumerate(values):
        if i in used:
            continue
        if abs(v.imag) > 1e-9 * max(1.0, abs(v)):
            partner = next((j for j in range(i + 1, len(values))
                            if j not in used and abs(values[j] - v.conjugate()) < 1e-6 * abs(v)), None)
            if partner is not None:
                used.add(partner)
            parts.append(f"{g(v.real, digits)} ± {g(abs(v.imag), digits)}j")
        else:
            parts.append(g(v.real, digits))
    return ", ".join(parts).replace("-", "−")


def vector(values, digits: int = 4) -> str:
    """``[83.54, 151.6, …]``."""
    return "[" + ", ".join(g(v, digits) for v in values) + "]"


def table(header: list[str], rows: list[list[str]], align: list[str] | None = None) -> str:
    """A markdown table; ``align`` per column: ``"l"`` or ``"r"``."""
    align = align or ["l"] * len(header)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(rule) + "|"]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"row has {len(row)} cells, header {len(header)}: {row}")
        lines.append("| " + " | ".join(str(cell) for cell in row) + " |")
    return "\n".join(lines)


def cmd(text: str) -> str:
    """A command as inline code."""
    return f"`{text}`"


# ------------------------------------------------ shared by the sections' renderers

def figure(data: dict, key: str, caption: str) -> str:
    """An embedded figure (its file is under ``figures/``)."""
    name = data["figures"].get(key)
    return f"![{caption}](figures/{name})" if name else f"({caption}: not drawn)"


def broke(m: dict) -> bool:
    """The run lost the trajectory: diverged, or ≥ 1 mm with the force at its limit."""
    error = m.get("max_tip_error_mm")
    return bool(m.get("diverged")) or error is None or (error >= 1.0 and m.get("saturated_ticks", 0) > 0)


def err(m: dict) -> str:
    """Max tip error with what happened, e.g. ``15.6 mm: the loop goes unstable and saturates``."""
    text = f"{g(m.get('max_tip_error_mm'))} mm"
    if m.get("diverged"):
        return text + ": diverged"
    if broke(m):
        return text + ": the loop goes unstable and saturates"
    if m.get("saturated_ticks"):
        return text + f" (at the force limit for {m['saturated_ticks']} ticks)"
    return text


def ok(run: dict) -> bool:
    """A daemon run that completed (exit 0) and was scored; offline runs have no exit code."""
    return run.get("exit_code") in (0, None) and run.get("tip_mse_mm2") is not None


def at_limit(run: dict) -> bool:
    """The run's peak force reached the force limit."""
    return run["peak_force_N"] >= paper.FORCE_LIMIT_N - AT_LIMIT_N


def run_cell(run: dict, force: bool = False) -> str:
    if "exit_code" not in run and run.get("tip_mse_mm2") is None:
        return "diverged"
    if not ok(run):
        reason = run.get("exit_reason") or "no result"
        return f"failed (exit {run.get('exit_code')}: {reason})"
    text = f"{g(run['tip_mse_mm2'])} / {g(run['max_tip_error_mm'])}"
    if not force:
        return text
    return text + f" / {g(run['peak_force_N'])}" + (" (at the limit)" if at_limit(run) else "")


def ratios(law: dict, pd: dict) -> list:
    """Tip MSE of ``law`` ÷ PD's, per tip mass (None where either failed)."""
    return [r["tip_mse_mm2"] / p["tip_mse_mm2"] if ok(r) and ok(p) else None for r, p in zip(law["runs"], pd["runs"])]


def ratio_text(values) -> str:
    return " / ".join(g(v, 2) for v in values)


def by_name(section: dict) -> dict:
    return {law["controller"]: law for law in section["laws"]}


def mass_header(masses: list[float], increases) -> list[str]:
    return ["nominal"] + [f"+{g(p)} % tip (m2 = {g(m, 4)} kg)" for m, p in zip(masses[1:], increases)]
