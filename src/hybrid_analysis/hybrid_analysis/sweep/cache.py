"""Results cached by case: one JSON file per case key, and the code fingerprint that enters every key.

A key is a SHA-256 of everything a result depends on (the merged scenario, the law and its gains, the
engine's version and :func:`code_fingerprint`), so a rerun computes only what changed. A record is
written atomically (temporary file, then rename): an interrupted sweep never leaves a truncated one.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.resources import PROJECT_PACKAGES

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

ENGINE_DIRS = ('hybrid_analysis/comparison/', 'hybrid_analysis/sweep/')
"""The two engines' own folders: left out of the package scan; each engine adds the source of the modules
that define its runs and figures (``extra``), so editing a report, a plot or the scheduler re-runs nothing."""


def package_sources(exclude_dirs: Sequence[str] = ENGINE_DIRS) -> list[tuple[str, Path]]:
    """(package-relative name, path) of every pure module of :data:`SOURCE_PACKAGES`, sorted."""
    out = []
    for package in SOURCE_PACKAGES:
        spec = importlib.util.find_spec(package)
        for folder in (spec.submodule_search_locations or []) if spec else []:
            root = Path(folder)
            for path in root.rglob('*.py'):
                rel = f'{package}/{path.relative_to(root).as_posix()}'
                if not path.name.endswith(ROS_ONLY) and not rel.startswith(tuple(exclude_dirs)):
                    out.append((rel, path))
    return sorted(out)


def code_fingerprint(extra: Sequence[object] = (), exclude_dirs: Sequence[str] = ENGINE_DIRS) -> str:
    """SHA-256 of the simulation/control source, then of the source of each module or function in ``extra``."""
    h = hashlib.sha256()
    for rel, path in package_sources(exclude_dirs):
        h.update(rel.encode())
        h.update(path.read_bytes())
    for obj in extra:
        h.update(inspect.getsource(obj).encode())  # type: ignore[arg-type]
    return h.hexdigest()


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy arrays and scalars, tuples and paths turned into JSON types (dict keys as str)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def config_key(config: dict[str, Any], length: int = 24) -> str:
    """The cache key of ``config``: the first ``length`` hex digits of the SHA-256 of its sorted JSON."""
    blob = json.dumps(jsonable(config), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


class ResultCache:
    """A folder of ``<key>.json`` records. Records whose ``status`` is ``'error'`` are never stored (a rerun
    retries them: an error is a bug or a lost worker, not a result)."""

    def __init__(self, directory: Path | str) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        """The file of ``key``."""
        return self.directory / f'{key}.json'

    def load(self, key: str) -> dict[str, Any] | None:
        """The stored record of ``key``, or None (missing or unreadable)."""
        try:
            record = json.loads(self.path(key).read_text())
        except (OSError, json.JSONDecodeError):
            return None
        return record if isinstance(record, dict) else None

    def store(self, key: str, record: dict[str, Any]) -> None:
        """Write ``record`` as the result of ``key`` (atomically), unless it is an error record."""
        if record.get('status') == 'error':
            return
        path = self.path(key)
        tmp = path.with_name(f'{key}.{os.getpid()}.tmp')  # two sweeps may share a folder
        tmp.write_text(json.dumps(jsonable(record)))
        tmp.replace(path)
