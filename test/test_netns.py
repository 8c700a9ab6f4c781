"""A follower on another host: the leader side and the follower side of a realtime graph in two network
namespaces joined by a veth pair, discovering each other over that link only.

Two namespaces stand in for two machines: each has its own network stack (loopback and one end of the veth
pair, a /30 subnet, a multicast route for DDS discovery on the link, no default route: nothing can leave them,
and the veth pair is joined to nothing else). Every node process is started as the graph runner builds it
(:func:`hybrid_bringup.graph_runner.graph_processes`), prefixed with ``ip netns exec``: the leader's plant and
controller, the coordinator and the recorder in one namespace, the follower's plant, wrist sensor and
controller in the other, at SCHED_FIFO priority :data:`RT_PRIORITY`. The environment is the multi-host one
(``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, :func:`hybrid_bringup.processes.isolated_env` with ``subnet=True``)
plus ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: on one machine Fast DDS would otherwise pass data through shared
memory, and this test is about the network.

Checks: the run completes (start barrier and t_0 across the link), the link carried the traffic (veth
counters), the follower's states reach the recorder on the leader's side, the follower controller steps at
100 Hz and computes step k within a period of the leader plant's tick k on the other side (the nodes' loop
timing, one monotonic clock for both namespaces), it used leader samples of the current step (its reported
leader age), and it tracks the leader. Skipped, with the reason, where namespaces cannot be created (not root, no
``ip``, EPERM in a container).
"""

import json
import os
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

SCENARIO = 'extra/circle_free_near'  # no contact, no violent start (circle_zero_force's pi-rad start diverged here
# in a busy suite run: config/scenarios/extra/circle_free_near.yaml says why)
DURATION_S = 8.0  # realtime; the tracking metrics start at t = 5 s
DOMAIN_ID = 171
LEADER_SIDE = frozenset({'/recorder', '/leader/plant', '/leader/controller', '/coordinator'})
"""The node processes in the leader's namespace (the follower's plant, sensor and controller are in the other)."""
RT_PRIORITY = 20
"""SCHED_FIFO priority of the nodes (as ``run_all.py --rt-priority``; without the privilege they warn and run
normally): this test is about the link, and on a machine shared with other work a realtime graph at normal
priority misses periods (stall-proof realtime is test_stalls.py's subject)."""
MIN_LINK_BYTES = 500_000
"""The follower side received at least this much over the veth in the run (measured 1.5 MB for 8 s)."""
MAX_TRACKING_RMS_M = 0.01
"""RMS position error of the follower on its position axes after 5 s (realtime over the link)."""


@dataclass(frozen=True)
class Link:
    """Two network namespaces joined by a veth pair: names, the veth ends, the addresses."""

    leader_ns: str
    follower_ns: str
    leader_if: str
    follower_if: str
    leader_ip: str
    follower_ip: str

    def exec_prefix(self, ns: str) -> list[str]:
        return ['ip', 'netns', 'exec', ns]

    def rx_bytes(self, ns: str, interface: str) -> int:
        out = _ip('-n', ns, '-s', '-j', 'link', 'show', interface)
        return int(json.loads(out)[0]['stats64']['rx']['bytes'])


def _ip(*args: str) -> str:
    res = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=10)
    if res.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {res.stderr.strip() or res.returncode}')
    return res.stdout


@pytest.fixture
def link() -> Iterator[Link]:
    """The two namespaces and the veth pair; removed afterwards (deleting a namespace deletes its veth end)."""
    if shutil.which('ip') is None:
        pytest.skip('no `ip` command (iproute2): cannot create network namespaces')
    if os.geteuid() != 0:
        pytest.skip('not root: creating network namespaces needs CAP_SYS_ADMIN')
    tag = str(os.getpid() % 100000)
    net = f'10.231.{os.getpid() % 250}'
    lk = Link(f'hyb{tag}l', f'hyb{tag}f', f'vh{tag}l', f'vh{tag}f', f'{net}.1', f'{net}.2')
    created: list[str] = []
    try:
        for ns in (lk.leader_ns, lk.follower_ns):
            try:
                _ip('netns', 'add', ns)
            except RuntimeError as exc:
                pytest.skip(f'cannot create a network namespace here ({exc})')
            created.append(ns)
        _ip('link', 'add', lk.leader_if, 'type', 'veth', 'peer', 'name', lk.follower_if)
        sides = ((lk.leader_ns, lk.leader_if, lk.leader_ip), (lk.follower_ns, lk.follower_if, lk.follower_ip))
        for ns, interface, address in sides:
            _ip('link', 'set', interface, 'netns', ns)
            _ip('-n', ns, 'addr', 'add', f'{address}/30', 'dev', interface)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'link', 'set', interface, 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', interface)  # DDS discovery multicast, on the link
        yield lk
    finally:
        for ns in created:
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, timeout=10)


def test_namespaces_have_no_route_off_the_link(link):
    for ns in (link.leader_ns, link.follower_ns):
        routes = _ip('-n', ns, 'route', 'show')
        assert 'default' not in routes, routes
        subnet = f'{link.leader_ip.rsplit(".", 1)[0]}.0/30'
        assert {line.split()[0] for line in routes.splitlines()} == {subnet, '224.0.0.0/4'}, routes


