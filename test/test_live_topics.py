"""Live topics show live data, and the recorder still loses nothing (issue 13.2), through run_all.py's process graph.

* realtime: a plain rclpy subscriber with default QoS (``QoSProfile(depth=10)``: reliable, volatile) and one
  whose QoS is chosen as ``ros2 topic echo`` chooses it (ros2topic's ``choose_qos``: the sensor-data profile,
  made reliable / transient-local when *every* publisher offers it) join a running graph; no sample either
  gets on any per-step topic is more than two periods older than the newest step when it subscribed (the
  newest ``/clock`` the test had then), and ``/clock`` itself keeps arriving (published at the control rate,
  not once). With the former transient-local writers of depth 1000 the echo-like subscriber was sent the
  writer's history first: samples up to 10 s old.
* lockstep: the bag holds every step exactly once on every per-step topic (``/clock`` repeats a step only
  when the coordinator re-announces it), and one ``/tf`` per recorded joint state.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from conftest import ROOT
from hybrid_common.graph import STATUS_TOPICS
from rclpy.qos import DurabilityPolicy, QoSPresetProfiles, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

RUN_ALL = ROOT / 'scripts' / 'run_all.py'
REALTIME_SCENARIO = str(ROOT / 'config' / 'scenarios' / 'extra' / 'circle_free_near.yaml')  # realtime, no contact,
# no violent start (circle_zero_force's pi-rad start diverged here in a busy suite run: its header says why)
REALTIME_PRIORITY = 50  # the realtime graph's nodes under SCHED_FIFO (run_all.py --rt-priority; without the
# privilege they warn and run normally): this test is about what echo sees, and at normal priority on a machine
# kept busy by other work even circle_free_near diverged (a loaded suite run, 2026-12-17: commands periods late,
# the follower plant non-finite at step 80; stall-proof realtime is test_stalls.py's subject)
PERIOD_NS = 10_000_000
STORE = get_typestore(Stores.ROS2_JAZZY)
PER_STEP_TOPICS = [
    *(f'/{arm}/{t}' for arm in ('leader', 'follower') for t in ('joint_states', 'joint_state_full', 'joint_command')),
    '/follower/wrench',
    *(spec.in_namespace('follower') for spec in STATUS_TOPICS),
]
"""Every topic with one message per control step (``/clock`` aside)."""
JOIN_STEP = 150
"""The late subscribers join once the run is 1.5 s in: a transient-local writer of depth 1000 would hold 150 samples."""


def start_run(out: Path, mode: str, duration: float, domain_id: int) -> subprocess.Popen:
    scenario = REALTIME_SCENARIO if mode == 'realtime' else 'circle_step'
    argv = [sys.executable, str(RUN_ALL), '--scenario', scenario, '--mode', mode, '--duration', str(duration)]
    argv += ['--out', str(out), '--no-plots', '--domain-id', str(domain_id)]
    if mode == 'realtime':
        argv += ['--rt-priority', str(REALTIME_PRIORITY)]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stamp_ns(msg) -> int:
    stamp = msg.clock if hasattr(msg, 'clock') else msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def echo_qos(node, topic: str) -> QoSProfile:
    """The QoS ``ros2 topic echo TOPIC`` subscribes with (no --qos-* options), from the publishers it sees."""
    profile = QoSPresetProfiles.SENSOR_DATA.value
    profile = QoSProfile(history=profile.history, depth=profile.depth, reliability=profile.reliability)
    publishers = node.get_publishers_info_by_topic(topic)
    if publishers and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers):
        profile.reliability = ReliabilityPolicy.RELIABLE
    if publishers and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers):
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    else:
        profile.durability = DurabilityPolicy.VOLATILE
    return profile


def msg_class(type_name: str):
    pkg, _, name = type_name.split('/')
    return getattr(__import__(f'{pkg}.msg', fromlist=[name]), name)


class Probe:
    """A node in the test process, on the run's domain: /clock with default QoS, then late joiners."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('live_topics_probe', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock_ns: list[tuple[float, int]] = []  # (wall receive time, stamp) of every /clock
        self.samples: dict[tuple[str, str], list[int]] = {}  # (topic, qos) -> stamps received, in order
        self.joined: dict[str, int] = {}  # topic -> the newest /clock stamp when it was subscribed
        self.profiles: dict[str, QoSProfile] = {}
        self._subs: dict[tuple[str, str], Subscription] = {}
        from rosgraph_msgs.msg import Clock

        self.node.create_subscription(Clock, '/clock', self._on_clock, QoSProfile(depth=10))

    def _on_clock(self, msg) -> None:
        self.clock_ns.append((time.monotonic(), stamp_ns(msg)))

    def spin_until(self, condition, timeout: float, proc: subprocess.Popen) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, 'timed out'
            self.executor.spin_once(timeout_sec=0.01)

    def join(self, topic: str, type_name: str) -> None:
        """Subscribe late to ``topic`` twice: default QoS and ``ros2 topic echo``'s choice; record every sample."""
        self.profiles[topic] = echo_qos(self.node, topic)
        self.joined[topic] = self.clock_ns[-1][1]
        for label, profile in (('default', QoSProfile(depth=10)), ('echo', self.profiles[topic])):
            self.samples[(topic, label)] = []
            self._subs[(topic, label)] = self.node.create_subscription(
                msg_class(type_name), topic, self._record(topic, label), profile
            )

    def _record(self, topic: str, label: str):
        def cb(msg) -> None:
            self.samples[(topic, label)].append(stamp_ns(msg))

        return cb

    def leave(self) -> None:
        """Drop the late subscriptions (their samples stay in :attr:`samples`)."""
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        self._subs.clear()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.mark.flaky(reruns=1)  # a wall-clock realtime run on a shared machine (stall-proof realtime: issue 15)
def test_default_qos_subscribers_get_live_samples_and_a_running_clock_in_realtime(tmp_path):
    out = tmp_path / 'run'
    proc = start_run(out, 'realtime', 4.0, 82)
    probe = Probe(82)
    try:
        probe.spin_until(lambda: probe.clock_ns and probe.clock_ns[-1][1] >= JOIN_STEP * PERIOD_NS, 120.0, proc)
        types = {name: types[0] for name, types in probe.node.get_topic_names_and_types()}
        for topic in PER_STEP_TOPICS:
            probe.join(topic, types[topic])
        probe.spin_until(lambda: min(len(v) for v in probe.samples.values()) >= 10, 10.0, proc)
        probe.leave()
        joined = probe.clock_ns[-1][0]
        # /clock goes on arriving: 25 more messages (~0.25 s idle; a deadline, not a window, on a loaded machine)
        probe.spin_until(lambda: sum(w >= joined for w, _ in probe.clock_ns) >= 25, 10.0, proc)
    finally:
        probe.close()
        proc.communicate(timeout=120)  # how the run ends on a loaded machine is test_graph_*'s concern
    stale = {key: sum(s < probe.joined[key[0]] - 2 * PERIOD_NS for s in v) for key, v in probe.samples.items()}
    assert not any(stale.values()), stale  # samples more than two periods older than the newest step at subscription
    for (topic, label), stamps in probe.samples.items():
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), (topic, label)
        assert probe.profiles[topic].durability == DurabilityPolicy.VOLATILE, topic  # what echo picks now
    recent = [s for w, s in probe.clock_ns if w >= joined]
    assert len(recent) >= 25 and recent == sorted(recent), len(recent)


