"""What a soak run left, as figures: the bag's completeness, divergences, forces, RSS growth, the table, the plot.

Used by ``scripts/soak.py`` (run beside it, imported by path); pure apart from reading the bag and
writing the plot, no rclpy. The bag scan reads every message of the loop once (rosbags), leaves out the
foreign messages the soak's side node sent (:func:`foreign_messages.is_foreign`, by their mark) and checks
what each node published against what the recorder stored: every realtime node logs each of its cycles
with its step ``k`` (:mod:`hybrid_common.loop_timing`: a plant per published state, a controller per
command, the wrist sensor per wrench), so "every step once" is exact per node: no published step missing
from the bag, none recorded twice.
"""

from __future__ import annotations

import math
import struct
from array import array
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from foreign_messages import is_foreign
from hybrid_analysis.bag_analysis import loop_timing_rows
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

ARM_STEP_TOPICS = ('joint_states', 'joint_state_full', 'joint_command')
"""Per-step topics of every arm (one message per step)."""
FOLLOWER_STEP_TOPICS = ('wrench', 'force', 'force_desired', 'force_error', 'pose_error', 'velocity_error')
"""Per-step topics of every follower."""
FOREIGN_TARGET_TOPICS = ('target_wrench',)
"""Recorded topics that only the foreign node writes to in a soak (scanned for its messages only)."""
TIMED_OUTPUT = {'plant': 'joint_states', 'controller': 'joint_command', 'sensor': 'wrench'}
"""Role -> the topic a realtime node publishes once per cycle of its loop timing rows."""
RSS_WINDOW_FRACTION = 0.1
"""RSS growth compares the median of the first and of the last this share of the samples after warm-up."""
MIN_WINDOW_SAMPLES = 3


@dataclass
class TopicSteps:
    """The steps one per-step topic holds in the bag (graph messages, in receive order; a compact array: a
    30-minute soak has ~180 000 steps on each of ~40 topics), and the number of foreign messages on it."""

    steps: array = field(default_factory=lambda: array('q'))
    foreign: int = 0

    def distinct(self) -> np.ndarray:
        return np.unique(np.frombuffer(self.steps, dtype=np.int64)) if self.steps else np.empty(0, dtype=np.int64)

    def summary(self) -> dict[str, Any]:
        distinct = self.distinct()
        return {
            'messages': len(self.steps),
            'steps': int(distinct.size),
            'duplicates': len(self.steps) - int(distinct.size),
            'first': int(distinct[0]) if distinct.size else None,
            'last': int(distinct[-1]) if distinct.size else None,
            'foreign': self.foreign,
        }


@dataclass
class BagScan:
    """One pass over a soak bag: per-step topics, non-finite states, the followers' forces."""

    topics: dict[str, TopicSteps] = field(default_factory=lambda: defaultdict(TopicSteps))
    non_finite_states: dict[str, int] = field(default_factory=Counter)
    peak_force_N: dict[str, float] = field(default_factory=dict)
    steps_over_limit: dict[str, int] = field(default_factory=Counter)
    non_finite_forces: dict[str, int] = field(default_factory=Counter)


def _stamp_ns(msg: Any, topic: str) -> int:
    stamp = msg.clock if topic == '/clock' else msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


CLOCK_TYPE, WRENCH_TYPE = 'rosgraph_msgs/msg/Clock', 'geometry_msgs/msg/WrenchStamped'
FULLY_READ = ('/joint_states',)
"""Topics whose messages are deserialized whole (the finite check needs every value); the rest are read from
the raw CDR bytes: a 30-minute soak has ~7 million messages, at ~70 µs each with rosbags' deserializer."""


def light_message(raw: bytes, msgtype: str) -> Any | None:
    """The stamp and frame id (and a wrench's force and torque) of a message, read from its little-endian CDR
    bytes as far as :func:`foreign_messages.is_foreign` and the scan need them (None: not little-endian CDR).

    Layout (XCDR1, offsets after the 4-byte encapsulation header): ``header.stamp`` (int32 sec, uint32
    nanosec; a Clock's ``clock`` alike), then ``header.frame_id`` (uint32 length with the NUL, the bytes);
    a WrenchStamped ends with its six doubles (force, torque).
    """
    if len(raw) < 12 or raw[1] != 1:
        return None
    sec, nanosec = struct.unpack_from('<iI', raw, 4)
    stamp = SimpleNamespace(sec=sec, nanosec=nanosec)
    if msgtype == CLOCK_TYPE:
        return SimpleNamespace(clock=stamp)
    (n,) = struct.unpack_from('<I', raw, 12)
    msg = SimpleNamespace(header=SimpleNamespace(stamp=stamp, frame_id=bytes(raw[16 : 16 + max(0, n - 1)]).decode()))
    if msgtype == WRENCH_TYPE:
        fx, fy, fz, tx, ty, tz = struct.unpack_from('<6d', raw, len(raw) - 48)
        msg.wrench = SimpleNamespace(force=SimpleNamespace(x=fx, y=fy, z=fz), torque=SimpleNamespace(x=tx, y=ty, z=tz))
    return msg


