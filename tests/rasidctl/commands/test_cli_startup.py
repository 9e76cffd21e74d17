"""What a ``rasidctl run`` imports before it opens its device: not the scipy
packages that were half of its start (``benchmarks/bench_startup.py``)."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("scipy.signal", "scipy.optimize", "scipy.stats")


def _run_to_a_missing_device(*flags: str) -> tuple[int, int, set]:
    """``rasidctl run --device /nonexistent`` in a fresh interpreter: its exit code,
    how often the law's design discretised the model, and the heavy packages loaded."""
    code = ("import sys\nimport rasidctl.method.design as design\ncalls = []\n"
            "real = design.discretise\n"
            "design.discretise = lambda *a, **k: calls.append(1) or real(*a, **k)\n"
            "from rasidctl.cli import main\n"
            f"rc = main(['run', '--device', '/nonexistent', '--json', *{list(flags)!r}])\n"
            f"print('RESULT', rc, len(calls), *[m for m in {HEAVY!r} if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)
    assert "Traceback" not in done.stderr, done.stderr
    (line,) = [line.split()[1:] for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    return int(line[0]), int(line[1]), set(line[2:])


def test_a_run_designs_its_law_without_importing_scipy_signal_optimize_or_stats():
    code, designs, heavy = _run_to_a_missing_device()
    assert (code, designs) == (10, 1)          # exit 10 (no such device) after the law's design
    assert heavy == set()


def test_the_law_that_needs_one_of_them_still_imports_it():
    # the check above can see an import: the EI shaper solves its equations with fsolve
    code, designs, heavy = _run_to_a_missing_device("--controller", "shaper-ei")
    assert code == 10 and heavy == {"scipy.optimize"}
