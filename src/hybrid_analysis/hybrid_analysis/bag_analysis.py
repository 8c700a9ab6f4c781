"""Read a recorded bag with ``rosbags`` only and rebuild the run's time series (no rclpy).

The rows are aligned by header stamp on the 10 ms control grid: for step k the follower's
``joint_states``, the leader's ``joint_state_full`` (q, q̇, q̈), the follower's ``joint_command``
(τ) and ``wrench`` stamped t_k. Poses are recomputed from the joint states with the same model
code the controller uses, and the wrench (sensor frame) is converted to the thesis's F (world).
F_d comes from ``/<follower>/force_desired`` (WrenchStamped, stamped t_k) when recorded (the F_d the
controller used, after a target override, a hold or the force limit), else from the scenario's
profile. The counters (dropped messages per reason, saturated steps, steps per safety flag) come
from the follower's reports on ``/diagnostics``, read by key (:mod:`hybrid_follower.status`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.euler import euler_zyx
from arm_sim.model import ArmModel
from hybrid_bringup.headless import timeseries_columns
from hybrid_bringup.scenario import Scenario
from hybrid_common.graph import DIAGNOSTICS, FORCE_DESIRED
from hybrid_common.loop_timing import PLANT_FIELDS, fields_from_label, summarize
from hybrid_follower.hybrid import LeaderObserver
from hybrid_follower.safety import FLAG, FLAGS
from hybrid_follower.status import StatusReport
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from wall_sensor.sensor import sensor_to_world


class BagAnalysisError(RuntimeError):
    """The bag lacks a topic or steps needed to rebuild the time series."""


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_messages(bag: Path, topics: list[str]) -> dict[str, dict[int, Any]]:
    """topic -> {stamp_ns: deserialized message} (last one wins per stamp)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, dict[int, Any]] = defaultdict(dict)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _ts, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            out[conn.topic][_stamp_ns(msg.header) if hasattr(msg, 'header') else _ts] = msg
    return out


def _vector(wrench: Any) -> np.ndarray:
    """geometry_msgs/Wrench (as rosbags deserializes it) -> [fx, fy, fz, mx, my, mz]."""
    f, m = wrench.force, wrench.torque
    return np.array([f.x, f.y, f.z, m.x, m.y, m.z], dtype=float)


def topic_counts(bag: Path) -> dict[str, int]:
    with Reader(bag) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


LAST_SKIPPED = 0  # steps left out by the last timeseries_from_bag(skip_incomplete=True)


def timeseries_from_bag(
    bag: Path,
    scenario: Scenario,
    follower: str = 'follower',
    leader: str = 'leader',
    partial: bool = False,
    skip_incomplete: bool = False,
) -> np.ndarray:
    """Rows = commanded steps. ``partial``: stop at the first step lacking a message (a run that was
    killed) instead of raising :class:`BagAnalysisError`. ``skip_incomplete``: leave such steps out
    and go on (realtime runs, where a step's leader state can miss the follower's tick); their number
    is in :data:`LAST_SKIPPED`."""
    global LAST_SKIPPED
    LAST_SKIPPED = 0
    topics = _step_topics(follower, leader)
    msgs = _read_step_messages(bag, topics)
    period_ns = round(scenario.control_period * 1e9)
    commanded = [s for s in sorted(msgs[topics[1]]) if round(s / period_ns) < scenario.steps]
    assemble = _RowAssembler(bag, scenario, follower)
    steps = _paired_steps(bag, msgs, topics, commanded, period_ns, partial, skip_incomplete)
    rows = [assemble(k, stamp, *step) for k, stamp, step in steps]
    if not rows:
        raise BagAnalysisError(f'{bag}: no commanded steps')
    ts = np.array(rows)
    assert ts.shape[1] == len(timeseries_columns(scenario.robot.n_joints, scenario.leader_robot.n_joints))
    return ts


def _step_topics(follower: str, leader: str) -> list[str]:
    """The four topics every step needs, in row order: joint states, command, wrench, leader state."""
    return [
        f'/{follower}/joint_states',
        f'/{follower}/joint_command',
        f'/{follower}/wrench',
        f'/{leader}/joint_state_full',
    ]


