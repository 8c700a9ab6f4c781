"""Run a scenario through the multi-process node graph: every node its own OS process.

A small commander in the nav2_simple_commander style: :class:`~hybrid_bringup.processes.GraphRun`
starts the processes with an isolated ROS environment (LOCALHOST discovery, its own ``ROS_DOMAIN_ID``),
waits for the coordinator to finish (timeout-bounded), stops everything by PID (SIGINT, then
SIGKILL after a grace period; no orphans), and then completes the bag: salvaged if the recorder died,
and, after a completed run, with the robot description and frames added
(:func:`hybrid_bringup.robot_frames.add_robot_frames`).
Any node that exits early or non-zero fails the run with its name, how it ended (status or signal)
and the tail of its log. This module builds the graph's processes; their supervision is
:mod:`hybrid_bringup.processes`.

Names: one scheme for nodes, processes and logs. Every node is named by its role
(:mod:`hybrid_common.graph`): ``/<arm>/plant``, ``/<arm>/controller``, ``/<follower>/sensor``,
``/coordinator``, ``/recorder`` (set here with ``-r __node:=<role>``); a process has its node's name
(``logs/pids.json``, error messages), and its log is ``logs/<arm>/<role>.log`` (``logs/coordinator.log``,
``logs/recorder.log``). The realtime metrics are keyed by the same names.

Start barrier: every process gets the graph in ``HYBRID_GRAPH`` (:mod:`hybrid_common.start_barrier`)
and the coordinator waits for all of them to be matched before it publishes t_0.

Composed (``compose=True``, ``run_all.py --compose``): the same nodes, built from the same command lines,
as node objects in one process ``/composed`` on one executor (:mod:`hybrid_bringup.composed`; its log is
``logs/composed.log``); it is supervised, stopped and salvaged as the recorder's process is, and
``logs/pids.json`` maps it and each of its nodes to its PID (:meth:`GraphRun.node_pids`).

Process faults
    * The PIDs are written to ``logs/pids.json`` as they start (for operators and tests).
    * A node that dies (e.g. SIGKILL) is noticed within :data:`~hybrid_bringup.processes.POLL_S`; the
      others are stopped with SIGINT (recorder last, so it records until everything else is down and
      closes the bag), and the run fails naming the node.
    * SIGINT/SIGTERM to the runner: the same clean stop; further signals during the stop are
      ignored so it always completes. The error is then :class:`GraphRunInterrupted`, which carries
      the recording (the closed bag of the part that ran) for the analysis. On Linux
      every child also gets ``PR_SET_PDEATHSIG`` = SIGTERM, so even a SIGKILLed runner leaves no orphans.
    * A recorder that died without closing the bag (no summary, no ``metadata.yaml``): the bag is
      rebuilt from its flushed chunks (:mod:`hybrid_bringup.bag_repair`), and the error says so.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from hybrid_common.graph import CONTROLLER, COORDINATOR, PLANT, RECORDER, SENSOR, GraphOptions
from hybrid_common.loop_timing import RT_PRIORITY_ENV
from hybrid_common.start_barrier import GRAPH_ENV, GraphDescription

from hybrid_bringup.processes import COMPOSED_PROCESS, GraphRun, GraphRunError, NodeProcess, isolated_env, supervise
from hybrid_bringup.scenario import Scenario

__all__ = [
    'GraphRecording',
    'GraphRunError',
    'GraphRunInterrupted',
    'composed_process',
    'estimate_bag_bytes',
    'follower_namespaces',
    'graph_processes',
    'node_name',
    'record_graph',
]


@dataclass(frozen=True)
class GraphRecording:
    """What :func:`record_graph` leaves: the closed bag, the follower namespaces, the mode, the wall time."""

    bag: Path
    namespaces: list[str]
    mode: str
    wall_time_s: float  # from the first process start to the end of the run (start-up and discovery included)
    complete: bool = True  # False: the run was interrupted (SIGINT/SIGTERM); the bag holds the part that ran


class GraphRunInterrupted(GraphRunError):
    """The run was ended by SIGINT/SIGTERM; ``recording`` is the (closed, completed) bag of the part that ran,
    ``metrics`` what its analysis found (set by ``hybrid_analysis.pipeline.run_graph``; None: not analysed)."""

    def __init__(self, message: str, recording: GraphRecording) -> None:
        super().__init__(message)
        self.recording = recording
        self.metrics: dict[str, Any] | None = None


def node_name(role: str, namespace: str | None = None) -> str:
    """A node's (and its process's) name: ``/<namespace>/<role>``, or ``/<role>`` for the coordinator and recorder."""
    return f'/{namespace.strip("/")}/{role}' if namespace else f'/{role}'


def _log(logs: Path, role: str, namespace: str | None = None) -> Path:
    """``logs/<namespace>/<role>.log`` (``logs/<role>.log`` for the coordinator and the recorder)."""
    folder = logs / namespace.strip('/') if namespace else logs
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f'{role}.log'


def estimate_bag_bytes(steps: int, followers: int = 1) -> int:
    """Size of a lockstep bag (measured ~1.3 kB per step for the leader plus ~2.6 kB per follower,
    MCAP framing included), with a factor 2 margin: what the output folder must have free."""
    return int(2 * steps * (1300 + 2600 * followers)) + (1 << 20)


def ros_command(module: str, namespace: str | None, params: dict[str, Any], role: str) -> list[str]:
    """The command line of a node: its module, namespace, node name (the ``role``) and parameters."""
    argv = [sys.executable, '-m', module, '--ros-args', '-r', f'__node:={role}']
    if namespace:
        argv += ['-r', f'__ns:=/{namespace}']
    for k, v in params.items():
        if isinstance(v, list):
            v = '[' + ','.join(f"'{x}'" if isinstance(x, str) else str(x) for x in v) + ']'
        argv += ['-p', f'{k}:={v}']
    return argv


def follower_namespaces(count: int) -> list[str]:
    return ['follower'] if count == 1 else [f'follower_{i + 1}' for i in range(count)]


def graph_processes(
    scenario_file: Path, scenario: Scenario, out_dir: Path, mode: str, followers: list[str], info: dict[str, Any]
) -> list[NodeProcess]:
    """Every node of the graph (not started), in start order: recorder, leader, followers, lockstep clock."""
    logs = out_dir / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    sf = str(scenario_file)
    rt_steps = scenario.steps if mode == 'realtime' else 0
    procs = [_recorder_process(out_dir, logs, mode, scenario.plant.engine, followers, info)]
    procs += _leader_processes(sf, logs, mode, rt_steps)
    for ns in followers:
        procs += _follower_processes(sf, logs, mode, rt_steps, ns)
    procs.append(_clock_process(scenario, logs, mode, ['leader', *followers]))
    return procs


def _recorder_process(
    out_dir: Path, logs: Path, mode: str, engine: str, followers: list[str], info: dict[str, Any]
) -> NodeProcess:
    """The recorder, writing ``out_dir/bag`` (the topics of the clock ``mode`` and the plant ``engine``)."""
    return NodeProcess(
        node_name(RECORDER),
        [
            sys.executable,
            '-m',
            'hybrid_bringup.recorder',
            str(out_dir / 'bag'),
            '--followers',
            *followers,
            '--clock-mode',
            mode,
            '--plant-engine',
            engine,
            '--info',
            json.dumps(info),
        ],
        _log(logs, RECORDER),
    )


def _leader_processes(sf: str, logs: Path, mode: str, rt_steps: int) -> list[NodeProcess]:
    """The leader's plant and controller."""
    ns = 'leader'
    return [
        NodeProcess(
            node_name(PLANT, ns),
            ros_command(
                'arm_sim.plant_node',
                ns,
                {'scenario_file': sf, 'arm': 'leader', 'clock_mode': mode, 'steps': rt_steps},
                PLANT,
            ),
            _log(logs, PLANT, ns),
        ),
        NodeProcess(
            node_name(CONTROLLER, ns),
            ros_command('hybrid_leader.leader_node', ns, {'scenario_file': sf, 'clock_mode': mode}, CONTROLLER),
            _log(logs, CONTROLLER, ns),
        ),
    ]


