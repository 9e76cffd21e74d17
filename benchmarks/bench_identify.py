#!/usr/bin/env python3
"""The identification's cost: one simulation of an experiment, modal against the plain loop, and a whole fit.

On a synthetic 17 001-tick experiment (the default excitation: 8 periods of
2 s and the ramps, Table 1 with m2 +10 %, k −20 %):

* ``simulate`` -- one run of the tick model over the experiment
  (:meth:`rasidctl.identify.tick_model.TickModel.simulate`, each mode a
  ``scipy.signal.lfilter``) against the same recursion as a Python loop
  (``run_linear(..., modal=False)``): the median of ``--repeats`` runs each,
  alternately, and the ratio loop / modal;
* ``fit`` -- one whole :func:`rasidctl.identify.fit.fit` from Table 1 (the
  start's grid, the fit, the refit): wall time and model evaluations.

    python benchmarks/bench_identify.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent.parent), str(Path(__file__).resolve().parent.parent / "tests" / "rasidctl" / "identify")]

import numpy as np  # noqa: E402

from identify_synthetic import TABLE1, scaled, synthetic_experiment  # noqa: E402
from rasidctl.identify.fit import fit  # noqa: E402
from rasidctl.identify.tick_model import TickModel, run_linear  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    true = scaled(m2=1.1, k=0.8)
    exp = synthetic_experiment(true, periods=8)
    model = TickModel(true, exp.drive)
    inputs = np.column_stack((np.concatenate(([0.0], exp.target[:-1])), exp.target, np.zeros(len(exp))))
    drive = inputs @ model.M[:, 5:].T
    Mz = model.M[:, :5]
    times = {"modal": [], "loop": []}
    for _ in range(args.repeats):
        for name, modal in (("modal", True), ("loop", False)):
            t0 = time.perf_counter()
            run_linear(Mz, drive, np.zeros(5), modal=modal)
            times[name].append(time.perf_counter() - t0)
    modal, loop = statistics.median(times["modal"]), statistics.median(times["loop"])
    t0 = time.perf_counter()
    result = fit(exp, TABLE1)
    fit_time = time.perf_counter() - t0
    print(f"experiment: {len(exp)} ticks")
    print(f"{'':<22}{'median [ms]':>12}")
    print(f"{'simulate, modal':<22}{1e3 * modal:>12.2f}")
    print(f"{'simulate, loop':<22}{1e3 * loop:>12.2f}")
    print(f"ratio loop / modal: {loop / modal:.1f}")
    print(f"fit from Table 1: {fit_time:.2f} s, {result.evaluations} model evaluations "
          f"({1e3 * fit_time / result.evaluations:.1f} ms each)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
