"""Read a recorded bag with ``rosbags`` only and rebuild the run's time series (no rclpy).

The rows are aligned by header stamp on the 10 ms control grid: for step k the follower's
``joint_states``, the leader's ``joint_state_full`` (q, q̇, q̈), the follower's ``joint_command``
(τ) and ``wrench`` stamped t_k. Poses are recomputed from the joint states with the same model
code the controller uses, and the wrench (sensor frame) is converted to the thesis's F (world).
F_d comes from ``/<follower>/status`` when recorded (the F_d the controller used, after a target
override, a hold or the force limit), else from the scenario's profile. Status messages carry no
header: they are matched to steps by their ``[0]`` stamp (k T), the first one per step winning (a
realtime watchdog may repeat the last one).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path

import numpy as np
from arm_sim.euler import euler_zyx
from arm_sim.model import ArmModel
from hybrid_bringup.headless import TIMESERIES_COLUMNS
from hybrid_bringup.scenario import Scenario
from hybrid_common.loop_timing import PLANT_FIELDS, fields_from_label, summarize
from hybrid_follower.hybrid import LeaderObserver
from hybrid_follower.safety import (
    FLAGS,
    STATUS_DROPPED_INDEX,
    STATUS_FD_SLICE,
    STATUS_FLAG_STEPS_SLICE,
    STATUS_FLAGS_INDEX,
    STATUS_LAYOUT,
    STATUS_REASONS_SLICE,
    STATUS_SATURATED_INDEX,
)
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from wall_sensor.sensor import sensor_to_world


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


def read_status(bag: Path, topic: str, period: float) -> tuple[dict[int, np.ndarray], np.ndarray | None]:
    """({step k: first status of that step}, last status received) of one follower's status topic."""
    store = get_typestore(Stores.ROS2_JAZZY)
    by_step: dict[int, np.ndarray] = {}
    last = None
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _ts, raw in reader.messages(connections=conns):
            data = np.asarray(store.deserialize_cdr(raw, conn.msgtype).data, dtype=float)
            if data.size == 0 or not np.isfinite(data[0]):
                continue
            by_step.setdefault(round(data[0] / period), data)
            last = data
    return by_step, last


def topic_counts(bag: Path) -> dict[str, int]:
    with Reader(bag) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


LAST_SKIPPED = 0  # steps left out by the last timeseries_from_bag(skip_incomplete=True)


def timeseries_from_bag(bag: Path, scenario: Scenario, follower: str = 'follower',
                        leader: str = 'leader', partial: bool = False, skip_incomplete: bool = False) -> np.ndarray:
    """Rows = commanded steps. ``partial``: stop at the first step lacking a message (a run that was
    killed) instead of raising :class:`BagAnalysisError`. ``skip_incomplete``: leave such steps out
    and go on (realtime runs, where a step's leader state can miss the follower's tick); their number
    is in :data:`LAST_SKIPPED`."""
    global LAST_SKIPPED
    LAST_SKIPPED = 0
    topics = [f'/{follower}/joint_states', f'/{follower}/joint_command', f'/{follower}/wrench',
              f'/{leader}/joint_state_full']
    msgs = read_messages(bag, topics)
    for needed in topics[:4]:
        if not msgs.get(needed):
            raise BagAnalysisError(f'{bag}: topic {needed} missing or empty')
    period_ns = round(scenario.control_period * 1e9)
    commanded = [s for s in sorted(msgs[topics[1]]) if round(s / period_ns) < scenario.steps]
    model = ArmModel(scenario.robot)
    data = model.new_data()
    observer = LeaderObserver(model, scenario.leader.transform, scenario.follower.control.min_cos_theta)
    status, _ = read_status(bag, f'/{follower}/status', scenario.control_period)
    rows = []
    euler = None
    for stamp in commanded:
        k = round(stamp / period_ns)
        try:
            js, cmd, wr, lf = (msgs[topics[0]][stamp], msgs[topics[1]][stamp], msgs[topics[2]][stamp],
                               msgs[topics[3]][stamp])
        except KeyError as exc:
            if partial:
                break
            if skip_incomplete:
                LAST_SKIPPED += 1
                continue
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
        if k in status and np.all(np.isfinite(status[k][STATUS_FD_SLICE])):
            f_d = status[k][STATUS_FD_SLICE].copy()
        else:
            f_d = scenario.follower.force_reference.wrench(t)
        rows.append(np.concatenate([[t], q, qd, np.asarray(cmd.effort, dtype=float), pos, euler, ql, qdl, qddl,
                                    observer.motion(ql, qdl, qddl).pose, force, f_d]))
    if not rows:
        raise BagAnalysisError(f'{bag}: no commanded steps')
    ts = np.array(rows)
    assert ts.shape[1] == len(TIMESERIES_COLUMNS)
    return ts


# Layout of /<follower>/status (std_msgs/Float64MultiArray): hybrid_follower.safety.STATUS_LAYOUT,
# documented in hybrid_follower.follower_node. [25:31] F_d, [32] dropped, [33] saturated are stable.


def _last_status(bag: Path, ns: str) -> np.ndarray | None:
    """The last status of follower ``ns`` that answered a step, in receive order (its counters are the
    run's totals). Reports of the realtime own-state watchdog after it (flag ``state_stale``: e.g. the
    plant finished its steps before the controller was stopped) are skipped; if there is nothing else,
    the last message is used."""
    store = get_typestore(Stores.ROS2_JAZZY)
    last = computed = None
    stale_bit = 1 << FLAGS.index('state_stale')
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == f'/{ns}/status']
        for conn, _ts, raw in reader.messages(connections=conns):
            last = np.asarray(store.deserialize_cdr(raw, conn.msgtype).data, dtype=float)
            if last.size < len(STATUS_LAYOUT) or not int(last[STATUS_FLAGS_INDEX]) & stale_bit:
                computed = last
    return computed if computed is not None else last


