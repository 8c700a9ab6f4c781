"""run_all.py through separate OS processes: the bag, its rates, and analyze_bag reproducing the metrics."""

import json
import subprocess
import sys

import numpy as np
from conftest import ROOT
from hybrid_analysis.analysis import read_timeseries_csv
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario
from rosbags.rosbag2 import Reader

DURATION = 2.0
TOPICS_AT_CONTROL_RATE = [
    '/leader/joint_states',
    '/leader/joint_state_full',
    '/leader/joint_command',
    '/follower/joint_states',
    '/follower/joint_state_full',
    '/follower/joint_command',
    '/follower/wrench',
    '/follower/force',
    '/follower/force_desired',
    '/follower/force_error',
    '/follower/pose_error',
    '/follower/velocity_error',
]


def run(*args, timeout=240):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_lockstep_processes_bag_and_analysis(tmp_path):
    out = tmp_path / 'run'
    res = run(
        str(ROOT / 'scripts' / 'run_all.py'),
        '--scenario',
        'circle_step',
        '--duration',
        str(DURATION),
        '--out',
        str(out),
        '--no-plots',
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'ROS_DOMAIN_ID=' in res.stdout
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['mode'] == 'lockstep' and metrics['dropped_messages'] == 0

    # every topic of the graph is in the bag at 100 Hz of sim time (one message per control step)
    steps = round(DURATION / 0.01)
    with Reader(out / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    for topic in TOPICS_AT_CONTROL_RATE:
        assert steps <= counts[topic] <= steps + 1, (topic, counts[topic])
    assert counts['/clock'] >= steps
    assert counts['/diagnostics'] >= 1  # on change, at least once a second, and once on shutdown

    # the graph run equals the headless loop (lockstep is bit-identical)
    graph = read_timeseries_csv(out / 'timeseries.csv')
    headless = HeadlessSimulation(load_scenario('circle_step').with_duration(DURATION)).run()
    assert graph.shape == headless.shape
    assert np.max(np.abs(graph - headless)) <= 1e-12

    # the typed status by name: F_d of step 100 as the controller used it (the scenario's), the final counters
    res = run(
        str(ROOT / 'scripts' / 'echo_bag.py'),
        str(out / 'bag'),
        '/follower/force_desired',
        '--step',
        '100',
        '--field',
        'wrench.force.y',
    )
    assert res.returncode == 0, res.stderr
    assert float(res.stdout.split()[0]) == headless[100, TIMESERIES_COLUMNS.index('fdy')]
    res = run(str(ROOT / 'scripts' / 'echo_bag.py'), str(out / 'bag'), '/diagnostics', '--last')
    assert res.returncode == 0 and "key: saturated_steps\n    value: '0'" in res.stdout, res.stdout + res.stderr

    # analyze_bag.py reproduces the metrics run_all printed
    res = run(
        str(ROOT / 'scripts' / 'analyze_bag.py'), str(out / 'bag'), '--out', str(tmp_path / 'again'), '--no-plots'
    )
    assert res.returncode == 0, res.stderr
    again = json.loads((tmp_path / 'again' / 'metrics.json').read_text())
    for key, value in metrics.items():
        if key in ('wall_time_s', 'real_time_factor', 'total_wall_time_s', 'mode', 'followers'):
            continue
        assert again[key] == value, key


def test_failed_node_is_named_and_exit_status_nonzero(tmp_path):
    bad = tmp_path / 'bad.yaml'
    source = load_scenario('const_step').source
    source['initial_pose'] = [0.0, 3.0, 1.0, 0.0, 1.0, 0.0]  # unreachable: the plant refuses to start
    import yaml

    bad.write_text(yaml.safe_dump(source))
    res = run(
        str(ROOT / 'scripts' / 'run_all.py'),
        '--scenario',
        str(bad),
        '--duration',
        '1',
        '--out',
        str(tmp_path / 'run'),
        '--no-plots',
    )
    assert res.returncode != 0
    assert '/follower/plant' in res.stderr or 'unreachable' in res.stderr


def test_comparison_law_runs_through_the_graph_bit_identically(tmp_path):
    """follower.controller: parallel through the separate-process graph equals its headless run."""
    import yaml

    source = load_scenario('circle_step').source
    source['follower']['controller'] = 'parallel'
    path = tmp_path / 'parallel.yaml'
    path.write_text(yaml.safe_dump(source))
    res = run(
        str(ROOT / 'scripts' / 'run_all.py'),
        '--scenario',
        str(path),
        '--duration',
        '1',
        '--out',
        str(tmp_path / 'run'),
        '--no-plots',
    )
    assert res.returncode == 0, res.stdout + res.stderr
    graph = read_timeseries_csv(tmp_path / 'run' / 'timeseries.csv')
    headless = HeadlessSimulation(load_scenario(path).with_duration(1.0)).run()
    assert np.max(np.abs(graph - headless)) <= 1e-12
