"""The composed graph (``run_all.py --compose``): every node in one process on one executor.

Lockstep composed runs equal the headless loop bit for bit (one follower, and two driven by one leader),
their bags hold the topics of the process graph, ``logs/pids.json`` maps every node to the one process,
and SIGINT to the runner stops the process cleanly and leaves metrics marked incomplete.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT
from hybrid_analysis.bag_analysis import timeseries_from_bag
from hybrid_analysis.pipeline import run_graph
from hybrid_bringup.composed import ComposedNode, read_spec, write_spec
from hybrid_bringup.graph_runner import follower_namespaces, graph_processes, node_name
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.processes import COMPOSED_PROCESS
from hybrid_bringup.recorder import graph_topics
from hybrid_bringup.scenario import load_scenario
from rosbags.rosbag2 import Reader

DURATION = 1.5  # s of circle_step: 150 lockstep steps, into contact (first contact at 0.39 s)
RUN_ALL = ROOT / 'scripts' / 'run_all.py'
WORLD_FORCE = [TIMESERIES_COLUMNS.index(c) for c in ('fx', 'fy', 'fz', 'mx', 'my', 'mz')]
"""F in the world frame: the bag has the sensor-frame wrench, which the analysis turns back (R (R^T F), ~1e-17)."""


def _composed_run(tmp_path: Path, followers: int) -> tuple[Path, dict]:
    scenario = load_scenario('circle_step').with_duration(DURATION)
    out = tmp_path / f'composed_{followers}'
    domain = int(os.environ['ROS_DOMAIN_ID'])
    metrics = run_graph(
        scenario, out, mode='lockstep', plots=False, followers=followers, domain_id=domain, compose=True
    )
    return out, metrics


@pytest.mark.parametrize('followers', [1, 2])
def test_composed_lockstep_is_bit_identical_to_headless(tmp_path, followers):
    out, metrics = _composed_run(tmp_path, followers)
    assert metrics['complete'] is True and metrics['dropped_messages'] == 0 and metrics['followers'] == followers
    scenario = load_scenario('circle_step').with_duration(DURATION)
    headless = HeadlessSimulation(scenario).run()
    namespaces = follower_namespaces(followers)
    for ns in namespaces:  # every follower of the one leader runs the headless loop exactly
        graph = timeseries_from_bag(out / 'bag', scenario, ns)
        assert graph.shape == headless.shape
        exact = [i for i in range(graph.shape[1]) if i not in WORLD_FORCE]
        np.testing.assert_array_equal(graph[:, exact], headless[:, exact], err_msg=f'{ns} differs from headless')
        assert np.max(np.abs(graph[:, WORLD_FORCE] - headless[:, WORLD_FORCE])) <= 1e-12

    # the process graph's topics, in one process: the pids map names every node, all with that process's PID
    with Reader(out / 'bag') as reader:
        recorded = {c.topic for c in reader.connections}
    assert set(graph_topics(namespaces)) <= recorded
    pids = json.loads((out / 'logs' / 'pids.json').read_text())
    nodes = [node_name(r) for r in ('recorder', 'coordinator')]
    nodes += [node_name(r, ns) for ns in ['leader', *namespaces] for r in ('plant', 'controller')]
    nodes += [node_name('sensor', ns) for ns in namespaces]
    assert set(pids) == {COMPOSED_PROCESS, *nodes}
    assert len(set(pids.values())) == 1
    log = (out / 'logs' / 'composed.log').read_text()
    for name in nodes:  # each node by its own name (the log's [namespace.role] tag)
        assert f'[{name.strip("/").replace("/", ".")}]' in log, name


def test_spec_is_the_process_graph_command_lines(tmp_path):
    """The composed nodes are built from exactly the argv of the separate processes."""
    scenario = load_scenario('circle_step').with_duration(DURATION)
    procs = graph_processes(tmp_path / 'scenario.yaml', scenario, tmp_path, 'lockstep', ['follower'], {})
    specs = [ComposedNode.from_argv(p.name, p.argv) for p in procs]
    write_spec(tmp_path / 'spec.json', specs)
    assert read_spec(tmp_path / 'spec.json') == specs
    for p, s in zip(procs, specs, strict=True):
        assert p.argv == [sys.executable, '-m', s.module, *s.arguments]
    with pytest.raises(ValueError, match='no node of the graph'):
        ComposedNode.from_argv('/x', [sys.executable, '-m', 'os', '--ros-args'])
    with pytest.raises(ValueError, match='python -m'):
        ComposedNode.from_argv('/x', ['ros2', 'run'])


def test_composed_node_refusing_to_start_fails_the_run(tmp_path):
    """A bad parameter of one node: the composed process exits 1 naming that node (as the node's process would)."""
    scenario = load_scenario('circle_step').with_duration(DURATION)
    procs = graph_processes(tmp_path / 'scenario.yaml', scenario, tmp_path, 'lockstep', ['follower'], {})
    specs = [ComposedNode.from_argv(p.name, p.argv) for p in procs]
    bad = next(s for s in specs if s.name == '/follower/plant')
    specs[specs.index(bad)] = ComposedNode(bad.name, bad.module, (*bad.arguments, '-p', 'steps:=-3'))
    (tmp_path / 'scenario.yaml').write_text(yaml.safe_dump(scenario.source, sort_keys=False))
    write_spec(tmp_path / 'spec.json', specs)
    res = subprocess.run(
        [sys.executable, '-m', 'hybrid_bringup.composed', str(tmp_path / 'spec.json')],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert 'node /follower/plant refuses to start' in res.stderr and 'steps' in res.stderr, res.stderr


def _recorded_commands(bag: Path) -> int:
    """Follower commands in the bag as flushed so far (the recorder flushes every 0.2 s)."""
    from hybrid_bringup.bag_repair import BagRepairError, read_mcap

    files = sorted(bag.glob('*.mcap'))
    try:
        content = read_mcap(files[0]) if files else None
    except (BagRepairError, OSError):
        return 0
    if content is None:
        return 0
    channels = {cid for cid, (_sid, name, _enc) in content.channels.items() if name == '/follower/joint_command'}
    return sum(1 for cid, _t, _data in content.messages if cid in channels)


def test_sigint_to_composed_run_writes_incomplete_metrics(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen(
        [sys.executable, str(RUN_ALL), '--scenario', 'circle_step', '--duration', '20', '--out', str(out)]
        + ['--no-plots', '--compose', '--domain-id', os.environ['ROS_DOMAIN_ID']],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    log = out / 'logs' / 'composed.log'
    deadline = time.monotonic() + 120
    while not (log.exists() and 'publishing t_0' in log.read_text()):  # progress, not wall time
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, 'the composed graph did not start'
        time.sleep(0.05)
    while _recorded_commands(out / 'bag') < 30:  # mid-run, whatever the machine's speed
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, 'fewer than 30 follower commands in the bag after 120 s'
        time.sleep(0.1)
    pids = json.loads((out / 'logs' / 'pids.json').read_text())
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and 'interrupted by SIGINT' in err, err
    assert 'closed cleanly' in err and not (out / 'bag.partial').exists(), err
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['complete'] is False and 0 < metrics['duration_s'] < 20.0, metrics
    time.sleep(0.5)
    for pid in set(pids.values()):
        assert not Path(f'/proc/{pid}').exists() or 'State:\tZ' in Path(f'/proc/{pid}/status').read_text()