def status_counters(bag: Path, followers: list[str]) -> tuple[int, int]:
    """(dropped messages, saturated steps) summed over followers, from their last status message."""
    summary = status_summary(bag, followers)
    return summary['dropped_messages'], summary['saturated_steps']


def status_summary(bag: Path, followers: list[str]) -> dict:
    """Counters of the followers' last status messages, summed over followers:

    ``dropped_messages``, ``saturated_steps``, ``dropped_by_reason`` {reason: n} and
    ``safety_steps`` {flag: steps} (the last two empty for a bag recorded before they existed).
    """
    out = {'dropped_messages': 0, 'saturated_steps': 0, 'dropped_by_reason': {}, 'safety_steps': {}}
    for ns in followers:
        last = _last_status(bag, ns)
        if last is None:
            continue
        out['dropped_messages'] += int(last[STATUS_DROPPED_INDEX])
        out['saturated_steps'] += int(last[STATUS_SATURATED_INDEX])
        if last.size >= len(STATUS_LAYOUT):
            reasons = [name.removeprefix('dropped_') for name in STATUS_LAYOUT[STATUS_REASONS_SLICE]]
            for reason, n in zip(reasons, last[STATUS_REASONS_SLICE], strict=True):
                out['dropped_by_reason'][reason] = out['dropped_by_reason'].get(reason, 0) + int(n)
            for flag, n in zip(FLAGS, last[STATUS_FLAG_STEPS_SLICE], strict=True):
                out['safety_steps'][flag] = out['safety_steps'].get(flag, 0) + int(n)
    return out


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


def loop_timing_rows(bag: Path) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """Topic -> (columns, rows) of every ``*_loop_timing`` topic in the bag (:mod:`hybrid_common.loop_timing`)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    chunks: dict[str, list[np.ndarray]] = defaultdict(list)
    fields: dict[str, tuple[str, ...]] = {}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic.endswith('_loop_timing')]
        for conn, _, raw in (reader.messages(connections=conns) if conns else ()):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            dims = msg.layout.dim
            if len(dims) != 2:
                raise BagAnalysisError(f'{conn.topic}: expected a 2-D layout, got {len(dims)} dimensions')
            fields[conn.topic] = fields_from_label(dims[1].label)
            chunks[conn.topic].append(np.asarray(msg.data, dtype=float).reshape(dims[0].size, dims[1].size))
    return {t: (fields[t], np.concatenate(chunks[t])) for t in chunks}


def realtime_timing(bag: Path, namespaces: list[str], period: float) -> dict[str, object]:
    """Loop timing of a realtime run.

    From the nodes' own ``*_loop_timing`` topics when recorded (each node times its loop on its own
    monotonic clock, see :mod:`hybrid_common.loop_timing`): per node (``nodes``: '/follower/plant', ...)
    the period jitter |Δt - T| (p50, p99, max), missed cycles (Δt > 1.5 T), and for plants the
    state -> command latency (p50, p99, max) and late commands (none arrived before the next tick).
    The top-level figures are the worst node's jitter, the plants' pooled latency and the totals.
    Bags without them (older runs) fall back to :func:`recorder_timing` (``source: 'recorder'``).
    """
    rows = loop_timing_rows(bag)
    if not rows:
        return {'source': 'recorder', **recorder_timing(bag, namespaces, period)}
    nodes: dict[str, dict[str, float | int]] = {}
    latencies = []
    for topic in sorted(rows):
        fields, data = rows[topic]
        name = topic[:-len('_loop_timing')]
        nodes[name] = {k: (None if isinstance(v, float) and math.isnan(v) else v)  # JSON-friendly
                       for k, v in asdict(summarize(data, fields, period)).items()}
        if fields == PLANT_FIELDS:
            lat = data[1:, fields.index('command_latency_s')]
            latencies.append(lat[np.isfinite(lat)])
    latency_ms = np.concatenate(latencies) * 1e3 if latencies else np.empty(0)
    plants = [v for k, v in nodes.items() if k.endswith('/plant')]
    out: dict[str, object] = {
        'source': 'nodes',
        **{key: max((v[key] for v in nodes.values() if v[key] is not None), default=None)
           for key in ('jitter_p50_ms', 'jitter_p99_ms', 'jitter_max_ms')},
        'missed_cycles': sum(v['missed_cycles'] for v in nodes.values()),
        'late_commands': sum(v['late_commands'] for v in plants),
        'cycles': sum(v['cycles'] for v in plants),
        'nodes': nodes,
    }
    if latency_ms.size:
        out.update(latency_p50_ms=float(np.percentile(latency_ms, 50)),
                   latency_p99_ms=float(np.percentile(latency_ms, 99)), latency_max_ms=float(latency_ms.max()))
    return out


def recorder_timing(bag: Path, namespaces: list[str], period: float) -> dict[str, float | int]:
    """Loop timing of a realtime run, from the recorder's receive times (bags without loop timing).

    * period jitter: |Δt - T| between consecutive ``joint_states`` of each plant (p50, p99, max);
    * state -> command latency: receive time of ``joint_command`` stamped t_k minus that of
      ``joint_states`` stamped t_k (controller + two middleware hops; p50, p99);
    * missed cycles: gaps between consecutive states longer than 1.5 T.
    Both ends of every difference are measured by the same clock in the same process, but that
    process (the recorder) adds its own scheduling delays.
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