def _read_step_messages(bag: Path, topics: list[str]) -> dict[str, dict[int, Any]]:
    """:func:`read_messages` of ``topics``; :class:`BagAnalysisError` if one is missing or empty."""
    msgs = read_messages(bag, topics)
    for needed in topics[:4]:
        if not msgs.get(needed):
            raise BagAnalysisError(f'{bag}: topic {needed} missing or empty')
    return msgs


def _paired_steps(
    bag: Path,
    msgs: dict[str, dict[int, Any]],
    topics: list[str],
    commanded: list[int],
    period_ns: int,
    partial: bool,
    skip_incomplete: bool,
) -> Iterator[tuple[int, int, tuple[Any, Any, Any, Any]]]:
    """(k, stamp, the four messages stamped t_k) per commanded step, lazily, in step order.

    A step lacking a message ends the steps (``partial``), is counted in :data:`LAST_SKIPPED` and left
    out (``skip_incomplete``), or raises :class:`BagAnalysisError`.
    """
    global LAST_SKIPPED
    for stamp in commanded:
        k = round(stamp / period_ns)
        try:
            step = (
                msgs[topics[0]][stamp],
                msgs[topics[1]][stamp],
                msgs[topics[2]][stamp],
                msgs[topics[3]][stamp],
            )
        except KeyError as exc:
            if partial:
                break
            if skip_incomplete:
                LAST_SKIPPED += 1
                continue
            raise BagAnalysisError(f'{bag}: step {k} (t = {stamp * 1e-9:.2f} s) lacks a message ({exc})') from None
        yield k, stamp, step


class _RowAssembler:
    """One :data:`TIMESERIES_COLUMNS` row per step from its four messages (poses recomputed, F in world).

    Called in step order: the Euler angles of a row are unwrapped against the previous row's.
    """

    def __init__(self, bag: Path, scenario: Scenario, follower: str) -> None:
        self.scenario = scenario
        self.model = ArmModel(scenario.robot)
        self.data = self.model.new_data()
        leader_model = self.model if scenario.leader_robot is scenario.robot else ArmModel(scenario.leader_robot)
        self.observer = LeaderObserver(leader_model, scenario.leader.transform, scenario.follower.control.min_cos_theta)
        desired_topic = FORCE_DESIRED.in_namespace(follower)
        self.desired = read_messages(bag, [desired_topic]).get(desired_topic, {})
        self.euler: np.ndarray | None = None

    def __call__(self, k: int, stamp: int, js: Any, cmd: Any, wr: Any, lf: Any) -> np.ndarray:
        q, qd = np.asarray(js.position, dtype=np.float64), np.asarray(js.velocity, dtype=np.float64)
        point = lf.points[0]
        ql, qdl, qddl = (
            np.asarray(point.positions, dtype=float),
            np.asarray(point.velocities, dtype=float),
            np.asarray(point.accelerations, dtype=float),
        )
        rot, pos = self.model.flange_pose(self.data, q)
        self.euler = euler_zyx(rot, self.euler)
        force = sensor_to_world(self.model.sensor_wrench_in_tool_frame(_vector(wr.wrench)), rot)
        t = k * self.scenario.control_period
        return np.concatenate(
            [
                [t],
                q,
                qd,
                np.asarray(cmd.effort, dtype=np.float64),
                pos,
                self.euler,
                ql,
                qdl,
                qddl,
                self.observer.motion(ql, qdl, qddl).pose,
                force,
                self._force_desired(stamp, t),
            ]
        )

    def _force_desired(self, stamp: int, t: float) -> np.ndarray:
        """F_d as recorded on ``force_desired`` at t_k, else (not recorded, or not finite) the scenario's profile."""
        f_d = _vector(self.desired[stamp].wrench) if stamp in self.desired else None
        if f_d is None or not np.all(np.isfinite(f_d)):
            f_d = self.scenario.follower.force_reference.wrench(t)
        return f_d


