"""Sweeps on a distributed engine (Dask): many short, independent, cached runs; the stability map.

Modules:

* :mod:`~hybrid_analysis.sweep.engine`: run a list of tasks (picklable case descriptions -> result dicts) in
  this process, on a local Dask cluster or on a cluster by address; per-case failures, deterministic order;
* :mod:`~hybrid_analysis.sweep.cache`: results cached by case key, the code fingerprint of the keys;
* :mod:`~hybrid_analysis.sweep.progress`: the console progress bar;
* :mod:`~hybrid_analysis.sweep.stability_map`: one map case (scenario edit, headless run, verdict, prediction);
* :mod:`~hybrid_analysis.sweep.map_sweep`: the map's grid and its cached run;
* :mod:`~hybrid_analysis.sweep.map_report`: the map's figure and markdown summary;
* :mod:`~hybrid_analysis.sweep.bench`: sweep throughput with n workers;
* :mod:`~hybrid_analysis.sweep.cli`: the command line (``scripts/sweep.py``).

The comparison (:mod:`hybrid_analysis.comparison.runner`) runs its matrix on the same engine.
"""

from hybrid_analysis.sweep.cache import ResultCache, code_fingerprint, config_key
from hybrid_analysis.sweep.engine import ClusterSpec, Task, dask_client, run_tasks
from hybrid_analysis.sweep.progress import Progress

__all__ = [
    'ClusterSpec',
    'Progress',
    'ResultCache',
    'Task',
    'code_fingerprint',
    'config_key',
    'dask_client',
    'run_tasks',
]
