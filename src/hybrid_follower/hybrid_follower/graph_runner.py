"""Run a scenario through the multi-process node graph: every node its own OS process.

A small commander in the nav2_simple_commander style: :class:`GraphRun` starts the processes
with an isolated ROS environment (LOCALHOST discovery, its own ``ROS_DOMAIN_ID``), waits for the
lockstep coordinator to finish (timeout-bounded), stops everything by PID (SIGINT, then SIGKILL
after a grace period; no orphans), and then analyses the bag. Any node that exits early or
non-zero fails the run with its name and the tail of its log.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from hybrid_follower.scenario import Scenario

GRACE_S = 5.0


class GraphRunError(RuntimeError):
    """A node of the graph failed or the run timed out; the message names the node."""


@dataclass
class NodeProcess:
    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen | None = None
    log: Any = field(default=None, repr=False)

    def start(self, env: dict[str, str]) -> None:
        self.log = open(self.log_path, 'w')
        self.process = subprocess.Popen(self.argv, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL)

    def returncode(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def tail(self, lines: int = 15) -> str:
        try:
            return '\n'.join(self.log_path.read_text().splitlines()[-lines:])
        except OSError:
            return ''


def isolated_env(domain_id: int | None = None, subnet: bool = False) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET' if subnet else 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else 10 + os.getpid() % 90)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _ros(module: str, namespace: str | None, params: dict[str, Any]) -> list[str]:
    argv = [sys.executable, '-m', module, '--ros-args']
    if namespace:
        argv += ['-r', f'__ns:=/{namespace}']
    for k, v in params.items():
        if isinstance(v, list):
            v = '[' + ','.join(f"'{x}'" if isinstance(x, str) else str(x) for x in v) + ']'
        argv += ['-p', f'{k}:={v}']
    return argv


def follower_namespaces(count: int) -> list[str]:
    return ['follower'] if count == 1 else [f'follower_{i + 1}' for i in range(count)]


def graph_processes(scenario_file: Path, scenario: Scenario, out_dir: Path, mode: str, followers: list[str],
                    info: dict[str, Any]) -> list[NodeProcess]:
    logs = out_dir / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    sf = str(scenario_file)
    plants = ['leader', *followers]
    procs = [NodeProcess('recorder', [sys.executable, '-m', 'hybrid_follower.recorder', str(out_dir / 'bag'),
                                      '--followers', *followers, '--info', json.dumps(info)],
                         logs / 'recorder.log')]
    rt_steps = scenario.steps if mode == 'realtime' else 0
    procs.append(NodeProcess('leader_plant', _ros('arm_sim.plant_node', 'leader',
                                                  {'scenario_file': sf, 'arm': 'leader', 'clock_mode': mode,
                                                   'steps': rt_steps}),
                             logs / 'leader_plant.log'))
    procs.append(NodeProcess('leader_controller', _ros('hybrid_leader.leader_node', 'leader',
                                                       {'scenario_file': sf, 'clock_mode': mode}),
                             logs / 'leader_controller.log'))
    for ns in followers:
        procs.append(NodeProcess(f'{ns}_plant', _ros('arm_sim.plant_node', ns,
                                                     {'scenario_file': sf, 'arm': 'follower', 'clock_mode': mode,
                                                      'joint_name_prefix': f'{ns}_joint_', 'steps': rt_steps}),
                                 logs / f'{ns}_plant.log'))
        procs.append(NodeProcess(f'{ns}_sensor', _ros('wall_sensor.sensor_node', ns,
                                                      {'scenario_file': sf, 'clock_mode': mode}),
                                 logs / f'{ns}_sensor.log'))
        procs.append(NodeProcess(f'{ns}_controller', _ros('hybrid_follower.follower_node', ns,
                                                          {'scenario_file': sf, 'follower_namespace': ns,
                                                           'leader_namespace': 'leader', 'clock_mode': mode}),
                                 logs / f'{ns}_controller.log'))
    # Subscribers of /clock: every plant and the recorder. In realtime the coordinator only sends the
    # common start signal t_0 once everything is matched.
    procs.append(NodeProcess('lockstep_clock', _ros('arm_sim.clock_node', None, {
        'period': scenario.control_period, 'steps': scenario.steps, 'plants': plants,
        'expected_clock_subscribers': len(plants) + 1, 'start_only': mode == 'realtime'}),
        logs / 'lockstep_clock.log'))
    return procs


class GraphRun:
    """Start, supervise and stop one graph run."""

    def __init__(self, processes: list[NodeProcess], env: dict[str, str]) -> None:
        self.processes = processes
        self.env = env
        self._stopping = False

    def start(self) -> None:
        for p in self.processes:
            p.start(self.env)

    def wait(self, finishers: set[str], timeout: float) -> None:
        """Block until every process named in ``finishers`` has exited 0 (the lockstep clock, or the
        realtime plants after their steps); any other exit, or a finisher's failure, fails the run."""
        t0 = time.monotonic()
        while True:
            done = set()
            for p in self.processes:
                rc = p.returncode()
                if rc is None:
                    continue
                if p.name in finishers and rc == 0:
                    done.add(p.name)
                    continue
                raise GraphRunError(f'node {p.name} exited with status {rc} before the run finished:\n{p.tail()}')
            if done == finishers:
                return
            if time.monotonic() - t0 > timeout:
                raise GraphRunError(f'run timed out after {timeout:.0f} s ({sorted(finishers - done)} did not '
                                    'finish); see the logs/ folder')
            time.sleep(0.05)

    def stop(self) -> dict[str, int | None]:
        """SIGINT everyone (recorder last), SIGKILL what is still alive after the grace period."""
        order = [p for p in self.processes if p.name != 'recorder'] + [p for p in self.processes
                                                                         if p.name == 'recorder']
        for group in (order[:-1], order[-1:]):
            for p in group:
                if p.returncode() is None:
                    p.process.send_signal(signal.SIGINT)
            deadline = time.monotonic() + GRACE_S
            for p in group:
                if p.process is None:
                    continue
                try:
                    p.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    p.process.kill()
                    p.process.wait()
        for p in self.processes:
            if p.log:
                p.log.close()
        return {p.name: p.returncode() for p in self.processes}