def _graph(link: Link, out: Path):
    import yaml
    from hybrid_bringup.graph_runner import graph_processes
    from hybrid_bringup.processes import GraphRun, isolated_env
    from hybrid_bringup.scenario import load_scenario
    from hybrid_common.graph import GraphOptions
    from hybrid_common.loop_timing import RT_PRIORITY_ENV
    from hybrid_common.start_barrier import GRAPH_ENV, GraphDescription

    scenario = load_scenario(SCENARIO).with_duration(DURATION_S)
    out.mkdir(parents=True)
    scenario_file = out / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(scenario.source, sort_keys=False))
    info = {'scenario': scenario.name, 'mode': 'realtime', 'followers': ['follower'], 'domain_id': DOMAIN_ID}
    processes = graph_processes(scenario_file, scenario, out, 'realtime', ['follower'], info)
    for p in processes:
        p.argv = [*link.exec_prefix(link.leader_ns if p.name in LEADER_SIDE else link.follower_ns), *p.argv]
    env = isolated_env(DOMAIN_ID, subnet=True)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'  # no shared memory between the "hosts"
    env[RT_PRIORITY_ENV] = str(RT_PRIORITY)
    env[GRAPH_ENV] = GraphDescription('leader', ('follower',), GraphOptions(clock_mode='realtime')).to_json()
    return scenario, GraphRun(processes, env, pid_file=out / 'logs' / 'pids.json')


def _recorded_steps(bag: Path, topic: str) -> int:
    """Distinct steps recorded on ``topic``."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        messages = reader.messages(connections=conns)
        stamps = [store.deserialize_cdr(raw, c.msgtype).header.stamp for c, _ts, raw in messages]
    return len({(t.sec, t.nanosec) for t in stamps})


def _cross_link_timing(bag: Path) -> tuple[float, np.ndarray]:
    """The follower controller's step rate [Hz] and, per step, the time from the leader plant's tick to the
    follower controller's computation of that step [s] (both on CLOCK_MONOTONIC: one kernel, one clock, so
    the difference is a true one-way figure across the link), from the nodes' loop timing rows."""
    from hybrid_analysis.bag_analysis import loop_timing_rows

    rows = loop_timing_rows(bag)
    follower = rows['/follower/controller_loop_timing'][1]
    leader = rows['/leader/plant_loop_timing'][1]
    rate = (follower[-1, 0] - follower[0, 0]) / (follower[-1, 1] - follower[0, 1])
    _, i, j = np.intersect1d(follower[:, 0], leader[:, 0], return_indices=True)
    return float(rate), follower[i, 1] - leader[j, 1]


def test_follower_in_another_namespace_synchronises_at_100_hz(link, tmp_path):
    from hybrid_analysis.bag_analysis import follower_reports
    from hybrid_analysis.pipeline import analyse_recording
    from hybrid_bringup.graph_runner import GraphRecording
    from hybrid_bringup.processes import supervise

    out = tmp_path / 'run'
    scenario, run = _graph(link, out)
    before = link.rx_bytes(link.follower_ns, link.follower_if)
    finishers = {'/coordinator', '/leader/plant', '/follower/plant'}
    failure, wall, codes = supervise(run, finishers, timeout=180.0)
    assert failure is None, failure
    assert codes['/recorder'] == 0, codes
    crossed = link.rx_bytes(link.follower_ns, link.follower_if) - before
    assert crossed > MIN_LINK_BYTES, crossed  # the leader's data reached the follower over the veth

    bag = out / 'bag'
    steps = _recorded_steps(bag, '/follower/joint_states')  # recorded on the leader's side of the link
    rate, delay = _cross_link_timing(bag)
    ages = [r.leader_age_s for r in follower_reports(bag, 'follower') if r.step > 0 and np.isfinite(r.leader_age_s)]
    metrics = analyse_recording(GraphRecording(bag, ['follower'], 'realtime', wall), scenario, out, plots=False)
    print(
        f'\nfollower across a veth link: {crossed / 1e6:.1f} MB received, {steps} of {scenario.steps + 1} states'
        f' recorded, follower steps at {rate:.2f} Hz, leader tick -> follower step {1e3 * np.median(delay):.2f} ms'
        f' (p95 {1e3 * np.percentile(delay, 95):.2f}), median leader age {1e3 * np.median(ages):.1f} ms,'
        f' RMS position error {1e3 * metrics["rms_position_error_m"]:.2f} mm'
    )
    assert steps >= scenario.steps // 2, (steps, scenario.steps)  # loose: a loaded machine skips ticks
    assert 95.0 < rate < 105.0, rate  # the follower side steps at 100 Hz
    assert len(delay) >= scenario.steps // 2 and np.median(delay) < scenario.control_period, np.median(delay)
    assert ages and np.median(ages) <= 2 * scenario.control_period, ages  # leader samples of the current step
    assert metrics['rms_position_error_m'] < MAX_TRACKING_RMS_M, metrics['rms_position_error_m']
