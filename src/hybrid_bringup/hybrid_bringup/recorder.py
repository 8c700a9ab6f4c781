"""Recorder node: every topic of the graph, raw CDR bytes, into a rosbag2 bag (MCAP) via ``rosbags``.

The topics, their types and QoS are those the graph specification (:mod:`hybrid_common.graph`)
lists the recorder as a reader of, for the graph's clock mode and plant engine (``mujoco``: the
follower plants' raw F/T readings ``ft_sensor_raw`` too); it reads each with the deep history
(:func:`hybrid_common.qos.deep`: reliable, volatile, 1000 samples), so it may lag the loop.

Replaces ``ros2 bag record`` (not available from PyPI). It subscribes with ``raw=True`` so
messages are stored exactly as they crossed the middleware, stamped with the receive time of the
node's clock (wall time, as rosbag2 does). The scenario config used and the software version are
written next to the bag (``scenario.yaml``, ``run_info.json``). The robot description and the
frames (``/robot_description``, ``/tf_static``, ``/tf``) are added to the bag after the run
(:func:`hybrid_bringup.robot_frames.add_robot_frames`, run by the graph runner): computing them here
would cost the CPU the loop needs while it runs.

Start-up: the per-step topics are volatile, so the recorder must be matched before the first sample.
It subscribes to every data topic first and subscribes to ``/clock`` only once each data subscription
is matched to a publisher (except the optional ones: operator input and loop timing). The lockstep
coordinator waits for the ``/clock`` subscriber count that includes the recorder, and in a graph run
(``HYBRID_GRAPH`` set) for the recorder to pass the start barrier (:mod:`hybrid_common.start_barrier`:
every subscription matched to its writers, and each writer matched to it from the writer's side),
so no step is published before the recorder is ready.

The bag is closed on SIGINT/SIGTERM (the writer's ``close()`` writes the MCAP summary and
``metadata.yaml``). The rosbags MCAP writer keeps messages in an in-memory chunk of up to 1 MiB;
so that a killed recorder loses little, this node closes the current chunk and flushes the file
to the OS every :data:`FLUSH_PERIOD_S` (wall clock). A recorder killed by SIGKILL still leaves no
summary and no ``metadata.yaml``: ``hybrid_bringup.bag_repair.salvage_bag`` (run by the graph
runner) rebuilds the bag from the flushed chunks.

A write error (full disk, folder removed) stops the recorder with status 2 and a one-line reason.

Scheduling: with ``HYBRID_RT_PRIORITY`` = N (``run_all.py --rt-priority N``) the recorder runs under SCHED_FIFO
N - 10 (:data:`hybrid_common.node_runner.RECORDER_PRIORITY_BELOW`): the loop's nodes preempt it, work at
normal priority does not.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Collection
from pathlib import Path
from typing import Any

from hybrid_common.graph import CLOCK, CLOCK_MODES, PLANT_ENGINES, RECORDER, GraphOptions
from hybrid_common.graph import graph_topics as specified_topics
from hybrid_common.node_runner import RECORDER_PRIORITY_BELOW, init_rclpy, make_executor, release, tune_process
from hybrid_common.start_barrier import join_start_barrier
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

SOFTWARE_VERSION = '0.1.0'
FLUSH_PERIOD_S = 0.2  # close the MCAP chunk and flush to the OS this often (bounds what a kill loses)
EXIT_WRITE_ERROR = 2


def graph_topics(
    followers: list[str], leader: str = 'leader', clock_mode: str = 'lockstep', plant_engine: str = 'builtin'
) -> dict[str, tuple[str, QoSProfile]]:
    """Topic -> (ROS type, QoS with which the recorder reads it) of every topic the graph specification
    (:mod:`hybrid_common.graph`) lists the recorder as a reader of, ``/clock`` included."""
    topics = specified_topics(leader, followers, GraphOptions(clock_mode=clock_mode, plant_engine=plant_engine))
    return {
        name: (t.spec.type_name, t.spec.reader_profile(RECORDER)) for name, t in topics.items() if RECORDER in t.readers
    }


def optional_topics(
    followers: list[str], leader: str = 'leader', clock_mode: str = 'lockstep', plant_engine: str = 'builtin'
) -> set[str]:
    """The recorded topics whose writer the recorder does not wait for (operator input, loop timing)."""
    topics = specified_topics(leader, followers, GraphOptions(clock_mode=clock_mode, plant_engine=plant_engine))
    return {name for name, t in topics.items() if RECORDER in t.readers and t.spec.reader(RECORDER).optional}


def _ros_class(type_name: str):
    pkg, _, name = type_name.split('/')
    module = __import__(f'{pkg}.msg', fromlist=[name])
    return getattr(module, name)


class BagRecorder(Node):
    """Subscribes raw to ``topics`` (and ``/clock``, always) and writes them with a rosbags MCAP writer.

    ``optional_topics``: those whose writer it does not wait for before it subscribes to ``/clock``.
    """

    def __init__(
        self,
        bag_path: Path,
        topics: dict[str, tuple[str, QoSProfile]],
        optional_topics: Collection[str] = frozenset(),
        **kwargs: Any,
    ) -> None:
        super().__init__(RECORDER, **kwargs)
        topics = {**topics}
        topics.setdefault(CLOCK.name, (CLOCK.type_name, CLOCK.reader_profile(RECORDER)))
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._closed = False
        self.failed: str | None = None
        self.counts: dict[str, int] = {}
        self._pending: set[str] = set(topics) - set(optional_topics) - {CLOCK.name}  # /clock: subscribed last
        self._subs = []
        for topic, (type_name, qos) in topics.items():
            conn = self._writer.add_connection(topic, type_name, typestore=self._typestore)
            self.counts[topic] = 0
            if topic == CLOCK.name:
                self._clock_args = (conn, type_name, qos)
                continue
            self._subs.append(
                self.create_subscription(_ros_class(type_name), topic, self._writer_cb(topic, conn), qos, raw=True)
            )
        self._clock_sub: Subscription | None = None
        self._ready_timer = self.create_timer(0.05, self._check_ready)
        self._flush_timer = self.create_timer(FLUSH_PERIOD_S, self.flush)

    def _writer_cb(self, topic: str, conn):
        def cb(data: bytes) -> None:
            if self._closed or self.failed:
                return
            try:
                self._writer.write(conn, self.get_clock().now().nanoseconds, data)
            except OSError as exc:
                self._fail(exc)
                return
            self.counts[topic] += 1

        return cb

    def _fail(self, exc: OSError) -> None:
        self.failed = f'cannot write the bag {self._writer.path}: {exc.strerror or exc}'
        self.get_logger().fatal(self.failed)

    def flush(self) -> None:
        """Close the pending MCAP chunk (if it holds messages) and flush the file to the OS.

        Uses the rosbags MCAP storage's ``close_chunk``/``bio`` (no public API for it); if those
        are missing the recording still works, only a kill would lose more.
        """
        storage = self._writer.storage
        if self._closed or self.failed or storage is None:
            return
        chunk = getattr(storage, 'chunk', None)
        try:
            if chunk is not None and getattr(chunk, 'msgs', None) and hasattr(storage, 'close_chunk'):
                storage.close_chunk()
            bio = getattr(storage, 'bio', None)
            if bio is not None:
                bio.flush()
        except OSError as exc:
            self._fail(exc)

    def _check_ready(self) -> None:
        for sub in self._subs:
            if sub.topic_name in self._pending and sub.get_publisher_count() > 0:
                self._pending.discard(sub.topic_name)
        if not self._pending and self._clock_sub is None:
            conn, type_name, qos = self._clock_args
            self._clock_sub = self.create_subscription(
                _ros_class(type_name), CLOCK.name, self._writer_cb(CLOCK.name, conn), qos, raw=True
            )
            self._ready_timer.cancel()
            self.get_logger().info('recorder ready: every data topic matched')

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._writer.close()
            except OSError as exc:
                if not self.failed:
                    self._fail(exc)


def build_parser() -> argparse.ArgumentParser:
    """The recorder's command line (also parsed by :mod:`hybrid_bringup.composed` for its recorder)."""
    p = argparse.ArgumentParser(description='Record the hybrid graph into a rosbag2 (MCAP) bag.')
    p.add_argument('bag', type=Path)
    p.add_argument('--followers', nargs='+', default=['follower'])
    p.add_argument('--leader', default='leader')
    p.add_argument('--info', default='{}', help='JSON written to run_info.json beside the bag')
    p.add_argument(
        '--clock-mode',
        choices=CLOCK_MODES,
        default='lockstep',
        help="the graph's clock mode (realtime: the nodes' loop timing is recorded too)",
    )
    p.add_argument(
        '--plant-engine',
        choices=PLANT_ENGINES,
        default='builtin',
        help="the plants' engine (mujoco: the follower plants' raw F/T readings are recorded too)",
    )
    return p


