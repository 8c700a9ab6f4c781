"""Running the comparison matrix: one run per (case, law), each cached as JSON under a key of all it depends on.

The key is a SHA-256 of the perturbed scenario's merged source, the robot file, the law's resolved
gains, the headless-only perturbations and :func:`code_fingerprint` (the pure simulation/control code
and the code of this engine that defines a run and its figures), so re-running simulates only what changed.
The runs go through the sweep engine (:mod:`hybrid_analysis.sweep.engine`): in this process for one job,
on a local Dask cluster of ``jobs`` worker processes, or on a running cluster at ``address``.
"""

from __future__ import annotations

import importlib.util
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.euler import EulerSingularityError
from arm_sim.ik import UnreachablePoseError
from arm_sim.plant import PlantDivergedError
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_common.config import ConfigError
from hybrid_follower.controller_params import controller_parameters
from hybrid_leader.tracking import TrackingController

from hybrid_analysis.comparison import cases as cases_module
from hybrid_analysis.comparison import metrics as metrics_module
from hybrid_analysis.comparison.cases import Case, case_by_name, case_scenario, scaled_model
from hybrid_analysis.comparison.metrics import comparison_metrics, series
from hybrid_analysis.sweep.cache import ROS_ONLY, SOURCE_PACKAGES, ResultCache, config_key, jsonable
from hybrid_analysis.sweep.cache import code_fingerprint as sources_fingerprint
from hybrid_analysis.sweep.engine import ClusterSpec, Task, run_tasks
from hybrid_analysis.sweep.progress import Progress

__all__ = [
    'CACHE_VERSION',
    'ENGINE_DIR',
    'ROS_ONLY',
    'RUN_DEFINING_MODULES',
    'SOURCE_PACKAGES',
    'Progress',
    'code_fingerprint',
    'run_key',
    'run_matrix',
    'simulate',
    'simulate_safe',
]

CACHE_VERSION = 1
"""Bumped when the layout of a cached record changes (old records are then ignored)."""

ENGINE_DIR = 'hybrid_analysis/comparison/'
"""This engine: only :data:`RUN_DEFINING_MODULES` and :func:`simulate` of it enter the key, so editing the
report, the plots or the margin table does not re-run the matrix (the sweep engine's folder, which only
schedules, is left out too: :data:`hybrid_analysis.sweep.cache.ENGINE_DIRS`)."""

RUN_DEFINING_MODULES = (cases_module, metrics_module)
"""The engine's modules that define a run (the cases) and its figures (the metrics)."""


def code_fingerprint() -> str:
    """Hash of the simulation/control source and of this engine's run and metric code."""
    return sources_fingerprint((*RUN_DEFINING_MODULES, simulate))


def run_key(
    case: Case, controller: str, duration: float | None, mode: str, fingerprint: str
) -> tuple[str, dict[str, Any]]:
    """(cache key, the configuration it hashes) of one run."""
    scenario = case_scenario(case, controller, duration)
    config = {
        'version': CACHE_VERSION,
        'mode': mode,
        'case': case.name,
        'controller': controller,
        'scenario': scenario.source,
        'robot': Path(scenario.robot_file).read_text(),
        'params': controller_parameters(scenario.follower.control),
        'mass_scale': case.mass_scale,
        'leader_acceleration': case.leader_acceleration,
        'leader_model_scale': case.leader_model_scale,
        'code': fingerprint,
    }
    return config_key(config), config


def _follower_node_uses_factory() -> bool:
    """Does the follower node (or the safety wrapper it builds its law with) call make_controller()?"""
    spec = importlib.util.find_spec('hybrid_follower')
    folders = [Path(f) for f in (spec.submodule_search_locations or [])] if spec else []
    return any(
        p.exists() and 'make_controller' in p.read_text()
        for pkg in folders
        for p in (pkg / 'follower_node.py', pkg / 'safety.py')
    )


def _headless_timeseries(case: Case, scenario: Any) -> np.ndarray:
    model = scaled_model(scenario, case.mass_scale) if case.mass_scale != 1.0 else None
    sim = HeadlessSimulation(scenario, controller_model=model, leader_acceleration=case.leader_acceleration)
    if case.leader_model_scale != 1.0:  # a computed-torque leader with an exact model never lags
        sim.leader_controller = TrackingController(
            scaled_model(scenario, case.leader_model_scale), scenario.leader.trajectory, scenario.leader.gains
        )
    return sim.run()