def run_graph(scenario: Scenario, out_dir: Path, mode: str = 'lockstep', plots: bool = True, followers: int = 1,
              domain_id: int | None = None, timeout: float | None = None) -> dict[str, Any]:
    """Run ``scenario`` through the node graph, record the bag, analyse it; returns the metrics."""
    from hybrid_follower.analysis import compute_metrics, write_run_outputs
    from hybrid_follower.bag_analysis import loop_wall_time, realtime_timing, status_counters, timeseries_from_bag

    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = out_dir / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(scenario.source, sort_keys=False))
    namespaces = follower_namespaces(followers)
    env = isolated_env(domain_id)
    print(f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
          f' (echo topics from another shell with the same two variables)', flush=True)
    info = {'scenario': scenario.name, 'mode': mode, 'followers': namespaces, 'domain_id': int(env['ROS_DOMAIN_ID'])}
    run = GraphRun(graph_processes(scenario_file, scenario, out_dir, mode, namespaces, info), env)
    interrupted: list[int] = []

    def on_signal(signum, _frame):
        interrupted.append(signum)
        raise KeyboardInterrupt
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.perf_counter()
    try:
        run.start()
        finishers = {'lockstep_clock'}
        if mode == 'realtime':
            finishers |= {f'{ns}_plant' for ns in ['leader', *namespaces]}
        run.wait(finishers, timeout or max(120.0, 20 * scenario.duration))
        wall = time.perf_counter() - t0
    except KeyboardInterrupt:
        run.stop()
        raise GraphRunError(f'interrupted by signal {interrupted[-1] if interrupted else "SIGINT"}; '
                            f'bag so far in {out_dir / "bag"}') from None
    except GraphRunError:
        run.stop()
        raise
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    codes = run.stop()
    if codes.get('recorder') not in (0, None):
        raise GraphRunError(f'node recorder exited with status {codes["recorder"]}; the bag may be incomplete')
    ts = timeseries_from_bag(out_dir / 'bag', scenario, namespaces[0])
    dropped, saturated = status_counters(out_dir / 'bag', namespaces)
    loop = loop_wall_time(out_dir / 'bag')
    metrics = compute_metrics(ts, scenario, mode=mode, wall_time_s=loop if loop else wall, dropped_messages=dropped,
                              saturated_steps=saturated)
    metrics['followers'] = len(namespaces)
    if len(namespaces) > 1:
        metrics['per_follower'] = {}
        for ns in namespaces:
            m = compute_metrics(timeseries_from_bag(out_dir / 'bag', scenario, ns), scenario, mode=mode,
                                wall_time_s=metrics['wall_time_s'])
            metrics['per_follower'][ns] = {k: m[k] for k in ('rms_position_error_m', 'force_error_rms_N',
                                                             'peak_force_N', 'first_contact_time_s')}
    metrics['total_wall_time_s'] = wall  # including process start-up and discovery
    if mode == 'realtime':
        metrics['realtime'] = realtime_timing(out_dir / 'bag', ['leader', *namespaces], scenario.control_period)
    write_run_outputs(ts, scenario, out_dir, metrics, plots=plots)
    return metrics
