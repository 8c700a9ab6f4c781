"""Run a scenario through the multi-process node graph: every node its own OS process.

A small commander in the nav2_simple_commander style: :class:`GraphRun` starts the processes
with an isolated ROS environment (LOCALHOST discovery, its own ``ROS_DOMAIN_ID``), waits for the
lockstep coordinator to finish (timeout-bounded), stops everything by PID (SIGINT, then SIGKILL
after a grace period; no orphans), and then analyses the bag. Any node that exits early or
non-zero fails the run with its name, how it ended (status or signal) and the tail of its log.

Process faults
    * The PIDs are written to ``logs/pids.json`` as they start (for operators and tests).
    * A node that dies (e.g. SIGKILL) is noticed within :data:`POLL_S`; the others are stopped with
      SIGINT (recorder last, so it records until everything else is down and closes the bag), and
      the run fails naming the node.
    * SIGINT/SIGTERM to the runner: the same clean stop; further signals during the stop are
      ignored so it always completes. On Linux every child also gets ``PR_SET_PDEATHSIG`` =
      SIGTERM, so even a SIGKILLed runner leaves no orphans.
    * A recorder that died without closing the bag (no summary, no ``metadata.yaml``): the bag is
      rebuilt from its flushed chunks (:mod:`hybrid_bringup.bag_repair`), and the error says so.
"""

from __future__ import annotations

import ctypes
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
from hybrid_common.loop_timing import RT_PRIORITY_ENV

from hybrid_bringup.scenario import Scenario