def follower_reports(bag: Path, ns: str) -> list[StatusReport]:
    """Follower ``ns``'s reports on ``/diagnostics`` (its ``hardware_id``), in receive order."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out = []
    hardware_id = ns.strip('/')
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == DIAGNOSTICS.name]
        for conn, _ts, raw in reader.messages(connections=conns):
            msg: Any = store.deserialize_cdr(raw, conn.msgtype)
            for status in msg.status:
                if status.hardware_id == hardware_id:
                    out.append(StatusReport.from_values({kv.key: kv.value for kv in status.values}))
    return out


def final_report(bag: Path, ns: str) -> StatusReport | None:
    """The last report of follower ``ns`` that is not the realtime own-state watchdog's (its counters
    are the run's totals; watchdog reports after it, flag ``state_stale``, come e.g. from the plant
    finishing its steps before the controller was stopped). If there is nothing else, the last report."""
    reports = follower_reports(bag, ns)
    computed = [r for r in reports if not r.flags & FLAG['state_stale']]
    return computed[-1] if computed else (reports[-1] if reports else None)


def status_summary(bag: Path, followers: list[str]) -> dict:
    """Counters of the followers' final reports (:func:`final_report`), summed over followers:

    ``dropped_messages``, ``saturated_steps``, ``dropped_by_reason`` {reason: n} and
    ``safety_steps`` {flag: steps}.
    """
    out: dict = {'dropped_messages': 0, 'saturated_steps': 0, 'dropped_by_reason': {}, 'safety_steps': {}}
    for ns in followers:
        report = final_report(bag, ns)
        if report is None:
            continue
        out['dropped_messages'] += report.dropped
        out['saturated_steps'] += report.saturated_steps
        for reason, n in report.dropped_by_reason.items():
            out['dropped_by_reason'][reason] = out['dropped_by_reason'].get(reason, 0) + n
        for flag in FLAGS:
            out['safety_steps'][flag] = out['safety_steps'].get(flag, 0) + report.flag_steps[flag]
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
        for conn, _, raw in reader.messages(connections=conns) if conns else ():
            msg: Any = store.deserialize_cdr(raw, conn.msgtype)
            dims = msg.layout.dim
            if len(dims) != 2:
                raise BagAnalysisError(f'{conn.topic}: expected a 2-D layout, got {len(dims)} dimensions')
            fields[conn.topic] = fields_from_label(dims[1].label)
            chunks[conn.topic].append(np.asarray(msg.data, dtype=np.float64).reshape(dims[0].size, dims[1].size))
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
    nodes: dict[str, dict[str, Any]] = {}  # per node: the summary, NaN as None (JSON)
    latencies = []
    for topic in sorted(rows):
        fields, data = rows[topic]
        name = topic[: -len('_loop_timing')]
        nodes[name] = {
            k: (None if isinstance(v, float) and math.isnan(v) else v)  # JSON-friendly
            for k, v in asdict(summarize(data, fields, period)).items()
        }
        if fields == PLANT_FIELDS:
            lat = data[1:, fields.index('command_latency_s')]
            latencies.append(lat[np.isfinite(lat)])
    latency_ms = np.concatenate(latencies) * 1e3 if latencies else np.empty(0)
    plants = [v for k, v in nodes.items() if k.endswith('/plant')]
    out: dict[str, object] = {
        'source': 'nodes',
        **{
            key: max((v[key] for v in nodes.values() if v[key] is not None), default=None)
            for key in ('jitter_p50_ms', 'jitter_p99_ms', 'jitter_max_ms')
        },
        'missed_cycles': sum(v['missed_cycles'] for v in nodes.values()),
        'late_commands': sum(v['late_commands'] for v in plants),
        'cycles': sum(v['cycles'] for v in plants),
        'nodes': nodes,
    }
    if latency_ms.size:
        out.update(spread_ms('latency', latency_ms))
    return out


def spread_ms(name: str, values_ms: np.ndarray) -> dict[str, float]:
    """``<name>_p50_ms``, ``<name>_p99_ms`` and ``<name>_max_ms`` of a non-empty array of milliseconds."""
    return {
        f'{name}_p50_ms': float(np.percentile(values_ms, 50)),
        f'{name}_p99_ms': float(np.percentile(values_ms, 99)),
        f'{name}_max_ms': float(values_ms.max()),
    }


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
            msg: Any = store.deserialize_cdr(raw, conn.msgtype)
            received[conn.topic].setdefault(_stamp_ns(msg.header), ts)
    jitter: list[float] = []
    latency: list[float] = []
    missed = 0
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
        out.update(spread_ms('jitter', jitter_ms))
    if latency_ms.size:
        out.update(spread_ms('latency', latency_ms))
    return out