def scan_bag(bag: Path, leader: str, followers: Sequence[str], period: float, max_force: float) -> BagScan:
    """Read every per-step message of ``bag`` once (see the module docstring)."""
    period_ns = round(period * 1e9)
    topics = ['/clock']
    for ns in [leader, *followers]:
        topics += [f'/{ns}/{t}' for t in ARM_STEP_TOPICS]
    for ns in followers:
        topics += [f'/{ns}/{t}' for t in (*FOLLOWER_STEP_TOPICS, *FOREIGN_TARGET_TOPICS)]
    scan = BagScan()
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in set(topics)]
        for conn, _ts, raw in reader.messages(connections=conns):
            full = conn.topic.endswith(FULLY_READ)
            msg: Any = None if full else light_message(raw, conn.msgtype)
            if msg is None:
                msg = store.deserialize_cdr(raw, conn.msgtype)
            entry = scan.topics[conn.topic]
            if is_foreign(conn.topic, msg, period_ns):
                entry.foreign += 1
                continue
            entry.steps.append(_stamp_ns(msg, conn.topic) // period_ns)
            if full:
                values = np.concatenate([msg.position, msg.velocity, msg.effort])
                if not np.isfinite(values).all():
                    scan.non_finite_states[conn.topic] += 1
            elif conn.topic.endswith('/force'):
                _count_force(scan, conn.topic.split('/')[1], msg.wrench.force, max_force)
    return scan


def _count_force(scan: BagScan, ns: str, f: Any, max_force: float) -> None:
    magnitude = math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z)
    if not math.isfinite(magnitude):  # no wrench yet (or a non-finite one): counted, not a force
        scan.non_finite_forces[ns] += 1
        return
    scan.peak_force_N[ns] = max(scan.peak_force_N.get(ns, 0.0), magnitude)
    if magnitude > max_force:
        scan.steps_over_limit[ns] += 1


def published_steps(bag: Path) -> dict[str, np.ndarray]:
    """Output topic -> the steps (sorted, distinct) its realtime node logged a cycle for (:data:`TIMED_OUTPUT`)."""
    out: dict[str, np.ndarray] = {}
    for topic, (fields, data) in loop_timing_rows(bag).items():
        ns, _, name = topic.strip('/').rpartition('/')  # '/follower_1/plant_loop_timing'
        role = name[: -len('_loop_timing')]
        output = TIMED_OUTPUT.get(role)
        if output is not None:
            k = data[:, fields.index('k')]
            out[f'/{ns}/{output}'] = np.unique(k[np.isfinite(k)].astype(np.int64))
    return out