def _graph_unavailable(case: Case, controller: str) -> str | None:
    """Why this run cannot go through the node graph, or None."""
    if case.headless_only:
        return 'headless-only perturbation'
    if controller not in ('hybrid_thesis', 'position') and not _follower_node_uses_factory():
        return 'follower node does not build comparison laws (no make_controller) yet'
    return None


def simulate(case_name: str, controller: str, duration: float | None, mode: str, work_dir: str) -> dict[str, Any]:
    """One run; never raises for a diverging closed loop (that is a result: stable = False)."""
    case = case_by_name(case_name)
    scenario = case_scenario(case, controller, duration)
    record: dict[str, Any] = {'case': case.name, 'controller': controller, 'mode': mode}
    t0 = time.perf_counter()
    try:
        if mode == 'headless':
            ts = _headless_timeseries(case, scenario)
        else:
            reason = _graph_unavailable(case, controller)
            if reason is not None:
                return {**record, 'status': 'not_available', 'reason': reason}
            from hybrid_analysis.analysis import read_timeseries_csv
            from hybrid_analysis.pipeline import run_graph

            out = Path(work_dir) / f'{case.name}-{controller}'
            run_graph(scenario, out, mode=mode, plots=False)
            ts = read_timeseries_csv(out / 'timeseries.csv')
    except (PlantDivergedError, EulerSingularityError, FloatingPointError) as exc:
        return {
            **record,
            'status': 'unstable',
            'wall_time_s': time.perf_counter() - t0,
            'metrics': {'stable': False, 'finite': False, 'unstable_reason': f'{type(exc).__name__}: {exc}'},
        }
    record['wall_time_s'] = time.perf_counter() - t0
    metrics = comparison_metrics(ts, scenario)
    record.update(status='ok' if metrics['stable'] else 'unstable', metrics=metrics, series=series(ts, scenario))
    return record


def simulate_safe(case_name: str, controller: str, duration: float | None, mode: str, work_dir: str) -> dict[str, Any]:
    """:func:`simulate`, with a configuration error (or an unreachable pose) as an error record; any other
    exception is a bug: its traceback is printed (the worker's stderr) and it is an error record too."""
    record: dict[str, Any] = {'case': case_name, 'controller': controller, 'mode': mode}
    try:
        return simulate(case_name, controller, duration, mode, work_dir)
    except (ConfigError, UnreachablePoseError) as exc:
        return {**record, 'status': 'error', 'reason': str(exc)}
    except Exception as exc:  # a bug, not a result: keep the matrix going but say so loudly
        traceback.print_exc()
        return {**record, 'status': 'error', 'reason': f'{type(exc).__name__}: {exc}'}


def matrix_cluster(jobs: int, mode: str, address: str | None = None) -> ClusterSpec:
    """Where the runs go: a graph run (lockstep) or a single job in this process, else a Dask cluster
    (``address``, or ``jobs`` local worker processes)."""
    if mode != 'headless':
        return ClusterSpec(inline=True)  # a graph run starts its own processes: one at a time
    if address:
        return ClusterSpec(address=address)
    return ClusterSpec(workers=max(1, jobs), inline=jobs <= 1)


def run_matrix(
    cases: list[Case],
    controllers: list[str],
    duration: float | None,
    mode: str,
    cache_dir: Path,
    jobs: int,
    force: bool = False,
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Every (case, law) record, from the cache where its key matches, else run (see :func:`matrix_cluster`)."""
    cache = ResultCache(cache_dir)
    fingerprint = code_fingerprint()
    work_dir = str(Path(cache_dir) / 'graph_runs')
    tasks = []
    for case in cases:
        for c in controllers:
            key, config = run_key(case, c, duration, mode, fingerprint)
            meta = {'case': case.name, 'controller': c, 'mode': mode}
            tasks.append(
                Task(
                    key,
                    f'{case.name}/{c}',
                    simulate_safe,
                    (case.name, c, duration, mode, work_dir),
                    {**meta, 'config': jsonable({k: v for k, v in config.items() if k != 'robot'})},
                )
            )
    return run_tasks(tasks, cache, matrix_cluster(jobs, mode, address), Progress(len(tasks)), force)