def _follower_processes(sf: str, logs: Path, mode: str, rt_steps: int, ns: str) -> list[NodeProcess]:
    """Follower ``ns``'s plant, wall sensor and controller."""
    return [
        NodeProcess(
            node_name(PLANT, ns),
            ros_command(
                'arm_sim.plant_node',
                ns,
                {'scenario_file': sf, 'arm': 'follower', 'clock_mode': mode, 'steps': rt_steps},
                PLANT,
            ),
            _log(logs, PLANT, ns),
        ),
        NodeProcess(
            node_name(SENSOR, ns),
            ros_command('wall_sensor.sensor_node', ns, {'scenario_file': sf, 'clock_mode': mode}, SENSOR),
            _log(logs, SENSOR, ns),
        ),
        NodeProcess(
            node_name(CONTROLLER, ns),
            ros_command(
                'hybrid_follower.follower_node',
                ns,
                {'scenario_file': sf, 'follower_namespace': ns, 'leader_namespace': 'leader', 'clock_mode': mode},
                CONTROLLER,
            ),
            _log(logs, CONTROLLER, ns),
        ),
    ]


def _clock_process(scenario: Scenario, logs: Path, mode: str, plants: list[str]) -> NodeProcess:
    """The coordinator.

    It waits for every reader the graph specification lists for the scenario's plant engine (the
    recorder included) and for every node at the start barrier; then it publishes t_0 (lockstep:
    and every further step; realtime: the common start signal, then /clock at the control rate).
    """
    return NodeProcess(
        node_name(COORDINATOR),
        ros_command(
            'arm_sim.clock_node',
            None,
            {
                'period': scenario.control_period,
                'steps': scenario.steps,
                'plants': plants,
                'leader': 'leader',
                'recorder': True,
                'plant_engine': scenario.plant.engine,
                'clock_mode': mode,
                'start_barrier': True,
            },
            COORDINATOR,
        ),
        _log(logs, COORDINATOR),
    )


