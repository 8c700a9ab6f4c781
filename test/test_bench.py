"""scripts/bench.py --quick: the figures are produced and finite (no timing is asserted)."""

import json
import math
import subprocess
import sys

from conftest import ROOT


def test_bench_quick_produces_finite_figures(tmp_path):
    out = tmp_path / 'bench.json'
    res = subprocess.run(
        [sys.executable, str(ROOT / 'scripts' / 'bench.py'), '--quick', '--json', str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    figures = json.loads(out.read_text())
    timed = [
        'control_step_us',
        'pinocchio_all_terms_us',
        'plant_step_us',
        'leader_controller_us',
        'control_step_with_leader_us',
        'safe_step_us',
        'reference_control_step_us',
        'leader_observer_us',
    ]
    timed += [f'controller_{name}_us' for name in ('raibert_craig', 'yoshikawa', 'parallel', 'impedance', 'admittance')]
    for key in timed:
        assert math.isfinite(figures[key]['median']) and figures[key]['median'] > 0, key
        assert math.isfinite(figures[key]['p99'])
        assert key == 'pinocchio_all_terms_us' or math.isfinite(figures[key[:-3] + '_ratio']), key
    for key in ('control_step_ratio', 'control_step_speedup', 'headless_rtf', 'lockstep_rtf'):
        assert math.isfinite(figures[key]) and figures[key] > 0, key
    assert figures['machine']['cores'] >= 1
    assert 'control_step_ratio' in res.stdout
    (realtime,) = figures['realtime']
    assert 'failed' not in realtime, realtime
    assert realtime['source'] == 'nodes'  # measured by the nodes themselves (loop_timing topics)
    assert set(realtime['nodes']) == {
        '/leader/plant',
        '/leader/controller',
        '/follower/plant',
        '/follower/sensor',
        '/follower/controller',
    }
    for key in ('jitter_p50_ms', 'jitter_p99_ms', 'latency_p50_ms', 'latency_p99_ms'):
        assert math.isfinite(realtime[key]) and realtime[key] >= 0, key
    assert realtime['cycles'] > 0 and realtime['missed_cycles'] >= 0
