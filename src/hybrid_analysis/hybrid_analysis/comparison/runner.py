"""Running the comparison matrix: one run per (case, law), each cached as JSON under a key of all it depends on.

The key is a SHA-256 of the perturbed scenario's merged source, the robot file, the law's resolved
gains, the headless-only perturbations and :func:`code_fingerprint` (the pure simulation/control code
and the code of this engine that defines a run and its figures), so re-running simulates only what changed.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import json
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from arm_sim.euler import EulerSingularityError
from arm_sim.ik import UnreachablePoseError
from arm_sim.plant import PlantDivergedError
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_common.config import ConfigError
from hybrid_common.resources import PROJECT_PACKAGES
from hybrid_follower.controller_params import controller_parameters
from hybrid_leader.tracking import TrackingController

from hybrid_analysis.comparison import cases as cases_module
from hybrid_analysis.comparison import metrics as metrics_module
from hybrid_analysis.comparison.cases import Case, case_by_name, case_scenario, scaled_model
from hybrid_analysis.comparison.metrics import comparison_metrics, series

CACHE_VERSION = 1
"""Bumped when the layout of a cached record changes (old records are then ignored)."""

SOURCE_PACKAGES = PROJECT_PACKAGES
"""The packages whose pure code a headless run depends on (their modules enter the cache key)."""

ROS_ONLY = (
    '_node.py',
    'qos.py',
    'stamps.py',
    'conversions.py',
    'inputs.py',
    'parameters.py',
    'loop_timing_publisher.py',
    'node_runner.py',
    'recorder.py',
    'graph_runner.py',
    'processes.py',
    'bag_analysis.py',
    'bag_repair.py',
)
"""File-name endings of the ROS glue a headless run never executes (left out of the cache key)."""

ENGINE_DIR = 'hybrid_analysis/comparison/'
"""This engine: only :data:`RUN_DEFINING_MODULES` and :func:`simulate` of it enter the key, so editing the
report, the plots or the margin table does not re-run the matrix."""

RUN_DEFINING_MODULES = (cases_module, metrics_module)
"""The engine's modules that define a run (the cases) and its figures (the metrics)."""


def _package_sources() -> list[tuple[str, Path]]:
    """(package-relative name, path) of every pure module of :data:`SOURCE_PACKAGES`, sorted."""
    out = []
    for package in SOURCE_PACKAGES:
        spec = importlib.util.find_spec(package)
        for folder in (spec.submodule_search_locations or []) if spec else []:
            root = Path(folder)
            for path in root.rglob('*.py'):
                rel = f'{package}/{path.relative_to(root).as_posix()}'
                if not path.name.endswith(ROS_ONLY) and not rel.startswith(ENGINE_DIR):
                    out.append((rel, path))
    return sorted(out)


def code_fingerprint() -> str:
    """Hash of the simulation/control source and of this engine's run and metric code."""
    h = hashlib.sha256()
    for rel, path in _package_sources():
        h.update(rel.encode())
        h.update(path.read_bytes())
    for module in RUN_DEFINING_MODULES:
        h.update(inspect.getsource(module).encode())
    h.update(inspect.getsource(simulate).encode())
    return h.hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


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
    blob = json.dumps(_jsonable(config), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:24], config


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


class Progress:
    """A plain-text progress bar on stderr (one line per update when stderr is not a terminal)."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.done = total, 0
        self.stream = sys.stderr if stream is None else stream  # looked up now: tests capture sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.perf_counter()

    def update(self, label: str, note: str = '') -> None:
        """One more run done: redraw the bar with ``label`` and ``note``."""
        self.done += 1
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        bar = '#' * filled + '-' * (width - filled)
        elapsed = time.perf_counter() - self.t0
        line = f'[{bar}] {self.done:3d}/{self.total} {elapsed:6.1f} s  {label} {note}'
        if self.tty:
            self.stream.write('\r' + line[:150].ljust(150))
            if self.done == self.total:
                self.stream.write('\n')
        else:
            self.stream.write(line + '\n')
        self.stream.flush()


Job = tuple[Case, str, str, dict[str, Any], Path]  # case, controller, key, config, cache file


def _cached(todo: list[Job], results: dict[str, dict[str, Any]], progress: Progress, force: bool) -> list[Job]:
    """Load every cached record into ``results``; the jobs still to run."""
    pending = []
    for case, c, key, config, path in todo:
        if path.exists() and not force:
            try:
                results[key] = json.loads(path.read_text())
                progress.update(f'{case.name}/{c}', '(cached)')
                continue
            except (OSError, json.JSONDecodeError):
                pass
        pending.append((case, c, key, config, path))
    return pending


def _store(job: Job, record: dict[str, Any], results: dict[str, dict[str, Any]]) -> None:
    _, _, key, config, path = job
    record['key'] = key
    record['config'] = _jsonable({k: v for k, v in config.items() if k != 'robot'})
    tmp = path.with_suffix('.tmp')
    tmp.write_text(json.dumps(record))
    tmp.replace(path)
    results[key] = record


def run_matrix(
    cases: list[Case],
    controllers: list[str],
    duration: float | None,
    mode: str,
    cache_dir: Path,
    jobs: int,
    force: bool = False,
) -> list[dict[str, Any]]:
    """Every (case, law) record, from the cache where its key matches, else run (``jobs`` processes, headless)."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    fingerprint = code_fingerprint()
    todo: list[Job] = []
    for case in cases:
        for c in controllers:
            key, config = run_key(case, c, duration, mode, fingerprint)
            todo.append((case, c, key, config, cache_dir / f'{key}.json'))
    progress = Progress(len(todo))
    results: dict[str, dict[str, Any]] = {}
    pending = _cached(todo, results, progress, force)
    work_dir = str(cache_dir / 'graph_runs')
    if jobs > 1 and mode == 'headless' and len(pending) > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(simulate, job[0].name, job[1], duration, mode, work_dir): job for job in pending}
            for fut in as_completed(futures):
                job = futures[fut]
                _store(job, _safe_result(fut.result, job[0], job[1], mode), results)
                progress.update(f'{job[0].name}/{job[1]}', results[job[2]]['status'])
    else:
        for job in pending:
            case, c = job[0], job[1]
            _store(
                job,
                _safe_result(
                    lambda: simulate(case.name, c, duration, mode, work_dir),  # noqa: B023
                    case,
                    c,
                    mode,
                ),
                results,
            )
            progress.update(f'{case.name}/{c}', results[job[2]]['status'])
    return [results[key] for _, _, key, _, _ in todo]


def _safe_result(call: Callable[[], dict[str, Any]], case: Case, controller: str, mode: str) -> dict[str, Any]:
    try:
        return call()
    except (ConfigError, UnreachablePoseError) as exc:
        return {'case': case.name, 'controller': controller, 'mode': mode, 'status': 'error', 'reason': str(exc)}
    except Exception as exc:  # a bug, not a result: keep the matrix going but say so loudly
        traceback.print_exc()
        return {
            'case': case.name,
            'controller': controller,
            'mode': mode,
            'status': 'error',
            'reason': f'{type(exc).__name__}: {exc}',
        }