def completeness(scan: BagScan, published: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per topic the bag's steps, and for the timed outputs what was published but not recorded.

    ``complete``: no published step missing from the bag and no step recorded twice on any per-step topic
    (``/clock`` aside: its duplicates are reported, a re-announced clock is not data). A published step that
    the loop timing does not list (``recorded_not_logged``: the last cycle of a node, whose row is added
    at the next cycle) is not a loss.
    """
    topics: dict[str, Any] = {}
    lost = duplicates = 0
    for name in sorted(scan.topics):
        summary = scan.topics[name].summary()
        if name in published:
            recorded, logged = scan.topics[name].distinct(), np.asarray(sorted(published[name]), dtype=np.int64)
            missing = np.setdiff1d(logged, recorded)
            summary['published'] = int(logged.size)
            summary['published_not_recorded'] = int(missing.size)
            summary['published_not_recorded_first'] = [int(k) for k in missing[:10]]
            summary['recorded_not_logged'] = int(np.setdiff1d(recorded, logged).size)
            lost += int(missing.size)
        if name != '/clock':
            duplicates += summary['duplicates']
        topics[name] = summary
    return {'complete': lost == 0 and duplicates == 0, 'lost': lost, 'duplicates': duplicates, 'topics': topics}


def rss_growth(samples: Sequence[tuple[float, float]], warmup_s: float) -> dict[str, float | int | None]:
    """RSS figures of one node from ``(t since t_0 [s], RSS [kB])`` samples.

    ``growth``: median RSS of the last :data:`RSS_WINDOW_FRACTION` of the samples after ``warmup_s``
    over the median of the first one, minus 1 (None with fewer than 2 * :data:`MIN_WINDOW_SAMPLES`
    samples after warm-up).
    """
    after = [rss for t, rss in samples if t >= warmup_s]
    out: dict[str, float | int | None] = {
        'samples': len(samples),
        'peak_MB': max((rss for _, rss in samples), default=0.0) / 1024,
        'baseline_MB': None,
        'final_MB': None,
        'growth': None,
    }
    if len(after) < 2 * MIN_WINDOW_SAMPLES:
        return out
    n = max(MIN_WINDOW_SAMPLES, int(len(after) * RSS_WINDOW_FRACTION))
    baseline, final = float(np.median(after[:n])), float(np.median(after[-n:]))
    out.update(baseline_MB=baseline / 1024, final_MB=final / 1024, growth=final / baseline - 1.0)
    return out


def format_table(rss: dict[str, dict[str, Any]], stalls_by_node: dict[str, int]) -> str:
    """The printed RSS table: node, stalls it had, RSS after warm-up, at the end, growth, peak."""
    lines = [f'{"node":<24} {"stalls":>6} {"RSS warm MB":>12} {"RSS end MB":>11} {"growth":>8} {"peak MB":>8}']

    def mb(value: float | None) -> str:
        return '-' if value is None else f'{value:.1f}'

    for name in sorted(rss):
        r = rss[name]
        growth = '-' if r['growth'] is None else f'{100 * r["growth"]:+.2f}%'
        lines.append(
            f'{name:<24} {stalls_by_node.get(name, 0):>6} {mb(r["baseline_MB"]):>12} {mb(r["final_MB"]):>11}'
            f' {growth:>8} {r["peak_MB"]:>8.1f}'
        )
    return '\n'.join(lines)


def plot_rss(
    path: Path,
    samples: dict[str, list[tuple[float, float]]],
    stalls: Iterable[tuple[float, float]],
    warmup_s: float,
) -> None:
    """RSS [MB] of every node over time [min], the stall windows shaded, the warm-up marked."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 5.5))
    for start, length in stalls:
        ax.axvspan(start / 60, (start + length) / 60, color='0.85', lw=0)
    for name in sorted(samples):
        if samples[name]:
            t, rss = zip(*samples[name], strict=True)
            ax.plot(np.array(t) / 60, np.array(rss) / 1024, lw=1, label=name)
    ax.axvline(warmup_s / 60, color='k', ls='--', lw=0.8, label='end of warm-up')
    ax.set_xlabel('time since t_0 [min] (grey: stalls)')
    ax.set_ylabel('RSS [MB]')
    ax.set_title('soak: resident memory of every node process')
    ax.legend(fontsize=7, ncol=3, loc='lower right')
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_summary(result: dict[str, Any]) -> None:
    """The printed summary: outcome, stalls, foreign messages, counters, bag, force, the RSS table, checks."""
    failure = result['failure']
    print(f'\nsoak: {result["scenario"]}, {result["minutes"]:g} min, {result["followers"]} followers')
    print(f'  completed: {result["completed"]}' + (f' ({failure.splitlines()[0]})' if failure else ''))
    print(f'  divergences: {len(result["divergences"])} {result["divergences"] or ""}')
    stalls = result['stalls']
    every = sum(len(s['targets']) > 1 for s in stalls)
    print(f'  stalls: {len(stalls)} ({every} of every node), {sum(s["length_s"] for s in stalls):.1f} s in all')
    if 'bag' in result:
        rt, fol, bag = result['counters']['realtime'], result['counters']['followers'], result['bag']
        print(f'  foreign messages: {result["foreign"]["sent"]} sent, {result["foreign"]["recorded"]} in the bag')
        print(f'  followers dropped {fol["dropped_messages"]}: {fol["dropped_by_reason"]}')
        print(
            f'  realtime: {rt.get("cycles")} plant cycles, {rt.get("missed_cycles")} missed,'
            f' {rt.get("late_commands")} late commands, latency p99 {rt.get("latency_p99_ms", float("nan")):.2f} ms'
        )
        print(f'  bag: complete {bag["complete"]} ({bag["lost"]} published steps lost, {bag["duplicates"]} twice)')
        force = result['force']
        limit = force['max_contact_force_N']
        print(f'  force: peak {force["peak_N"]} N; steps over {limit:g} N: {force["steps_over_limit"]}')
        by_node: dict[str, int] = {}
        for s in stalls:
            for name in s['targets']:
                by_node[name] = by_node.get(name, 0) + 1
        print(format_table(result['rss']['nodes'], by_node))
    print('  checks: ' + ', '.join(f'{k} {"ok" if v else "FAILED"}' for k, v in result['checks'].items()))
