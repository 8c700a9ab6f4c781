"""The composed graph: every node of a graph run as its own ``Node`` object in one process, on one executor.

The ROS 2 composition idea (a component container) for this project's graph: ``run_all.py --compose``
(:func:`hybrid_bringup.graph_runner.record_graph` with ``compose=True``) starts one process,

    python -m hybrid_bringup.composed <out>/logs/composed.json

which builds the nodes the multi-process graph would start, from the very command lines
:func:`~hybrid_bringup.graph_runner.graph_processes` gives its processes: each node's ``--ros-args``
(its name ``-r __node:=<role>``, namespace ``-r __ns:=/<arm>`` and ``-p`` parameters) become that node's
own ``cli_args``, so the nodes have the same names, topics, QoS and parameters, and the recorder is
made from its same command line (:func:`hybrid_bringup.recorder.create_recorder`). Messages still go
through the middleware (same topics, same bag); what composition saves is the process hops
(one executor dispatches every callback, no context switch between nodes) and the memory of one
Python interpreter, rclpy and pinocchio model per node. Lockstep stays bit-identical to the headless
loop: the lockstep protocol fixes what each plant integrates whatever the interleaving.

Life cycle, as the process graph's: the start barrier (:mod:`hybrid_common.start_barrier`, the graph
from ``HYBRID_GRAPH``) for every node; the run is done when the coordinator is (lockstep), or the
coordinator and every plant (realtime); then every node but the recorder is destroyed (their final
diagnostics and loop timing rows are flushed to the recorder), the recorder drains what it has
queued and closes the bag, and the process exits 0. SIGINT/SIGTERM run the same stop (the runner
then marks the run incomplete). Exit status 1: a node refused to start (the reason is logged with
its name), the coordinator failed (a step timeout), a managed controller was shut down, or a
simulation diverged; 2: the recorder could not write the bag (as the recorder process).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import rclpy
from hybrid_common.graph import COORDINATOR, PLANT, RECORDER
from hybrid_common.node_runner import StopRequest, finalized, init_rclpy, make_executor, tune_process
from hybrid_common.parameters import one_line
from hybrid_common.start_barrier import join_start_barrier
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node

RECORDER_MODULE = 'hybrid_bringup.recorder'
"""The recorder's module: its command line is the recorder's own (argparse), not ``--ros-args``."""

NODE_CLASSES: dict[str, str] = {
    'arm_sim.plant_node': 'PlantNode',
    'arm_sim.clock_node': 'LockstepClock',
    'wall_sensor.sensor_node': 'WallSensorNode',
    'hybrid_leader.leader_node': 'LeaderNode',
    'hybrid_follower.follower_node': 'FollowerNode',
    'hybrid_bringup.markers_node': 'MarkersNode',
}
"""Module a graph process runs (``python -m <module>``) -> the node class its ``main()`` builds."""

DRAIN_QUIET_S = 0.3
"""At the stop, the recorder has drained its queue once it has recorded nothing new for this long (wall clock)."""
DRAIN_MAX_S = 5.0
"""... or after this long at most."""
EXIT_WRITE_ERROR = 2
"""Exit status when the recorder could not write the bag (the recorder process's own)."""
CHECK_PERIOD_S = 0.05
"""How often (wall clock) the spin loop checks every node's end conditions, not only the coordinator's."""


@dataclass(frozen=True)
class ComposedNode:
    """One node of the composed graph: its name (``/leader/plant``) and the command line its process would
    run (``python -m <module> <arguments...>``)."""

    name: str
    module: str
    arguments: tuple[str, ...]

    @classmethod
    def from_argv(cls, name: str, argv: list[str]) -> ComposedNode:
        """From a graph process's command line ``[python, '-m', module, *arguments]``."""
        if len(argv) < 3 or argv[1] != '-m':
            raise ValueError(f'{name}: expected a command line "python -m <module> ...", got {argv[:3]}')
        module = argv[2]
        if module != RECORDER_MODULE and module not in NODE_CLASSES:
            raise ValueError(f'{name}: module {module!r} is no node of the graph ({sorted(NODE_CLASSES)})')
        return cls(name, module, tuple(argv[3:]))

    def to_json(self) -> dict[str, object]:
        return {'name': self.name, 'module': self.module, 'arguments': list(self.arguments)}

    @classmethod
    def from_json(cls, data: dict[str, object]) -> ComposedNode:
        arguments = data['arguments']
        if not isinstance(arguments, list):
            raise ValueError(f'{data.get("name")}: arguments: expected a list, got {arguments!r}')
        return cls(str(data['name']), str(data['module']), tuple(str(a) for a in arguments))

    def build(self) -> Node:
        """The node, in the current rclpy context (may raise what its constructor raises)."""
        if self.module == RECORDER_MODULE:
            from hybrid_bringup.recorder import build_parser, create_recorder

            return create_recorder(build_parser().parse_args(list(self.arguments)))
        node_class = getattr(importlib.import_module(self.module), NODE_CLASSES[self.module])
        return node_class(cli_args=list(self.arguments))


def write_spec(path: Path, nodes: list[ComposedNode]) -> None:
    """The composed graph's node list, as :func:`main` reads it."""
    path.write_text(json.dumps([n.to_json() for n in nodes], indent=2) + '\n')


def read_spec(path: Path) -> list[ComposedNode]:
    """The node list :func:`write_spec` wrote."""
    data = json.loads(path.read_text())
    if not isinstance(data, list) or not data:
        raise ValueError(f'{path}: expected a non-empty list of nodes')
    return [ComposedNode.from_json(d) for d in data]


class ComposedGraph:
    """The built nodes of one composed graph, spun by one executor until the run is done, failed or stopped."""

    def __init__(self, nodes: dict[str, Node], realtime: bool) -> None:
        self.nodes = nodes
        self.recorder = nodes.get('/' + RECORDER)
        coordinator = nodes.get('/' + COORDINATOR)
        if coordinator is None:
            raise ValueError(f'a composed graph needs its coordinator /{COORDINATOR}, got {sorted(nodes)}')
        self.coordinator = coordinator
        # realtime: the plants finish after their steps as the coordinator's clock does (as record_graph's finishers)
        self.finishers = [coordinator]
        if realtime:
            self.finishers += [n for name, n in nodes.items() if name.endswith('/' + PLANT)]
        self.failure: str | None = None
        self.exit_status = 0

    def done(self) -> bool:
        """The run ended: every finisher is done, or something failed (``failure`` says what)."""
        coordinator_failure = getattr(self.coordinator, 'failed', None)
        if coordinator_failure:
            return self._fail(f'node /{COORDINATOR} failed: {coordinator_failure}')
        for name, node in self.nodes.items():
            if finalized(node):
                return self._fail(f'node {name} was shut down (lifecycle) before the run finished')
        recorder_failure = getattr(self.recorder, 'failed', None) if self.recorder is not None else None
        if recorder_failure:
            return self._fail(f'node /{RECORDER}: {recorder_failure}', EXIT_WRITE_ERROR)
        return all(_finished(n) for n in self.finishers)

    def _fail(self, reason: str, status: int = 1) -> bool:
        self.failure = self.failure or reason
        self.exit_status = self.exit_status or status
        return True

    def spin(self, executor: Executor, stop: StopRequest) -> None:
        """Spin every node on ``executor`` until :meth:`done` or ``stop``: the coordinator's ``done`` after every
        callback, the whole of :meth:`done` (and the context) every :data:`CHECK_PERIOD_S`."""
        coordinator = self.coordinator
        check_at = 0.0
        while not stop:
            if getattr(coordinator, 'done', False) or time.monotonic() >= check_at:
                if not rclpy.ok() or self.done():
                    return
                check_at = time.monotonic() + CHECK_PERIOD_S
            executor.spin_once(timeout_sec=0.1)

    def stop(self, executor: Executor) -> None:
        """Shut ``executor`` down (what it still has queued is dropped); destroy every node but the recorder
        (flushing their final reports); let the recorder drain its subscriptions on a fresh wait-set executor
        (the middleware still holds what it has not taken), close the bag, destroy the recorder."""
        for node in self.nodes.values():
            executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        for name, node in self.nodes.items():
            if node is self.recorder:
                continue
            try:
                node.destroy_node()
            except Exception as exc:  # one node's failing shutdown must not keep the bag from being closed
                print(f'composed: destroying {name}: {type(exc).__name__}: {exc}', file=sys.stderr, flush=True)
        if self.recorder is None:
            return
        drain = make_executor('single')
        drain.add_node(self.recorder)
        try:
            self._drain(drain)
        finally:
            self.recorder.close()  # type: ignore[attr-defined]  # BagRecorder
            print(json.dumps({'recorded': self.recorder.counts}), flush=True)  # type: ignore[attr-defined]
            drain.remove_node(self.recorder)
            drain.shutdown(timeout_sec=1.0)
            self.recorder.destroy_node()

    def _drain(self, executor: Executor) -> None:
        """Spin until the recorder has recorded nothing new for :data:`DRAIN_QUIET_S` (at most :data:`DRAIN_MAX_S`)."""
        assert self.recorder is not None
        deadline = time.monotonic() + DRAIN_MAX_S
        last, quiet_since = -1, time.monotonic()
        while rclpy.ok() and time.monotonic() < deadline:
            total = sum(self.recorder.counts.values())  # type: ignore[attr-defined]
            if total != last:
                last, quiet_since = total, time.monotonic()
            elif time.monotonic() - quiet_since >= DRAIN_QUIET_S:
                return
            executor.spin_once(timeout_sec=0.05)


def _finished(node: Node) -> bool:
    """The node's own end of the run: the coordinator's ``done``, a realtime plant's ``finished``."""
    return bool(getattr(node, 'done', False) or getattr(node, 'finished', False))


def build_nodes(specs: list[ComposedNode], log: Callable[[str], None]) -> dict[str, Node] | None:
    """Every node of ``specs`` (name -> node, in start order); None if one refused to start (logged, naming it;
    the nodes built so far are destroyed)."""
    nodes: dict[str, Node] = {}
    for spec in specs:
        try:
            nodes[spec.name] = spec.build()
        except (ValueError, ParameterException, SystemExit) as exc:
            log(f'node {spec.name} refuses to start: {one_line(exc)}')
            for node in nodes.values():
                node.destroy_node()
            return None
    return nodes


def run(specs: list[ComposedNode], realtime: bool) -> int:
    """Build, spin and stop the composed graph (see the module docstring); the exit status."""
    logger = rclpy.logging.get_logger('composed')
    stop = init_rclpy(None)
    executor = None
    graph = None
    try:
        nodes = build_nodes(specs, logger.fatal)
        if nodes is None:
            return 1
        graph = ComposedGraph(nodes, realtime)
        tune_process(logger)  # gc.freeze once every node is built; SCHED_FIFO for the whole process if asked
        executor = make_executor()
        for name, node in nodes.items():
            executor.add_node(node)
            if name != '/' + RECORDER:  # the recorder joined it when it was created (create_recorder)
                join_start_barrier(node)
        graph.spin(executor, stop)
        if graph.failure:
            logger.fatal(graph.failure)
        return graph.exit_status
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except ArithmeticError as exc:  # PlantDivergedError in a plant's callback
        logger.fatal(f'{type(exc).__name__}: {exc}')
        return 1
    finally:
        if graph is not None and executor is not None:
            graph.stop(executor)
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """``python -m hybrid_bringup.composed SPEC.json [--realtime]``."""
    p = argparse.ArgumentParser(description='Run every node of a graph run in this one process, on one executor.')
    p.add_argument('spec', type=Path, help='the node list (hybrid_bringup.composed.write_spec)')
    p.add_argument('--realtime', action='store_true', help='realtime graph: the plants are finishers too')
    args = p.parse_args(argv)
    try:
        specs = read_spec(args.spec)
    except (OSError, ValueError, KeyError) as exc:
        print(f'error: {args.spec}: {exc}', file=sys.stderr)
        return 1
    return run(specs, args.realtime)


if __name__ == '__main__':
    sys.exit(main())
