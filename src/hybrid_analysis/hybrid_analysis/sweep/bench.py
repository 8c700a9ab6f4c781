"""Sweep throughput: map cases per second on a local cluster of n workers (for ``bench.py`` and ``sweep.py``).

Cluster start-up and each worker's first imports are measured apart (``startup_s``, ``warm_up_s``); the
throughput is over the cases only, run without the cache, so 1 and 2 workers run the same work.
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np

from hybrid_analysis.sweep.engine import ClusterSpec, dask_client, run_tasks
from hybrid_analysis.sweep.map_sweep import MapGrid, map_tasks
from hybrid_analysis.sweep.progress import Progress
from hybrid_analysis.sweep.stability_map import MapCase

BENCH_CASES = 24
"""Cases per throughput measurement (spread over the delay-0 and delay-1 map of hybrid_thesis)."""

BENCH_DURATION_S = 1.0
"""Simulated time of one bench case [s]."""


def bench_cases(n_cases: int = BENCH_CASES, duration: float = BENCH_DURATION_S) -> list[MapCase]:
    """``n_cases`` map cases spread evenly over the hybrid_thesis grid (delays 0 and 1), the same every call."""
    if n_cases < 1:
        raise ValueError(f'n_cases: expected >= 1, got {n_cases}')
    grid = MapGrid(delays=(0, 1)).cases(['hybrid_thesis'], duration)
    picks = np.unique(np.linspace(0, len(grid) - 1, n_cases).round().astype(int))
    return [grid[i] for i in picks]


def _warm_up() -> bool:
    """On a worker: import the simulation and build one headless simulation (imports, model files)."""
    from hybrid_bringup.headless import HeadlessSimulation
    from hybrid_bringup.scenario import load_scenario

    HeadlessSimulation(load_scenario('const_step'))
    return True


def throughput(workers: int, n_cases: int = BENCH_CASES, duration: float = BENCH_DURATION_S) -> dict[str, Any]:
    """{'workers', 'cases', 'seconds', 'cases_per_s', 'startup_s', 'warm_up_s', 'errors'} on a new local cluster."""
    tasks = map_tasks(bench_cases(n_cases, duration))
    t0 = time.perf_counter()
    with dask_client(ClusterSpec(workers=workers)) as client:
        t1 = time.perf_counter()
        client.run(_warm_up)
        t2 = time.perf_counter()
        records = run_tasks(tasks, None, progress=Progress(len(tasks), stream=io.StringIO()), client=client)
        t3 = time.perf_counter()
    return {
        'workers': workers,
        'cases': len(tasks),
        'seconds': t3 - t2,
        'cases_per_s': len(tasks) / (t3 - t2),
        'startup_s': t1 - t0,
        'warm_up_s': t2 - t1,
        'errors': sum(r.get('status') == 'error' for r in records),
    }


def throughput_ratio(n_cases: int = BENCH_CASES, duration: float = BENCH_DURATION_S) -> dict[str, Any]:
    """Throughput with 1 and with 2 workers on the same cases, and their ratio (2 workers / 1)."""
    one = throughput(1, n_cases, duration)
    two = throughput(2, n_cases, duration)
    return {'one_worker': one, 'two_workers': two, 'ratio': two['cases_per_s'] / one['cases_per_s']}
