"""scripts/bench.py --quick: the figures are produced and finite (no timing is asserted)."""

import json
import math
import subprocess
import sys

from conftest import ROOT


def test_bench_quick_produces_finite_figures(tmp_path):
    out = tmp_path / 'bench.json'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'bench.py'), '--quick', '--json', str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    figures = json.loads(out.read_text())
    for key in ('control_step_us', 'pinocchio_all_terms_us', 'plant_step_us', 'leader_controller_us'):
        assert math.isfinite(figures[key]['median']) and figures[key]['median'] > 0, key
        assert math.isfinite(figures[key]['p99'])
    for key in ('control_step_ratio', 'headless_rtf', 'lockstep_rtf'):
        assert math.isfinite(figures[key]) and figures[key] > 0, key
    assert figures['machine']['cores'] >= 1
    assert 'control_step_ratio' in res.stdout