def record_graph(
    scenario: Scenario,
    out_dir: Path,
    mode: str = 'lockstep',
    followers: int = 1,
    domain_id: int | None = None,
    timeout: float | None = None,
    rt_priority: int = 0,
    compose: bool = False,
) -> GraphRecording:
    """Run ``scenario`` through the node graph and record the bag into ``out_dir/bag``.

    Raises :class:`GraphRunError` (naming the node or step that failed, and what the bag holds) unless
    the run completed and the recorder closed the bag; :class:`GraphRunInterrupted` (with the recording
    of the part that ran) when SIGINT/SIGTERM ended it. The bag of a completed run gets the robot
    description and frames (:func:`hybrid_bringup.robot_frames.add_robot_frames`, 1-2 s for 20 s of
    lockstep); a failed or interrupted run is left at once, its error says how to add them. The analysis
    is :func:`hybrid_analysis.pipeline.run_graph`.

    ``rt_priority`` (realtime mode): SCHED_FIFO priority of every node, the recorder's 10 below
    (``HYBRID_RT_PRIORITY``, see :func:`hybrid_common.node_runner.tune_process`); 0 = normal scheduling.

    ``compose``: every node in one process on one executor (:func:`composed_process`; with ``rt_priority``
    the recorder shares the nodes' priority) instead of a process per node; the same nodes, topics, bag.
    """
    namespaces = follower_namespaces(followers)
    run = _prepare_run(scenario, out_dir, mode, namespaces, domain_id, rt_priority, compose)
    finishers = {node_name(COORDINATOR)}
    if mode == 'realtime':  # the realtime plants finish after their steps, as the coordinator's clock does
        finishers |= {node_name(PLANT, ns) for ns in ['leader', *namespaces]}
    if compose:  # the composed process exits 0 once its finisher nodes are done
        finishers = {COMPOSED_PROCESS}
    failure, wall, codes = supervise(run, finishers, timeout or max(120.0, 20 * scenario.duration))
    recorder = COMPOSED_PROCESS if compose else node_name(RECORDER)
    opens, bag_note = _check_bag(out_dir / 'bag', codes.get(recorder))
    if opens and failure is None:
        bag_note += _add_frames(out_dir / 'bag', scenario, namespaces)
    elif opens:  # a failed or interrupted run ends as fast as it can; the frames can be added later
        bag_note += f'; robot frames not added (python -m hybrid_bringup.robot_frames {out_dir / "bag"} adds them)'
    recording = GraphRecording(out_dir / 'bag', namespaces, mode, wall, complete=failure is None)
    if run.interrupted_by is not None:
        raise GraphRunInterrupted(f'{failure}\n{run.stop_note()}; {bag_note}', recording)
    if failure is not None:
        raise GraphRunError(f'{failure}\n{run.stop_note()}; {bag_note}')
    if codes.get(recorder) not in (0, None):
        raise GraphRunError(f'node {recorder} exited with status {codes[recorder]}; {bag_note}')
    return recording