GRACE_S = 2.0  # SIGINT -> SIGKILL for the nodes (they hold nothing that needs flushing)
RECORDER_GRACE_S = 5.0  # the recorder closes the bag: it gets longer
POLL_S = 0.05  # supervision period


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
        self.process = subprocess.Popen(
            self.argv,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
        )

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def returncode(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def how_it_ended(self) -> str:
        rc = self.returncode()
        if rc is None:
            return 'is running'
        if rc < 0:
            try:
                return f'was killed by {signal.Signals(-rc).name}'
            except ValueError:
                return f'was killed by signal {-rc}'
        return f'exited with status {rc}'

    def tail(self, lines: int = 15) -> str:
        try:
            return '\n'.join(self.log_path.read_text().splitlines()[-lines:])
        except OSError:
            return ''


@dataclass(frozen=True)
class GraphRecording:
    """What :func:`record_graph` leaves: the closed bag, the follower namespaces, the mode, the wall time."""

    bag: Path
    namespaces: list[str]
    mode: str
    wall_time_s: float  # from the first process start to the end of the run (start-up and discovery included)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the runner dies (Linux ``PR_SET_PDEATHSIG``)."""
    if sys.platform.startswith('linux'):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass


def estimate_bag_bytes(steps: int, followers: int = 1) -> int:
    """Size of a lockstep bag (measured ~1.3 kB per step for the leader plus ~2.6 kB per follower,
    MCAP framing included), with a factor 2 margin: what the output folder must have free."""
    return int(2 * steps * (1300 + 2600 * followers)) + (1 << 20)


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


def graph_processes(
    scenario_file: Path, scenario: Scenario, out_dir: Path, mode: str, followers: list[str], info: dict[str, Any]
) -> list[NodeProcess]:
    logs = out_dir / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    sf = str(scenario_file)
    plants = ['leader', *followers]
    procs = [
        NodeProcess(
            'recorder',
            [
                sys.executable,
                '-m',
                'hybrid_bringup.recorder',
                str(out_dir / 'bag'),
                '--followers',
                *followers,
                '--clock-mode',
                mode,
                '--info',
                json.dumps(info),
            ],
            logs / 'recorder.log',
        )
    ]
    rt_steps = scenario.steps if mode == 'realtime' else 0
    procs.append(
        NodeProcess(
            'leader_plant',
            _ros(
                'arm_sim.plant_node',
                'leader',
                {'scenario_file': sf, 'arm': 'leader', 'clock_mode': mode, 'steps': rt_steps},
            ),
            logs / 'leader_plant.log',
        )
    )
    procs.append(
        NodeProcess(
            'leader_controller',
            _ros('hybrid_leader.leader_node', 'leader', {'scenario_file': sf, 'clock_mode': mode}),
            logs / 'leader_controller.log',
        )
    )
    for ns in followers:
        procs.append(
            NodeProcess(
                f'{ns}_plant',
                _ros(
                    'arm_sim.plant_node',
                    ns,
                    {
                        'scenario_file': sf,
                        'arm': 'follower',
                        'clock_mode': mode,
                        'joint_name_prefix': f'{ns}_joint_',
                        'steps': rt_steps,
                    },
                ),
                logs / f'{ns}_plant.log',
            )
        )
        procs.append(
            NodeProcess(
                f'{ns}_sensor',
                _ros('wall_sensor.sensor_node', ns, {'scenario_file': sf, 'clock_mode': mode}),
                logs / f'{ns}_sensor.log',
            )
        )
        procs.append(
            NodeProcess(
                f'{ns}_controller',
                _ros(
                    'hybrid_follower.follower_node',
                    ns,
                    {'scenario_file': sf, 'follower_namespace': ns, 'leader_namespace': 'leader', 'clock_mode': mode},
                ),
                logs / f'{ns}_controller.log',
            )
        )
    # The coordinator waits for every reader the graph specification lists (the recorder included);
    # in realtime it only sends the common start signal t_0 once everything is matched.
    procs.append(
        NodeProcess(
            'lockstep_clock',
            _ros(
                'arm_sim.clock_node',
                None,
                {
                    'period': scenario.control_period,
                    'steps': scenario.steps,
                    'plants': plants,
                    'leader': 'leader',
                    'recorder': True,
                    'start_only': mode == 'realtime',
                },
            ),
            logs / 'lockstep_clock.log',
        )
    )
    return procs


class GraphRun:
    """Start, supervise and stop one graph run."""

    def __init__(self, processes: list[NodeProcess], env: dict[str, str], pid_file: Path | None = None) -> None:
        self.processes = processes
        self.env = env
        self.pid_file = pid_file
        self._stopping = False

    def start(self) -> None:
        for p in self.processes:
            p.start(self.env)
            self._write_pids()

    def pids(self) -> dict[str, int]:
        return {p.name: p.pid for p in self.processes if p.pid is not None}

    def _write_pids(self) -> None:
        if self.pid_file is not None:
            tmp = self.pid_file.with_suffix('.tmp')
            tmp.write_text(json.dumps(self.pids(), indent=2) + '\n')
            tmp.replace(self.pid_file)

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
                self.failed_node = p.name
                raise GraphRunError(
                    f'node {p.name} {p.how_it_ended()} before the run finished (pid {p.pid}, '
                    f'log {p.log_path}):\n{p.tail()}'
                )
            if done == finishers:
                return
            if time.monotonic() - t0 > timeout:
                raise GraphRunError(
                    f'run timed out after {timeout:.0f} s ({sorted(finishers - done)} did not '
                    'finish); see the logs/ folder'
                )
            time.sleep(POLL_S)

    failed_node: str | None = None

    def stop(self) -> dict[str, int | None]:
        """SIGINT everyone (recorder last), SIGKILL what is still alive after the grace period.

        Idempotent; SIGINT/SIGTERM to this process are ignored while it runs, so a second Ctrl-C
        cannot leave orphans. Returns the exit status of every node (negative = killed by signal).
        """
        previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[sig] = signal.signal(sig, signal.SIG_IGN)
            except ValueError:  # not the main thread
                pass
        try:
            recorder = [p for p in self.processes if p.name == 'recorder']
            others = [p for p in self.processes if p.name != 'recorder']
            self.stop_seconds = {}
            self.killed = []
            for group in (others, recorder):
                t0 = time.monotonic()
                for p in group:
                    if p.process is not None and p.returncode() is None:
                        try:
                            p.process.send_signal(signal.SIGINT)
                        except ProcessLookupError:
                            pass
                deadline = t0 + (RECORDER_GRACE_S if group is recorder else GRACE_S)
                for p in group:
                    if p.process is None:
                        continue
                    try:
                        p.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                    except subprocess.TimeoutExpired:
                        p.process.kill()
                        p.process.wait()
                        self.killed.append(p.name)
                self.stop_seconds['recorder' if group is recorder else 'nodes'] = time.monotonic() - t0
            for p in self.processes:
                if p.log:
                    p.log.close()
            return {p.name: p.returncode() for p in self.processes}
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    stop_seconds: dict[str, float] | None = None
    killed: list[str] | None = None

    def stop_note(self) -> str:
        """How the stop went, for the error message."""
        took = sum((self.stop_seconds or {}).values())
        note = f'stopped every node in {took:.2f} s'
        if self.killed:
            note += f' ({", ".join(self.killed)} ignored SIGINT for {GRACE_S:.0f} s: SIGKILLed)'
        return note


def record_graph(
    scenario: Scenario,
    out_dir: Path,
    mode: str = 'lockstep',
    followers: int = 1,
    domain_id: int | None = None,
    timeout: float | None = None,
    rt_priority: int = 0,
) -> GraphRecording:
    """Run ``scenario`` through the node graph and record the bag into ``out_dir/bag``.

    Raises :class:`GraphRunError` (naming the node or step that failed, and what the bag holds) unless
    the run completed and the recorder closed the bag. The analysis is
    :func:`hybrid_analysis.pipeline.run_graph`.

    ``rt_priority`` (realtime mode): SCHED_FIFO priority of every node but the recorder
    (``HYBRID_RT_PRIORITY``, see :func:`hybrid_common.node_runner.tune_process`); 0 = normal scheduling.
    """
    namespaces = follower_namespaces(followers)
    run = _prepare_run(scenario, out_dir, mode, namespaces, domain_id, rt_priority)
    finishers = {'lockstep_clock'}
    if mode == 'realtime':  # the realtime plants finish after their steps; the coordinator only starts them
        finishers |= {f'{ns}_plant' for ns in ['leader', *namespaces]}
    failure, wall, codes = _supervise(run, finishers, timeout or max(120.0, 20 * scenario.duration))
    bag_note = _check_bag(out_dir / 'bag', codes.get('recorder'))
    if failure is not None:
        raise GraphRunError(f'{failure}\n{run.stop_note()}; {bag_note}')
    if codes.get('recorder') not in (0, None):
        raise GraphRunError(f'node recorder exited with status {codes["recorder"]}; {bag_note}')
    return GraphRecording(out_dir / 'bag', namespaces, mode, wall)


def _prepare_run(
    scenario: Scenario, out_dir: Path, mode: str, namespaces: list[str], domain_id: int | None, rt_priority: int
) -> GraphRun:
    """The output folder with the scenario file, the isolated environment and the processes (not started)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = out_dir / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(scenario.source, sort_keys=False))
    env = isolated_env(domain_id)
    env[RT_PRIORITY_ENV] = str(rt_priority if mode == 'realtime' else 0)
    print(
        f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
        f' (echo topics from another shell with the same two variables)',
        flush=True,
    )
    info = {'scenario': scenario.name, 'mode': mode, 'followers': namespaces, 'domain_id': int(env['ROS_DOMAIN_ID'])}
    return GraphRun(
        graph_processes(scenario_file, scenario, out_dir, mode, namespaces, info),
        env,
        pid_file=out_dir / 'logs' / 'pids.json',
    )


def _supervise(run: GraphRun, finishers: set[str], timeout: float) -> tuple[str | None, float, dict[str, int | None]]:
    """Start the run, wait for ``finishers``, stop every node; (failure or None, wall time, exit codes).

    SIGINT/SIGTERM to this process interrupt the wait (the failure names the signal); the stop
    itself always completes (signals are ignored while stopping).
    """
    interrupted: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.perf_counter()
    failure: str | None = None
    wall = 0.0
    try:
        try:
            run.start()
            run.wait(finishers, timeout)
            wall = time.perf_counter() - t0
        except KeyboardInterrupt:
            name = signal.Signals(interrupted[-1]).name if interrupted else 'SIGINT'
            failure = f'interrupted by {name}'
        except GraphRunError as exc:
            failure = str(exc)
        codes = run.stop()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return failure, wall, codes


def _check_bag(bag: Path, recorder_status: int | None) -> str:
    """Make sure the bag opens (salvage it if the recorder died); a one-line note for the error message."""
    from hybrid_bringup.bag_repair import BagRepairError, bag_opens, salvage_bag

    if not bag.exists():
        return f'no bag was written ({bag} missing)'
    if bag_opens(bag):
        return f'the bag recorded so far is in {bag} (closed cleanly)'
    try:
        report = salvage_bag(bag)
    except (BagRepairError, OSError) as exc:
        return f'the bag in {bag} is damaged and could not be salvaged: {exc}'
    how = 'killed' if recorder_status is not None and recorder_status < 0 else f'status {recorder_status}'
    return f'the recorder did not close the bag ({how}): salvaged into {bag}: {report.summary()}'