def test_lockstep_bag_holds_every_step_exactly_once(tmp_path):
    out = tmp_path / 'run'
    steps = 150
    proc = start_run(out, 'lockstep', steps * 0.01, 83)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    stamps: dict[str, list[int]] = {}
    with Reader(out / 'bag') as reader:
        for conn, _ts, raw in reader.messages():
            msg = STORE.deserialize_cdr(raw, conn.msgtype)
            if conn.topic in (*PER_STEP_TOPICS, '/clock'):
                stamps.setdefault(conn.topic, []).append(stamp_ns(msg) // PERIOD_NS)
        counts = {c.topic: c.msgcount for c in reader.connections}
    for topic in PER_STEP_TOPICS:
        have = stamps[topic]
        assert sorted(have) == list(range(len(have))), (topic, sorted(set(range(len(have))) - set(have))[:5])
        assert steps <= len(have) <= steps + 1, (topic, len(have))  # t_steps: the final state (and what follows it)
    clock = stamps['/clock']
    assert sorted(set(clock)) == list(range(steps + 1))
    assert all(b in (a, a + 1) for a, b in itertools.pairwise(clock))  # repeats: re-announcements only
    assert counts['/tf'] == counts['/leader/joint_states'] + counts['/follower/joint_states']
    assert counts['/tf_static'] == counts['/robot_description'] == 1
    assert json.loads((out / 'metrics.json').read_text())['complete'] is True