def create_recorder(args: argparse.Namespace, **kwargs: Any) -> BagRecorder:
    """The recorder of the parsed command line ``args`` (joined to the start barrier of a graph run), with
    ``run_info.json`` written beside the bag; ``kwargs`` go to :class:`BagRecorder` (``context``, ...)."""
    graph = (args.followers, args.leader, args.clock_mode, args.plant_engine)
    node = BagRecorder(args.bag, graph_topics(*graph), optional_topics(*graph), **kwargs)
    join_start_barrier(node)  # a graph run: the coordinator starts once this recorder is matched both ways
    info = json.loads(args.info)
    info['software_version'] = SOFTWARE_VERSION
    (args.bag.parent / 'run_info.json').write_text(json.dumps(info, indent=2) + '\n')
    return node


def main(argv: list[str] | None = None) -> int:
    """``python -m hybrid_bringup.recorder BAG_DIR --followers follower [--clock-mode MODE] [--plant-engine ENGINE]
    [--info JSON]``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    args, ros_args = build_parser().parse_known_args(argv)
    stop = init_rclpy(ros_args)
    node = create_recorder(args)
    tune_process(node.get_logger(), below=RECORDER_PRIORITY_BELOW)

    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop and not node.failed:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.close()
        print(json.dumps({'recorded': node.counts}), flush=True)
        release(executor, node)
        rclpy.try_shutdown()
    if node.failed:
        print(f'error: {node.failed}', file=sys.stderr, flush=True)
        return EXIT_WRITE_ERROR
    return 0


if __name__ == '__main__':
    sys.exit(main())
