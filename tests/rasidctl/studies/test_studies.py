"""Robustness and effort studies, and the executors they run on."""

from __future__ import annotations

import numpy as np
import pytest

from rasidctl.studies.effort import effort_sweep
from rasidctl.studies.executors import ExecutorError, SerialExecutor, open_executor, run_all
from rasidctl.studies.robustness import contiguous_range, factor_grid, robustness_sweep
from rasidctl.method.trajectory import resolve


def _square(x):
    return x * x


def test_factor_grid_spans_10_to_200_percent_and_contains_nominal():
    grid = factor_grid(30.0)
    np.testing.assert_allclose(grid, [0.1, 0.4, 0.7, 1.0, 1.3, 1.6, 1.9, 2.0])
    assert len(factor_grid(1.0)) == 191


def test_contiguous_range_is_the_run_of_passes_around_nominal():
    factors = np.array([0.1, 0.5, 0.9, 1.0, 1.1, 1.5, 2.0])
    errors = np.array([0.5, 2.0, 0.5, 0.4, 0.6, 3.0, 0.1])
    assert contiguous_range(factors, errors, 1.0) == (90.0, 110.0)
    assert contiguous_range(factors, np.full(7, 5.0), 1.0) is None


def test_run_all_keeps_task_order_on_processes():
    with open_executor("process", jobs=2) as pool:
        assert run_all(pool, _square, [(i,) for i in range(20)], progress=False) == [i * i for i in range(20)]


def test_serial_executor_delivers_exceptions_through_the_future():
    future = SerialExecutor().submit(int, "not a number")
    with pytest.raises(ValueError):
        future.result()


def test_unknown_executor_is_refused():
    with pytest.raises(ExecutorError, match="unknown executor"):
        with open_executor("cluster://x"):
            pass


def test_robustness_sweep_is_the_same_serially_and_on_processes(default_config):
    trajectory = resolve("55mm", default_config, cycles=1)
    serial = robustness_sweep(default_config, trajectory, step_pct=45.0, executor="serial", progress=False)
    parallel = robustness_sweep(default_config, trajectory, step_pct=45.0, executor="process", jobs=2, progress=False)
    for name in serial.errors_mm:
        np.testing.assert_array_equal(serial.errors_mm[name], parallel.errors_mm[name])
    assert serial.ranges == parallel.ranges
    assert all(lo <= 100.0 <= hi for lo, hi in serial.ranges.values())


def test_robustness_finds_the_tip_mass_upper_bound_near_the_papers(default_config):
    """Paper Table 3: m2 up to 105 %; the bound comes from a loss of stability."""
    trajectory = resolve("55mm", default_config)
    result = robustness_sweep(default_config, trajectory, step_pct=5.0, executor="process", jobs=2, progress=False)
    lo, hi = result.ranges["m2"]
    assert 100.0 <= hi <= 130.0
    assert result.errors_mm["m2"][result.factors > hi / 100 + 0.06].min() > 1.0


def test_robustness_sweep_on_a_dask_local_cluster(default_config):
    import distributed  # part of the test extra: a missing install fails, never skips
    trajectory = resolve("55mm", default_config, cycles=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        spec = cluster.scheduler_address.replace("tcp://", "dask://")
        remote = robustness_sweep(default_config, trajectory, step_pct=60.0, executor=spec, progress=False)
    local = robustness_sweep(default_config, trajectory, step_pct=60.0, executor="serial", progress=False)
    assert remote.ranges == local.ranges


def test_unreachable_dask_scheduler_is_a_clear_error():
    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler"):
        with open_executor("dask://127.0.0.1:9", connect_timeout=1.0):
            pass


def test_effort_sweep_best_is_the_smallest_error_within_the_force_limit(default_config):
    trajectory = resolve("55mm", default_config, cycles=1)
    config = default_config
    result = effort_sweep(config, trajectory, [1.0, 1e-2, 1e-4], level=1, executor="serial", progress=False)
    runs = result["runs"]
    assert [run["r"] for run in runs] == [1.0, 1e-2, 1e-4]
    admissible = [r for r in runs if r["saturated_ticks"] == 0 and not r["diverged"]]
    assert result["best"] == min(admissible, key=lambda r: r["max_tip_error_mm"])
