"""Realtime part of ``scripts/bench.py``: the graph on the wall clock, beside a machine-stall probe.

Each run's loop timing is what the nodes measured themselves (:mod:`hybrid_common.loop_timing`);
``scripts/stall_probe.py`` runs beside it, so missed cycles can be matched to machine-wide stalls.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from hybrid_bringup.scenario import load_scenario

REALTIME_SCENARIO = Path(__file__).resolve().parents[1] / 'config' / 'scenarios' / 'extra' / 'circle_step_near.yaml'
"""The realtime runs' scenario: circle_step with the follower starting 2 cm in front of the wall."""


def bench_realtime_runs(args: argparse.Namespace, seconds: float) -> dict[str, object]:
    """Realtime runs per follower count (plus one at normal priority); with several, latency's slope per follower."""
    domain = getattr(args, 'domain_id', None)
    counts = [1] if args.quick else args.followers
    runs = [bench_realtime(seconds, n, args.rt_priority, domain_id=domain) for n in counts]
    if args.rt_priority and not args.quick:
        runs.append(bench_realtime(seconds, 1, 0, domain_id=domain))
    out: dict[str, object] = {'realtime': runs}
    ok = [
        r
        for r in runs
        if 'failed' not in r and r['rt_priority'] == args.rt_priority and r.get('latency_p50_ms') is not None
    ]
    if len(ok) > 1:
        out['realtime_latency_p50_ms_per_follower'] = float(
            np.polyfit([r['followers'] for r in ok], [r['latency_p50_ms'] for r in ok], 1)[0]
        )
    return out


def steal_seconds() -> float:
    """CPU time the hypervisor took from this (virtual) machine so far: /proc/stat 'steal', all CPUs."""
    try:
        fields = Path('/proc/stat').read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def missed_during_stalls(rows: dict, stalls: list[list[float]], period: float) -> int:
    """Missed cycles (period > 1.5 T) whose gap overlaps a machine stall the probe saw too."""
    from hybrid_common.loop_timing import MISSED_FACTOR

    count = 0
    for fields, data in rows.values():
        wake, gap = data[:, fields.index('wake_s')], data[:, fields.index('period_s')]
        for end, length in zip(wake[gap > MISSED_FACTOR * period], gap[gap > MISSED_FACTOR * period], strict=True):
            begin = end - length
            count += any(s0 < end and s0 + sl > begin for s0, sl in stalls)
    return count


def bench_realtime(
    seconds: float, followers: int, rt_priority: int, compose: bool = False, domain_id: int | None = None
) -> dict[str, object]:
    """Realtime graph on the wall clock: each node's period jitter, state -> command latency, missed
    cycles and late commands, as the nodes measured them (``hybrid_common.loop_timing``).

    Side by side, ``scripts/stall_probe.py`` (a bare 1 kHz sleep loop at the nodes' priority) records
    machine-wide stalls; ``missed_in_machine_stalls`` counts the missed cycles that fall into one
    (nothing in the graph could have avoided them), and ``steal_ms`` is the CPU time the hypervisor
    took during the run. A run that fails (e.g. a plant diverging when latency destabilises the
    contact) is reported as such with the reason, not as a crash of the benchmark. ``compose``: the
    composed graph (every node in one process, ``run_all.py --compose``).
    """
    from hybrid_analysis.bag_analysis import BagAnalysisError, loop_timing_rows
    from hybrid_analysis.pipeline import run_graph
    from hybrid_bringup.graph_runner import GraphRunError

    sc = load_scenario(REALTIME_SCENARIO).with_duration(seconds)
    steal0 = steal_seconds()
    with tempfile.TemporaryDirectory() as tmp:
        probe_file = Path(tmp) / 'probe.json'
        probe = _start_stall_probe(seconds, probe_file, rt_priority)
        try:
            m = run_graph(
                sc,
                Path(tmp) / 'run',
                mode='realtime',
                plots=False,
                followers=followers,
                rt_priority=rt_priority,
                compose=compose,
                domain_id=domain_id,
            )
            rows = loop_timing_rows(Path(tmp) / 'run' / 'bag')
        except (GraphRunError, BagAnalysisError) as exc:
            return {
                'followers': followers,
                'rt_priority': rt_priority,
                'composed': compose,
                'failed': str(exc).splitlines()[0],
                'missed_cycles': -1,
                'cycles': 0,
            }
        finally:
            probe.send_signal(signal.SIGINT)
            probe.wait(timeout=10)
        stalls = json.loads(probe_file.read_text())['stalls'] if probe_file.exists() else []
    rt = m['realtime']
    return {
        'followers': followers,
        'rt_priority': rt_priority,
        'composed': compose,
        'seconds': seconds,
        'steal_ms': (steal_seconds() - steal0) * 1e3,
        'force_error_rms_N': m['force_error_rms_N'],
        'machine_stalls': len(stalls),
        'machine_stall_max_ms': max((x[1] for x in stalls), default=0.0) * 1e3,
        'missed_in_machine_stalls': missed_during_stalls(rows, stalls, sc.control_period),
        **rt,
    }


def _start_stall_probe(seconds: float, probe_file: Path, rt_priority: int) -> subprocess.Popen:
    """``scripts/stall_probe.py`` for the run (and 120 s more), writing its stalls to ``probe_file``."""
    # Above the nodes' priority: the probe must only stall when the machine does, not queue behind them.
    probe_priority = str(min(99, rt_priority + 10))
    return subprocess.Popen(
        [
            sys.executable,
            str(Path(__file__).with_name('stall_probe.py')),
            str(seconds + 120.0),
            str(probe_file),
            '--rt-priority',
            probe_priority,
        ]
    )
