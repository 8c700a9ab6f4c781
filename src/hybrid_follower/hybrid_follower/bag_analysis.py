"""Read a recorded bag with ``rosbags`` only and rebuild the run's time series (no rclpy).

The rows are aligned by header stamp on the 10 ms control grid: for step k the follower's
``joint_states``, the leader's ``joint_state_full`` (q, q̇, q̈), the follower's ``joint_command``
(τ) and ``wrench`` stamped t_k. Poses are recomputed from the joint states with the same model
code the controller uses, and the wrench (sensor frame) is converted to the thesis's F (world).
F_d comes from ``/<follower>/status`` when recorded, else from the scenario's profile.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
from arm_sim.euler import euler_zyx
from arm_sim.model import ArmModel
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from wall_sensor.sensor import sensor_to_world

from hybrid_follower.headless import TIMESERIES_COLUMNS
from hybrid_follower.hybrid import LeaderObserver
from hybrid_follower.scenario import Scenario


class BagAnalysisError(RuntimeError):
    """The bag lacks a topic or steps needed to rebuild the time series."""


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_messages(bag: Path, topics: list[str]) -> dict[str, dict[int, object]]:
    """topic -> {stamp_ns: deserialized message} (last one wins per stamp)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, dict[int, object]] = defaultdict(dict)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _ts, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            out[conn.topic][_stamp_ns(msg.header) if hasattr(msg, 'header') else _ts] = msg
    return out


def topic_counts(bag: Path) -> dict[str, int]:
    with Reader(bag) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def timeseries_from_bag(bag: Path, scenario: Scenario, follower: str = 'follower',
                        leader: str = 'leader') -> np.ndarray:
    topics = [f'/{follower}/joint_states', f'/{follower}/joint_command', f'/{follower}/wrench',
              f'/{leader}/joint_state_full', f'/{follower}/status']
    msgs = read_messages(bag, topics)
    for needed in topics[:4]:
        if not msgs.get(needed):
            raise BagAnalysisError(f'{bag}: topic {needed} missing or empty')
    period_ns = round(scenario.control_period * 1e9)
    commanded = [s for s in sorted(msgs[topics[1]]) if round(s / period_ns) < scenario.steps]
    model = ArmModel(scenario.robot)
    data = model.new_data()
    observer = LeaderObserver(model, scenario.leader.transform, scenario.follower.control.min_cos_theta)
    status = msgs.get(topics[4], {})
    rows = []
    euler = None
    for stamp in commanded:
        k = round(stamp / period_ns)
        try:
            js, cmd, wr, lf = (msgs[topics[0]][stamp], msgs[topics[1]][stamp], msgs[topics[2]][stamp],
                               msgs[topics[3]][stamp])
        except KeyError as exc:
            raise BagAnalysisError(f'{bag}: step {k} (t = {stamp * 1e-9:.2f} s) lacks a message ({exc})') from None
        q, qd = np.asarray(js.position, dtype=float), np.asarray(js.velocity, dtype=float)
        point = lf.points[0]
        ql, qdl, qddl = (np.asarray(point.positions, dtype=float), np.asarray(point.velocities, dtype=float),
                         np.asarray(point.accelerations, dtype=float))
        rot, pos = model.flange_pose(data, q)
        euler = euler_zyx(rot, euler)
        w = wr.wrench
        wrench_sensor = np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z])
        force = sensor_to_world(wrench_sensor, rot)
        t = k * scenario.control_period
        if stamp in status:
            f_d = np.asarray(status[stamp].data, dtype=float)[STATUS_FD_SLICE]
        else:
            f_d = scenario.follower.force_reference.wrench(t)
        rows.append(np.concatenate([[t], q, qd, np.asarray(cmd.effort, dtype=float), pos, euler, ql, qdl, qddl,
                                    observer.motion(ql, qdl, qddl).pose, force, f_d]))
    if not rows:
        raise BagAnalysisError(f'{bag}: no commanded steps')
    ts = np.array(rows)
    assert ts.shape[1] == len(TIMESERIES_COLUMNS)
    return ts


# Layout of /<follower>/status (std_msgs/Float64MultiArray), see hybrid_follower.follower_node.
STATUS_FD_SLICE = slice(25, 31)
STATUS_DROPPED_INDEX = 32
STATUS_SATURATED_INDEX = 33


def status_counters(bag: Path, followers: list[str]) -> tuple[int, int]:
    """(dropped messages, saturated steps) summed over followers, from their last status message."""
    msgs = read_messages(bag, [f'/{ns}/status' for ns in followers])
    dropped = saturated = 0
    for ns in followers:
        by_stamp = msgs.get(f'/{ns}/status')
        if by_stamp:
            last = np.asarray(by_stamp[max(by_stamp)].data, dtype=float)
            dropped += int(last[STATUS_DROPPED_INDEX])
            saturated += int(last[STATUS_SATURATED_INDEX])
    return dropped, saturated


def loop_wall_time(bag: Path) -> float | None:
    """Wall seconds from the first /clock message to the last joint_command, by receive time."""
    first = last = None
    with Reader(bag) as reader:
        clock = [c for c in reader.connections if c.topic == '/clock']
        cmds = [c for c in reader.connections if c.topic.endswith('/joint_command')]
        for _c, ts, _raw in reader.messages(connections=clock):
            first = ts
            break
        for _c, ts, _raw in reader.messages(connections=cmds):
            last = ts
    if first is None or last is None or last <= first:
        return None
    return (last - first) * 1e-9


def realtime_timing(bag: Path, namespaces: list[str], period: float) -> dict[str, float | int]:
    """Loop timing of a realtime run, from the recorder's receive times.

    * period jitter: |Δt - T| between consecutive ``joint_states`` of each plant (p50, p99, max);
    * state -> command latency: receive time of ``joint_command`` stamped t_k minus that of
      ``joint_states`` stamped t_k (controller + two middleware hops; p50, p99);
    * missed cycles: gaps between consecutive states longer than 1.5 T.
    Both ends of every difference are measured by the same clock in the same process.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    received: dict[str, dict[int, int]] = defaultdict(dict)
    topics = [f'/{ns}/{t}' for ns in namespaces for t in ('joint_states', 'joint_command')]
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, ts, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            received[conn.topic].setdefault(_stamp_ns(msg.header), ts)
    jitter, latency, missed = [], [], 0
    for ns in namespaces:
        states = received.get(f'/{ns}/joint_states', {})
        arrivals = np.array(sorted(states.values()), dtype=float) * 1e-9
        if len(arrivals) > 1:
            d = np.diff(arrivals)
            jitter.extend(np.abs(d - period))
            missed += int(np.sum(d > 1.5 * period))
        commands = received.get(f'/{ns}/joint_command', {})
        latency.extend((commands[s] - states[s]) * 1e-9 for s in commands if s in states)
    jitter_ms = np.array(jitter) * 1e3
    latency_ms = np.array(latency) * 1e3
    cycles = sum(len(received.get(f'/{ns}/joint_states', {})) for ns in namespaces)
    out: dict[str, float | int] = {'missed_cycles': missed, 'cycles': int(cycles)}
    if jitter_ms.size:
        out.update(jitter_p50_ms=float(np.percentile(jitter_ms, 50)), jitter_p99_ms=float(np.percentile(jitter_ms, 99)),
                   jitter_max_ms=float(jitter_ms.max()))
    if latency_ms.size:
        out.update(latency_p50_ms=float(np.percentile(latency_ms, 50)),
                   latency_p99_ms=float(np.percentile(latency_ms, 99)), latency_max_ms=float(latency_ms.max()))
    return out
