"""The stability map's grid, its cached tasks and its run on the sweep engine.

The grid is log-spaced in K_fp (normal axis) and in the wall stiffness k, times the force delays; every
point is a :class:`~hybrid_analysis.sweep.stability_map.MapCase` run by
:func:`~hybrid_analysis.sweep.stability_map.run_map_case`. A case's cache key hashes its merged scenario
(:func:`~hybrid_analysis.sweep.stability_map.case_source`), the robot file, the law's resolved parameters,
:data:`~hybrid_analysis.sweep.stability_map.MAP_VERSION` and the code fingerprint (the pure simulation and
control code plus :mod:`hybrid_analysis.sweep.stability_map`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_bringup.scenario import load_scenario
from hybrid_common.config import ConfigError
from hybrid_follower.controller_params import controller_parameters
from hybrid_follower.follower_setup import FollowerSpec

from hybrid_analysis.sweep import stability_map
from hybrid_analysis.sweep.cache import ResultCache, code_fingerprint, config_key
from hybrid_analysis.sweep.engine import ClusterSpec, Record, Task, run_tasks
from hybrid_analysis.sweep.progress import Progress
from hybrid_analysis.sweep.stability_map import BASE_SCENARIO, MapCase, case_source, run_map_case

MAP_CONTROLLERS = ('hybrid_thesis',)
"""The laws mapped by default. ``hybrid_robust`` builds and can be mapped (``--controllers``), but with its
shipped switches its gain schedule replaces K_fp on the normal in contact, so the K_fp axis is not what it
runs; its map needs the law's own axes (docs/sweeps.md)."""

KNOWN_CONTROLLERS = ('hybrid_thesis', 'hybrid_robust')
"""The laws a map can be asked for (where they build: :func:`available_controllers`)."""

DELAYS = (0, 1, 2)
"""Force-measurement delays of the map [control periods]."""

PROGRESS_INTERVAL_S = 2.0
"""Off a terminal the map's progress prints at most one line this often (thousands of cases)."""


@dataclasses.dataclass(frozen=True)
class MapGrid:
    """``n_kfp`` log-spaced K_fp in [kfp_min, kfp_max] × ``n_stiffness`` log-spaced k in [k_min, k_max] [N/m]."""

    kfp_min: float = 1.5
    kfp_max: float = 30.0
    n_kfp: int = 28
    k_min: float = 300.0
    k_max: float = 2e5
    n_stiffness: int = 24
    delays: tuple[int, ...] = DELAYS

    def __post_init__(self) -> None:
        if not 0 < self.kfp_min < self.kfp_max or not 0 < self.k_min < self.k_max:
            raise ValueError(f'MapGrid: expected 0 < kfp_min < kfp_max and 0 < k_min < k_max, got {self}')
        if self.n_kfp < 1 or self.n_stiffness < 1:
            raise ValueError(f'MapGrid: expected n_kfp, n_stiffness >= 1, got {self.n_kfp}, {self.n_stiffness}')
        if not self.delays or any(isinstance(d, bool) or not isinstance(d, int) or d < 0 for d in self.delays):
            raise ValueError(f'MapGrid.delays: expected integers >= 0, got {self.delays!r}')

    def kfps(self) -> list[float]:
        """The K_fp values (rounded to 4 significant digits: readable labels, stable keys)."""
        return [float(f'{v:.4g}') for v in np.geomspace(self.kfp_min, self.kfp_max, self.n_kfp)]

    def stiffnesses(self) -> list[float]:
        """The wall stiffnesses [N/m] (4 significant digits)."""
        return [float(f'{v:.4g}') for v in np.geomspace(self.k_min, self.k_max, self.n_stiffness)]

    def cases(self, controllers: Sequence[str], duration: float | None = None) -> list[MapCase]:
        """Every case, ordered by law, delay, K_fp, k (``duration`` None: each law's own)."""
        return [
            MapCase(c, kfp, k, d, duration=duration or stability_map.law_duration(c))
            for c in controllers
            for d in self.delays
            for kfp in self.kfps()
            for k in self.stiffnesses()
        ]


def sensor_has_delay() -> bool:
    """Does the F/T sensor model take ``sensor.delay_steps`` (the delayed part of the map needs it)?"""
    from wall_sensor.sensor import SensorConfig

    return 'delay_steps' in {f.name for f in dataclasses.fields(SensorConfig)}


def available_controllers(candidates: Sequence[str] = MAP_CONTROLLERS) -> tuple[list[str], dict[str, str]]:
    """(the laws whose map scenario builds, {law: why not} for the others)."""
    base = load_scenario(BASE_SCENARIO).source
    ok, skipped = [], {}
    for c in candidates:
        try:
            source = case_source(base, MapCase(c, 10.0, 1e4, 0))
            FollowerSpec.from_dict(source['follower'])
        except (ConfigError, ValueError, KeyError) as exc:
            skipped[c] = f'{type(exc).__name__}: {exc}'
            continue
        ok.append(c)
    return ok, skipped


def map_fingerprint() -> str:
    """The code part of every map key."""
    return code_fingerprint((stability_map,))


def map_tasks(cases: Sequence[MapCase], fingerprint: str | None = None) -> list[Task]:
    """One engine task per case, keyed as the module docstring says."""
    fingerprint = fingerprint or map_fingerprint()
    base = load_scenario(BASE_SCENARIO).source
    robot = Path(base['robot_file']).read_text()
    params: dict[str, Any] = {}
    tasks = []
    for case in cases:
        source = case_source(base, case)
        if case.controller not in params:
            params[case.controller] = controller_parameters(FollowerSpec.from_dict(source['follower']).control)
        config = {
            'version': stability_map.MAP_VERSION,
            'case': case.to_dict(),
            'scenario': source,
            'robot': robot,
            'params': params[case.controller],
            'code': fingerprint,
        }
        tasks.append(Task(config_key(config), case.label, run_map_case, (source, case), {'case': case.to_dict()}))
    return tasks


def run_map(
    cases: Sequence[MapCase],
    cache_dir: Path | None,
    cluster: ClusterSpec,
    force: bool = False,
    client: Any | None = None,
    progress: Progress | None = None,
) -> list[Record]:
    """Every case's record, in the order of ``cases`` (cached ones from ``cache_dir`` unless ``force``).

    ``progress`` defaults to a bar that prints at most one line every :data:`PROGRESS_INTERVAL_S` off a terminal.
    """
    tasks = map_tasks(cases)
    cache = ResultCache(cache_dir) if cache_dir is not None else None
    progress = progress or Progress(len(tasks), min_interval_s=PROGRESS_INTERVAL_S)
    return run_tasks(tasks, cache, cluster, progress, force, client)
