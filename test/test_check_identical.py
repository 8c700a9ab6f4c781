"""scripts/check_identical.py: the command that compares two sets of runs (metrics and trajectories)."""

import json
import subprocess
import sys

from conftest import ROOT

SCRIPT = ROOT / 'scripts' / 'check_identical.py'
HEADER = 't,q1,fx\n'


def _run_set(root, name, rows, **metrics):
    folder = root / name
    folder.mkdir(parents=True)
    (folder / 'metrics.json').write_text(json.dumps({'scenario': name, 'wall_time_s': 1.0, **metrics}))
    (folder / 'timeseries.csv').write_text(HEADER + ''.join(f'{r}\n' for r in rows))


def _check(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True)


def test_identical_runs_pass_and_wall_time_is_not_a_result(tmp_path):
    _run_set(tmp_path / 'a', 's1', ['0.0,1.5,0.0'], peak_force_N=3.0)
    _run_set(tmp_path / 'b', 's1', ['0.0,1.5,0.0'], peak_force_N=3.0, wall_time_s=9.0)
    out = _check(tmp_path / 'a', tmp_path / 'b')
    assert out.returncode == 0, out.stdout
    assert '1 scenarios compared' in out.stdout and 'identical' in out.stdout


def test_a_changed_metric_or_sample_is_named(tmp_path):
    _run_set(tmp_path / 'a', 's1', ['0.0,1.5,0.0', '0.01,1.25,2.0'], peak_force_N=3.0)
    _run_set(tmp_path / 'b', 's1', ['0.0,1.5,0.0', '0.01,1.2500000000000002,2.0'], peak_force_N=3.5)
    out = _check(tmp_path / 'a', tmp_path / 'b')
    assert out.returncode == 1
    assert 's1: metrics peak_force_N: 3.0 != 3.5' in out.stdout
    assert 'row 2 (t = 0.01), column q1: 1.25 != 1.2500000000000002' in out.stdout


def test_numeric_mode_equates_signed_zeros_and_skips_columns(tmp_path):
    _run_set(tmp_path / 'a', 's1', ['0.0,1.5,0.0', '0.01,1.5,1e-17'])
    _run_set(tmp_path / 'b', 's1', ['0.0,1.5,-0.0', '0.01,1.5,2e-17'])
    assert _check(tmp_path / 'a', tmp_path / 'b', '--numeric').returncode == 1  # 1e-17 != 2e-17
    assert _check(tmp_path / 'a', tmp_path / 'b', '--numeric', '--skip-columns', 'fx').returncode == 0


def test_folders_without_a_common_scenario_are_an_error(tmp_path):
    _run_set(tmp_path / 'a', 's1', ['0.0,1.5,0.0'])
    _run_set(tmp_path / 'b', 's2', ['0.0,1.5,0.0'])
    out = _check(tmp_path / 'a', tmp_path / 'b')
    assert out.returncode == 2 and 'share no scenario' in out.stderr
