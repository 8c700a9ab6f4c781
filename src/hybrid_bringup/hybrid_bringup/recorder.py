"""Recorder node: every topic of the graph, raw CDR bytes, into a rosbag2 bag (MCAP) via ``rosbags``.

Replaces ``ros2 bag record`` (not available from PyPI). It subscribes with ``raw=True`` so
messages are stored exactly as they crossed the middleware, stamped with the receive time of the
node's clock (wall time, as rosbag2 does). The scenario config used and the software version are
written next to the bag (``scenario.yaml``, ``run_info.json``).

Start-up: the recorder subscribes to every data topic first and subscribes to ``/clock`` only
once each data subscription is matched to a publisher. The lockstep coordinator waits for the
``/clock`` subscriber count that includes the recorder, so no step is published before the
recorder is ready.

The bag is closed on SIGINT/SIGTERM (the writer's ``close()`` writes the MCAP summary and
``metadata.yaml``). The rosbags MCAP writer keeps messages in an in-memory chunk of up to 1 MiB;
so that a killed recorder loses little, this node closes the current chunk and flushes the file
to the OS every :data:`FLUSH_PERIOD_S` (wall clock). A recorder killed by SIGKILL still leaves no
summary and no ``metadata.yaml``: ``hybrid_bringup.bag_repair.salvage_bag`` (run by the graph
runner) rebuilds the bag from the flushed chunks.

A write error (full disk, folder removed) stops the recorder with status 2 and a one-line reason.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hybrid_common.node_runner import init_rclpy, make_executor, release
from hybrid_common.qos import CLOCK_QOS, COMMAND_QOS, HISTORY_DEPTH, SENSOR_QOS, STATE_QOS, STATUS_QOS, TARGET_QOS
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

SOFTWARE_VERSION = '0.1.0'
FLUSH_PERIOD_S = 0.2  # close the MCAP chunk and flush to the OS this often (bounds what a kill loses)
EXIT_WRITE_ERROR = 2


LOOP_TIMING_TOPICS = {'plant': ('plant_loop_timing', 'controller_loop_timing'),
                      'follower': ('plant_loop_timing', 'sensor_loop_timing', 'controller_loop_timing')}
"""Realtime nodes' loop-timing topics (``hybrid_common.loop_timing``) per arm kind, relative to its namespace."""


def graph_topics(followers: list[str], leader: str = 'leader',
                 loop_timing: bool = False) -> dict[str, tuple[str, QoSProfile]]:
    """Topic -> (ROS type, QoS) of the whole graph for one leader and the given follower namespaces
    (with ``loop_timing``, the realtime nodes' loop-timing topics too)."""
    topics: dict[str, tuple[str, QoSProfile]] = {
        f'/{leader}/joint_states': ('sensor_msgs/msg/JointState', STATE_QOS),
        f'/{leader}/joint_state_full': ('trajectory_msgs/msg/JointTrajectory', STATE_QOS),
        f'/{leader}/joint_command': ('sensor_msgs/msg/JointState', COMMAND_QOS),
    }
    for ns in followers:
        topics.update({
            f'/{ns}/joint_states': ('sensor_msgs/msg/JointState', STATE_QOS),
            f'/{ns}/joint_state_full': ('trajectory_msgs/msg/JointTrajectory', STATE_QOS),
            f'/{ns}/joint_command': ('sensor_msgs/msg/JointState', COMMAND_QOS),
            f'/{ns}/wrench': ('geometry_msgs/msg/WrenchStamped', SENSOR_QOS),
            f'/{ns}/status': ('std_msgs/msg/Float64MultiArray', STATUS_QOS),
            f'/{ns}/target_wrench': ('geometry_msgs/msg/WrenchStamped', TARGET_QOS),
        })
    if loop_timing:
        for ns, kind in [(leader, 'plant'), *((f, 'follower') for f in followers)]:
            for name in LOOP_TIMING_TOPICS[kind]:
                topics[f'/{ns}/{name}'] = ('std_msgs/msg/Float64MultiArray', STATUS_QOS)
    return topics


def _deep(profile: QoSProfile) -> QoSProfile:
    """The recorder may lag the loop: keep up to ``HISTORY_DEPTH`` samples per topic queued."""
    return QoSProfile(history=profile.history, depth=HISTORY_DEPTH, reliability=profile.reliability,
                      durability=profile.durability)


def _ros_class(type_name: str):
    pkg, _, name = type_name.split('/')
    module = __import__(f'{pkg}.msg', fromlist=[name])
    return getattr(module, name)


class BagRecorder(Node):
    """Subscribes raw to ``topics`` and writes them with a rosbags MCAP writer."""

    def __init__(self, bag_path: Path, topics: dict[str, tuple[str, QoSProfile]],
                 optional_topics: set[str] = frozenset(), **kwargs) -> None:
        super().__init__('bag_recorder', **kwargs)
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._closed = False
        self.failed: str | None = None
        self.counts: dict[str, int] = {}
        self._pending: set[str] = set(topics) - set(optional_topics)
        self._subs = []
        for topic, (type_name, qos) in {**topics, '/clock': ('rosgraph_msgs/msg/Clock', CLOCK_QOS)}.items():
            conn = self._writer.add_connection(topic, type_name, typestore=self._typestore)
            self.counts[topic] = 0
            if topic == '/clock':
                self._clock_args = (conn, type_name, qos)
                continue
            self._subs.append(self.create_subscription(_ros_class(type_name), topic, self._writer_cb(topic, conn),
                                                       _deep(qos), raw=True))
        self._clock_sub = None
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
            self._clock_sub = self.create_subscription(_ros_class(type_name), '/clock', self._writer_cb('/clock', conn),
                                                       _deep(qos), raw=True)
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


def main(argv: list[str] | None = None) -> int:
    """``python -m hybrid_bringup.recorder BAG_DIR --followers follower [--info JSON]``."""
    import argparse

    import rclpy
    from rclpy.executors import ExternalShutdownException

    p = argparse.ArgumentParser(description='Record the hybrid graph into a rosbag2 (MCAP) bag.')
    p.add_argument('bag', type=Path)
    p.add_argument('--followers', nargs='+', default=['follower'])
    p.add_argument('--leader', default='leader')
    p.add_argument('--info', default='{}', help='JSON written to run_info.json beside the bag')
    p.add_argument('--loop-timing', action='store_true', help="also record the realtime nodes' loop timing")
    args, ros_args = p.parse_known_args(argv)
    stop = init_rclpy(ros_args)
    topics = graph_topics(args.followers, args.leader, args.loop_timing)
    # status is waited for (it is in the loop's record); operator input and diagnostics are not
    optional = {t for t in topics if t.endswith(('/target_wrench', '_loop_timing'))}
    node = BagRecorder(args.bag, topics, optional)
    info = json.loads(args.info)
    info['software_version'] = SOFTWARE_VERSION
    (args.bag.parent / 'run_info.json').write_text(json.dumps(info, indent=2) + '\n')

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
