#!/usr/bin/env python3
"""A foreign node that publishes malformed messages on a running graph's topics (the soak's side node).

  python scripts/foreign_messages.py LOG.jsonl --followers follower_1 ... [--rate 20] [--seed 1] [--joints 6]

Run it with the graph's ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE``, after the graph started (the
start barrier counts the graph's own peers only). At ``--rate`` messages per second it picks, seeded, one of
:data:`FAULTS` on one arm and publishes it with the topic's writer QoS (:mod:`hybrid_common.graph`). Every
message is malformed in the way :mod:`hybrid_common.validation` rejects, with the reason named in the fault:
wrong-length or NaN JointStates and commands, joint names that are not the arm's, stale (step 1), future
(10^5 periods ahead) and off-grid stamps, NaN or wrongly framed wrenches, trajectories with two or no points,
a NaN or wrongly framed F_d override, an off-grid ``/clock``. Content faults carry the stamp of the *next*
control step (the newest status step seen on ``/<first follower>/force`` plus one), so a receiver that took
a stamp before checking the content would then drop the real message of that step (visible in the bag).

Every message carries a mark no node of the graph writes (:func:`is_foreign`: ``header.frame_id`` =
:data:`FOREIGN_FRAME` on joint states, commands and trajectories, where no node checks the frame; a torque
z of :data:`MARK` on wrenches, whose frame is checked; an off-grid stamp on ``/clock``), so the soak's bag
scan (the recorder records them too) tells them from the graph's own data. Each is logged as one JSON line
``{"t", "topic", "fault", "reason"}``. Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

FUTURE_LEAD_STEPS = 100_000
"""A future stamp is this many control periods (1000 s at 100 Hz) ahead of the current step."""
STALE_STEP = 1
"""A stale stamp names step 1: older than anything a receiver has used once the graph is running."""
MATCH_TIMEOUT_S = 30.0
"""How long the node waits for every publisher to be matched to a reader (the recorder at least) before sending."""
WRONG_FRAME = 'soak_wrong_frame'
"""The frame id of the wrongly framed wrenches (no node of the graph expects it)."""
FOREIGN_FRAME = 'soak_foreign'
"""``header.frame_id`` of the foreign JointStates and JointTrajectories (the graph's nodes leave it empty)."""
MARK = 1.2345e-300
"""``wrench.torque.z`` of every foreign wrench: a value no sensor reading or F_d override holds."""


@dataclass(frozen=True)
class Fault:
    """One kind of malformed message: the topic (relative to an arm, or absolute), the arm kinds it is sent
    on, the drop reason of :mod:`hybrid_common.validation` it must cause, and how it is built."""

    name: str
    topic: str
    arms: tuple[str, ...]
    reason: str
    build: str  # the builder method of :class:`Builder`


def _joint_faults(topic: str, arms: tuple[str, ...]) -> list[Fault]:
    return [
        Fault(f'{topic}_length', topic, arms, 'length', 'joints_short'),
        Fault(f'{topic}_nan', topic, arms, 'non_finite', 'joints_nan'),
        Fault(f'{topic}_names', topic, arms, 'names', 'joints_names'),
        Fault(f'{topic}_stale', topic, arms, 'stamp_backwards', 'joints_stale'),
        Fault(f'{topic}_future', topic, arms, 'stamp_future', 'joints_future'),
        Fault(f'{topic}_off_grid', topic, arms, 'stamp_off_grid', 'joints_off_grid'),
    ]


LEADER_AND_FOLLOWERS = ('leader', 'follower')
FAULTS: tuple[Fault, ...] = (
    *_joint_faults('joint_states', LEADER_AND_FOLLOWERS),
    *_joint_faults('joint_command', LEADER_AND_FOLLOWERS),
    Fault('joint_state_full_two_points', 'joint_state_full', ('leader',), 'length', 'trajectory_two_points'),
    Fault('joint_state_full_empty', 'joint_state_full', ('leader',), 'empty', 'trajectory_empty'),
    Fault('joint_state_full_nan', 'joint_state_full', ('leader',), 'non_finite', 'trajectory_nan'),
    Fault('wrench_nan', 'wrench', ('follower',), 'non_finite', 'wrench_nan'),
    Fault('wrench_frame', 'wrench', ('follower',), 'frame', 'wrench_frame'),
    Fault('wrench_stale', 'wrench', ('follower',), 'stamp_backwards', 'wrench_stale'),
    Fault('wrench_future', 'wrench', ('follower',), 'stamp_future', 'wrench_future'),
    Fault('target_wrench_nan', 'target_wrench', ('follower',), 'non_finite', 'target_nan'),
    Fault('target_wrench_frame', 'target_wrench', ('follower',), 'frame', 'target_frame'),
    Fault('clock_off_grid', '/clock', (), 'stamp_off_grid', 'clock_off_grid'),
)
"""Every malformed message this node sends (``arms`` empty: an absolute topic, sent once)."""


class Builder:
    """Builds the messages of :data:`FAULTS` for a current step ``k`` (ROS message classes imported lazily)."""

    def __init__(self, joints: int, period: float, sensor_frame: str) -> None:
        from builtin_interfaces.msg import Time

        self.joints = joints
        self.period_ns = round(period * 1e9)
        self.sensor_frame = sensor_frame
        self._time = Time

    def stamp(self, k: int, offset_ns: int = 0) -> Any:
        ns = k * self.period_ns + offset_ns
        return self._time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _joint_state(self, stamp: Any, n: int, names: list[str] | None = None, nan: bool = False) -> Any:
        from sensor_msgs.msg import JointState

        values = [0.0] * n
        msg = JointState()
        msg.header.stamp = stamp
        msg.header.frame_id = FOREIGN_FRAME
        msg.name = names or []
        msg.position, msg.velocity, msg.effort = list(values), list(values), list(values)
        if nan:
            msg.velocity[0] = math.nan
            msg.effort[0] = math.nan
        return msg

    def joints_short(self, k: int) -> Any:
        return self._joint_state(self.stamp(k + 1), self.joints - 1)

    def joints_nan(self, k: int) -> Any:
        return self._joint_state(self.stamp(k + 1), self.joints, nan=True)

    def joints_names(self, k: int) -> Any:
        return self._joint_state(self.stamp(k + 1), self.joints, [f'soak_joint_{i + 1}' for i in range(self.joints)])

    def joints_stale(self, k: int) -> Any:
        return self._joint_state(self.stamp(STALE_STEP), self.joints)

    def joints_future(self, k: int) -> Any:
        return self._joint_state(self.stamp(k + FUTURE_LEAD_STEPS), self.joints)

    def joints_off_grid(self, k: int) -> Any:
        return self._joint_state(self.stamp(k + 1, self.period_ns // 3), self.joints)

    def _trajectory(self, k: int, points: int, nan: bool = False) -> Any:
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory()
        msg.header.stamp = self.stamp(k + 1)
        msg.header.frame_id = FOREIGN_FRAME
        for _ in range(points):
            values = [0.0] * self.joints
            point = JointTrajectoryPoint(positions=values, velocities=values, accelerations=list(values), effort=values)
            if nan:
                point.accelerations[0] = math.nan
            msg.points.append(point)
        return msg

    def trajectory_two_points(self, k: int) -> Any:
        return self._trajectory(k, 2)

    def trajectory_empty(self, k: int) -> Any:
        return self._trajectory(k, 0)

    def trajectory_nan(self, k: int) -> Any:
        return self._trajectory(k, 1, nan=True)

    def _wrench(self, stamp: Any, frame: str, nan: bool = False) -> Any:
        from geometry_msgs.msg import WrenchStamped

        msg = WrenchStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = frame
        msg.wrench.torque.z = MARK
        if nan:
            msg.wrench.force.y = math.nan
        return msg

    def wrench_nan(self, k: int) -> Any:
        return self._wrench(self.stamp(k + 1), self.sensor_frame, nan=True)

    def wrench_frame(self, k: int) -> Any:
        return self._wrench(self.stamp(k + 1), WRONG_FRAME)

    def wrench_stale(self, k: int) -> Any:
        return self._wrench(self.stamp(STALE_STEP), self.sensor_frame)

    def wrench_future(self, k: int) -> Any:
        return self._wrench(self.stamp(k + FUTURE_LEAD_STEPS), self.sensor_frame)

    def target_nan(self, k: int) -> Any:
        msg = self._wrench(self.stamp(k + 1), 'world')
        msg.wrench.force.y = math.nan  # one NaN (all three NaN would be the valid "clear the override")
        return msg

    def target_frame(self, k: int) -> Any:
        msg = self._wrench(self.stamp(k + 1), WRONG_FRAME)
        msg.wrench.force.y = 5.0
        return msg

    def clock_off_grid(self, k: int) -> Any:
        from rosgraph_msgs.msg import Clock

        return Clock(clock=self.stamp(STALE_STEP, self.period_ns // 3))


def is_foreign(topic: str, msg: Any, period_ns: int) -> bool:
    """Is ``msg`` (deserialized, any message class with the ROS field names) one this node sent on ``topic``?"""
    if topic == '/clock':
        return (msg.clock.sec * 1_000_000_000 + msg.clock.nanosec) % period_ns != 0
    header = getattr(msg, 'header', None)
    if header is None:
        return False
    if header.frame_id in (FOREIGN_FRAME, WRONG_FRAME):
        return True
    wrench = getattr(msg, 'wrench', None)
    return wrench is not None and wrench.torque.z == MARK


def fault_targets(leader: str, followers: list[str]) -> list[tuple[Fault, str]]:
    """Every (fault, absolute topic) pair this node sends on."""
    namespaces = {'leader': [leader], 'follower': followers}
    out = []
    for fault in FAULTS:
        if not fault.arms:
            out.append((fault, fault.topic))
        for kind in fault.arms:
            out.extend((fault, f'/{ns}/{fault.topic}') for ns in namespaces[kind])
    return out


def run(args: argparse.Namespace, log: TextIO, stop: Callable[[], bool]) -> int:
    """Publish until ``stop()``; returns the number of messages sent."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from hybrid_common.graph import graph_topics
    from hybrid_common.stamps import step_index
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # SIGINT/SIGTERM: main()'s handlers stop the loop
    node = rclpy.create_node('soak_foreign_messages')
    topics = graph_topics(args.leader, args.followers)
    targets = fault_targets(args.leader, args.followers)
    publishers = {
        topic: node.create_publisher(topics[topic].spec.msg_type, topic, topics[topic].spec.profile)
        for topic in {t for _, t in targets}
    }
    current = {'k': 0}

    def on_status(msg: Any) -> None:
        current['k'] = max(current['k'], step_index(msg.header.stamp, args.period))

    status = f'/{args.followers[0]}/force'
    node.create_subscription(WrenchStamped, status, on_status, topics[status].spec.profile)
    deadline = time.monotonic() + MATCH_TIMEOUT_S  # messages sent before discovery matched them would be lost

    def unmatched() -> list[str]:
        return sorted(t for t, p in publishers.items() if p.get_subscription_count() < 1)

    while not stop() and time.monotonic() < deadline and unmatched():
        rclpy.spin_once(node, timeout_sec=0.05)
    if unmatched():
        print(f'foreign_messages: no reader matched on {unmatched()} after {MATCH_TIMEOUT_S:g} s', file=sys.stderr)
    builder = Builder(args.joints, args.period, args.sensor_frame)
    rng = random.Random(args.seed)
    sent = 0
    next_at = time.monotonic()
    t0 = time.time()
    try:
        while not stop() and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=max(0.0, next_at - time.monotonic()))
            if time.monotonic() < next_at:
                continue
            next_at += 1.0 / args.rate
            fault, topic = rng.choice(targets)
            msg = getattr(builder, fault.build)(current['k'])
            publishers[topic].publish(msg)
            record = {'t': round(time.time() - t0, 3), 'topic': topic, 'fault': fault.name, 'reason': fault.reason}
            log.write(json.dumps(record) + '\n')
            sent += 1
    finally:
        log.flush()
        node.destroy_node()
        rclpy.try_shutdown()
    return sent


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('log', type=Path, help='JSON-lines log of every message sent')
    p.add_argument('--leader', default='leader')
    p.add_argument('--followers', nargs='+', default=['follower'])
    p.add_argument('--rate', type=float, default=20.0, help='messages per second (default 20)')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--joints', type=int, default=6, help="the arms' joint count (default 6)")
    p.add_argument('--period', type=float, default=0.01, help='control period [s] (default 0.01)')
    p.add_argument('--sensor-frame', default='follower_ft_sensor', help="the wrist sensor's frame id")
    args = p.parse_args(argv)
    if not args.rate > 0:
        p.error('--rate must be positive')
    stopping: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stopping.append(signum))
    with args.log.open('a') as log:
        sent = run(args, log, lambda: bool(stopping))
    print(f'foreign_messages: sent {sent} malformed messages', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
