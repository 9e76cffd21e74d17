"""How far a fresh report's numbers may drift from a committed one and still be "the same result".

The report's numbers are computed with floating point through numpy, scipy
and the CPU's vector units; another CPU or another release of those
libraries rounds a few operations differently (BLAS kernels chosen by the
CPU's instruction set, a reordered sum), and a closed loop carries that
difference along. How far it grows depends on the run:

* **smooth runs** (a design, a simulation whose law never reached the force
  limit): the difference stays near the rounding it started from. Measured
  between the committed report and a fresh run on another CPU (numpy 2.4.6,
  scipy 1.17.1): at most 1.5e-6 relative (the level-3 estimation errors,
  which integrate seeded sensor noise), 1e-11 or less everywhere else. The
  band is :data:`SMOOTH_RTOL`; whole numbers (counts) must be equal.
* **runs at the force limit** (``saturated_ticks`` or ``force_limit_ticks``
  above 0 in either report): the clamp and the switched gains of Eq. 12 are
  discontinuities, so a last-bit difference can clamp one tick more or less
  and the run takes another path. Measured on the level-3 run with a 2 ms
  sensor delay: 8 against 6 ticks at the limit, 976 against 966 gain
  switches, the base oscillation 7.5 % apart, the tip MSE 2.2e-4 apart. The
  band is :data:`LIMITED_RTOL` for numbers and :data:`LIMITED_COUNT_BAND`
  for counts.

Everything else must match exactly: the keys, the lengths of lists, texts,
booleans and missing values. :func:`differences` applies the rule to two
reports' data (``results.json``).
"""

from __future__ import annotations

#: Relative band for a number of a smooth run.
SMOOTH_RTOL = 1e-4
#: Relative band for a number of a run that reached the force limit.
LIMITED_RTOL = 0.15
#: A count of such a run may differ by this fraction of the larger value, or by
#: :data:`LIMITED_COUNT_SLACK`, whichever is more.
LIMITED_COUNT_BAND = 0.25
LIMITED_COUNT_SLACK = 3
#: Keys whose positive value marks a run as having reached the force limit.
LIMIT_KEYS = ("saturated_ticks", "force_limit_ticks")


def _limited(committed: dict, fresh: dict) -> bool:
    return any(isinstance(d.get(key), int) and d[key] > 0 for d in (committed, fresh) for key in LIMIT_KEYS)


def _number(a, b, limited: bool) -> bool:
    if type(a) is int and type(b) is int:
        if not limited:
            return a == b
        return abs(a - b) <= max(LIMITED_COUNT_SLACK, LIMITED_COUNT_BAND * max(abs(a), abs(b)))
    rtol = LIMITED_RTOL if limited else SMOOTH_RTOL
    return abs(a - b) <= rtol * max(abs(a), abs(b))


def differences(committed, fresh, where: str = "", limited: bool = False) -> list[str]:
    """Where ``fresh`` differs from ``committed`` beyond the bands of this module.

    Parameters
    ----------
    committed, fresh
        JSON values (dicts, lists, numbers, texts) of two reports, e.g. the
        same section of a committed and of a fresh ``results.json``.
    where : str
        The path of these values in the report, for the messages.
    limited : bool
        Whether an enclosing run reached the force limit.

    Returns
    -------
    list of str
        One line per difference (empty: the same result).
    """
    if isinstance(committed, dict) and isinstance(fresh, dict):
        limited = limited or _limited(committed, fresh)
        if set(committed) != set(fresh):
            return [f"{where}: keys {sorted(set(committed) ^ set(fresh))} in only one of them"]
        out: list = []
        for key in committed:
            out += differences(committed[key], fresh[key], f"{where}/{key}", limited)
        return out
    if isinstance(committed, list) and isinstance(fresh, list):
        if len(committed) != len(fresh):
            return [f"{where}: {len(committed)} items committed, {len(fresh)} fresh"]
        out = []
        for i, (a, b) in enumerate(zip(committed, fresh)):
            out += differences(a, b, f"{where}[{i}]", limited)
        return out
    numbers = (int, float)
    if (isinstance(committed, numbers) and isinstance(fresh, numbers)
            and not isinstance(committed, bool) and not isinstance(fresh, bool)):
        if _number(committed, fresh, limited):
            return []
        band = "at the force limit" if limited else "smooth"
        return [f"{where}: {committed!r} committed, {fresh!r} fresh ({band} run)"]
    same = committed == fresh and type(committed) is type(fresh)  # (True == 1, but a flag is not a count)
    return [] if same else [f"{where}: {committed!r} committed, {fresh!r} fresh"]
