"""Lockstep graph part of ``scripts/bench.py``: the multi-process and the composed graph, and their memory.

Each run is ``hybrid_analysis.pipeline.run_graph`` on circle_step (lockstep), once through separate
processes and once composed (every node in one process, ``run_all.py --compose``), per follower count.
Beside each run a sampler reads ``logs/pids.json`` and, every :data:`SAMPLE_PERIOD_S`, each process's
resident set (``VmRSS`` of ``/proc/<pid>/status``) and proportional set (``Pss`` of
``/proc/<pid>/smaps_rollup``: shared pages divided among the processes sharing them, so the graph's
sum is what it really occupies); the figures are the peaks over the run.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
from pathlib import Path

import numpy as np
from hybrid_bringup.processes import COMPOSED_PROCESS
from hybrid_bringup.scenario import load_scenario

SAMPLE_PERIOD_S = 0.25
"""How often the memory sampler reads ``/proc`` during a run (wall clock)."""


def _kib(path: Path, key: str) -> int | None:
    """The ``key:`` line of a ``/proc`` status-like file, in kB; None if the process is gone or has no such line."""
    try:
        for line in path.read_text().splitlines():
            if line.startswith(key + ':'):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


class MemorySampler(threading.Thread):
    """Peak RSS and PSS per process of a graph run (from its ``pids.json``) and of the whole graph, in MB."""

    def __init__(self, pid_file: Path) -> None:
        super().__init__(daemon=True)
        self.pid_file = pid_file
        self.stop = threading.Event()
        self.rss: dict[str, float] = {}
        self.pss: dict[str, float] = {}
        self.graph_rss = 0.0
        self.graph_pss = 0.0

    def _processes(self) -> dict[str, int]:
        try:
            pids = json.loads(self.pid_file.read_text())
        except (OSError, ValueError):
            return {}
        if COMPOSED_PROCESS in pids:  # the composed graph: every node maps to the one process
            return {COMPOSED_PROCESS: pids[COMPOSED_PROCESS]}
        return pids

    def run(self) -> None:
        while not self.stop.wait(SAMPLE_PERIOD_S):
            total_rss = total_pss = 0.0
            for name, pid in self._processes().items():
                rss = _kib(Path(f'/proc/{pid}/status'), 'VmRSS')
                pss = _kib(Path(f'/proc/{pid}/smaps_rollup'), 'Pss')
                if rss is None:
                    continue
                self.rss[name] = max(self.rss.get(name, 0.0), rss / 1024)
                total_rss += rss / 1024
                if pss is not None:
                    self.pss[name] = max(self.pss.get(name, 0.0), pss / 1024)
                    total_pss += pss / 1024
            self.graph_rss = max(self.graph_rss, total_rss)
            self.graph_pss = max(self.graph_pss, total_pss)

    def figures(self) -> dict[str, object]:
        """The peaks: per process (median over processes too) and of the graph."""
        per = list(self.rss.values())
        return {
            'rss_mb_per_process': dict(self.rss),
            'rss_mb_process_median': float(np.median(per)) if per else None,
            'rss_mb_graph': self.graph_rss,
            'pss_mb_graph': self.graph_pss,
            'processes': len(per),
        }


def bench_graph(duration: float, followers: int, compose: bool = False, domain_id: int | None = None) -> dict:
    """One lockstep circle_step run of ``duration`` s through the graph: real-time factor, wall time, memory."""
    from hybrid_analysis.pipeline import run_graph

    sc = load_scenario('circle_step').with_duration(duration)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'run'
        sampler = MemorySampler(out / 'logs' / 'pids.json')
        sampler.start()
        try:
            m = run_graph(
                sc, out, mode='lockstep', plots=False, followers=followers, domain_id=domain_id, compose=compose
            )
        finally:
            sampler.stop.set()
            sampler.join()
    return {
        'lockstep_rtf': m['real_time_factor'],
        'lockstep_wall_s': m['wall_time_s'],
        'followers': followers,
        'composed': compose,
        **sampler.figures(),
    }


def bench_lockstep_scaling(args: argparse.Namespace, compose: bool = False) -> dict[str, object]:
    """Lockstep graph runs per follower count; with several counts, the linear fit of wall time on followers.

    Keys start with ``lockstep`` (separate processes) or ``composed_lockstep`` (``compose``)."""
    prefix = 'composed_lockstep' if compose else 'lockstep'
    scaling = []
    for n in [1] if args.quick else args.followers:
        scaling.append(bench_graph(1.0 if args.quick else 20.0, n, compose, getattr(args, 'domain_id', None)))
    first = scaling[0]
    out: dict[str, object] = {
        f'{prefix}_rtf': first['lockstep_rtf'],
        f'{prefix}_scaling': scaling,
        f'{prefix}_rss_mb_graph': first['rss_mb_graph'],
        f'{prefix}_pss_mb_graph': first['pss_mb_graph'],
        f'{prefix}_rss_mb_process_median': first['rss_mb_process_median'],
    }
    if len(scaling) > 1:
        walls = np.array([s['lockstep_wall_s'] for s in scaling])
        ns = np.array([s['followers'] for s in scaling])
        slope, intercept = np.polyfit(ns, walls, 1)
        fit = slope * ns + intercept
        out[f'{prefix}_wall_s_per_follower'] = float(slope)
        out[f'{prefix}_wall_s_intercept'] = float(intercept)
        out[f'{prefix}_wall_linear_fit_r2'] = float(
            1.0 - np.sum((walls - fit) ** 2) / max(np.sum((walls - walls.mean()) ** 2), 1e-12)
        )
    return out


def print_scaling(out: dict[str, object]) -> None:
    """One line per lockstep run (both graph forms) with its memory."""
    for prefix, label in (('lockstep', 'processes'), ('composed_lockstep', 'composed')):
        for s in out.get(f'{prefix}_scaling', []):  # type: ignore[union-attr]
            print(
                f'lockstep {label:9s} followers={s["followers"]}: rtf {s["lockstep_rtf"]:.2f} (wall '
                f'{s["lockstep_wall_s"]:.2f} s); memory peak: {s["processes"]} process(es), RSS per process '
                f'(median) {_mb(s["rss_mb_process_median"])}, graph RSS {_mb(s["rss_mb_graph"])} / PSS '
                f'{_mb(s["pss_mb_graph"])}'
            )


def _mb(value: float | None) -> str:
    return '-' if value is None else f'{value:.0f} MB'