def _add_frames(bag: Path, scenario: Scenario, namespaces: list[str]) -> str:
    """:func:`~hybrid_bringup.robot_frames.add_robot_frames`; '' or a note of why the bag has no frames."""
    from hybrid_bringup.robot_frames import add_robot_frames

    try:
        add_robot_frames(bag, scenario, namespaces)
    except Exception as exc:  # the bag (restored by rewrite_bag) is worth more than its frames
        return f' (robot frames not added: {type(exc).__name__}: {exc})'
    return ''


def composed_process(processes: list[NodeProcess], logs: Path, mode: str) -> NodeProcess:
    """One process running every node of ``processes`` as its own node on one executor
    (:mod:`hybrid_bringup.composed`), built from their command lines (``logs/composed.json``); its log is
    ``logs/composed.log``."""
    from hybrid_bringup.composed import ComposedNode, write_spec

    spec = logs / 'composed.json'
    write_spec(spec, [ComposedNode.from_argv(p.name, p.argv) for p in processes])
    argv = [sys.executable, '-m', 'hybrid_bringup.composed', str(spec)]
    if mode == 'realtime':
        argv.append('--realtime')
    return NodeProcess(COMPOSED_PROCESS, argv, logs / 'composed.log', hosts=tuple(p.name for p in processes))


def _prepare_run(
    scenario: Scenario,
    out_dir: Path,
    mode: str,
    namespaces: list[str],
    domain_id: int | None,
    rt_priority: int,
    compose: bool = False,
) -> GraphRun:
    """The output folder with the scenario file, the isolated environment and the processes (not started)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = out_dir / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(scenario.source, sort_keys=False))
    env = isolated_env(domain_id)
    env[RT_PRIORITY_ENV] = str(rt_priority if mode == 'realtime' else 0)
    options = GraphOptions(clock_mode=mode, plant_engine=scenario.plant.engine)
    env[GRAPH_ENV] = GraphDescription('leader', tuple(namespaces), options).to_json()
    print(
        f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
        f' (echo topics from another shell with the same two variables)',
        flush=True,
    )
    info = {'scenario': scenario.name, 'mode': mode, 'followers': namespaces, 'domain_id': int(env['ROS_DOMAIN_ID'])}
    if compose:
        info['composed'] = True
    processes = graph_processes(scenario_file, scenario, out_dir, mode, namespaces, info)
    if compose:
        processes = [composed_process(processes, out_dir / 'logs', mode)]
    return GraphRun(processes, env, pid_file=out_dir / 'logs' / 'pids.json')


def _check_bag(bag: Path, recorder_status: int | None) -> tuple[bool, str]:
    """Make sure the bag opens (salvage it if the recorder died): (it opens, a one-line note for the error message)."""
    from hybrid_bringup.bag_repair import BagRepairError, bag_opens, salvage_bag

    if not bag.exists():
        return False, f'no bag was written ({bag} missing)'
    if bag_opens(bag):
        return True, f'the bag recorded so far is in {bag} (closed cleanly)'
    try:
        report = salvage_bag(bag)
    except (BagRepairError, OSError) as exc:
        return False, f'the bag in {bag} is damaged and could not be salvaged: {exc}'
    how = 'killed' if recorder_status is not None and recorder_status < 0 else f'status {recorder_status}'
    return True, f'the recorder did not close the bag ({how}): salvaged into {bag}: {report.summary()}'
