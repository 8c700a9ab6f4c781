"""scripts/run_all.py end to end in headless mode: the files and keys of DESIGN section 10."""

import json
import subprocess
import sys

from conftest import ROOT

METRIC_KEYS = {
    'scenario',
    'mode',
    'controller',
    'duration_s',
    'wall_time_s',
    'real_time_factor',
    'rms_position_error_m',
    'rms_orientation_error_rad',
    'max_position_error_after_5s_m',
    'force_error_rms_N',
    'peak_force_N',
    'first_contact_time_s',
    'peak_impact_force_N',
    'contact_fraction_after_first_contact',
    'dropped_messages',
    'saturated_steps',
}


def run(*args):
    return subprocess.run(
        [sys.executable, str(ROOT / 'scripts' / 'run_all.py'), *args], capture_output=True, text=True, timeout=300
    )


def test_headless_run_writes_metrics_timeseries_and_plots(tmp_path):
    out = tmp_path / 'run'
    res = run('--scenario', 'const_step', '--mode', 'headless', '--duration', '6', '--out', str(out))
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    assert METRIC_KEYS <= set(metrics)
    assert metrics['scenario'] == 'const_step' and metrics['mode'] == 'headless'
    assert metrics['duration_s'] == 6.0
    lines = (out / 'timeseries.csv').read_text().splitlines()
    assert len(lines) == 1 + 600
    assert lines[0].startswith('t,q1,q2')
    assert (out / 'plots' / 'errors_force.png').stat().st_size > 10_000
    assert (out / 'scenario.yaml').exists()
    from hybrid_analysis.analysis import compute_metrics, read_timeseries_csv
    from hybrid_bringup.scenario import load_scenario

    again = compute_metrics(
        read_timeseries_csv(out / 'timeseries.csv'),
        load_scenario('const_step').with_duration(6),
        mode='headless',
        wall_time_s=metrics['wall_time_s'],
    )
    for key in ('rms_position_error_m', 'force_error_rms_N', 'peak_force_N', 'first_contact_time_s'):
        assert again[key] == metrics[key]


def test_bad_scenario_name_fails_with_clear_message(tmp_path):
    res = run('--scenario', 'nope', '--mode', 'headless', '--out', str(tmp_path / 'x'))
    assert res.returncode != 0
    assert 'unknown scenario' in res.stderr


def test_help_documents_options():
    res = run('--help')
    assert res.returncode == 0
    for opt in ('--scenario', '--mode', '--duration', '--out', '--all'):
        assert opt in res.stdout
