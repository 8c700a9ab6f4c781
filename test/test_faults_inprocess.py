"""Fault injection into running nodes, in one process: bad and stale messages, watchdogs, parameters.

A driver node plays the rest of the graph: it publishes the leader's and follower's states and the
wrench of the headless run (so a healthy step must give exactly the headless torque) and records
the follower's commands and status. One row of the README fault table per test (or a few).
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import math
import time

import numpy as np
import pytest
import rclpy
from arm_sim.clock_node import LockstepClock
from arm_sim.contact import Wall
from arm_sim.model import ArmModel
from arm_sim.plant_node import PlantNode
from geometry_msgs.msg import WrenchStamped
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario
from hybrid_common.conversions import joint_state, set_wrench
from hybrid_common.graph import DIAGNOSTICS, STATUS_TOPICS
from hybrid_common.parameters import ParameterError
from hybrid_common.qos import COMMAND_QOS, SENSOR_QOS, STATE_QOS
from hybrid_common.stamps import stamp_from_ns, step_index
from hybrid_common.validation import DROP_REASONS
from hybrid_follower.follower_node import FollowerNode
from hybrid_follower.safety import FLAG, MODE_FAULT, MODE_HYBRID, MODE_SAFE
from hybrid_follower.status import StatusReport
from hybrid_leader.leader_node import LeaderNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from wall_sensor.sensor import ForceTorqueSensor
from wall_sensor.sensor_node import WallSensorNode

SCENARIO = 'circle_step'
STEPS = 60  # headless reference steps the driver replays
PERIOD_NS = 10_000_000
COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}
FRAME = 'follower_ft_sensor'
LEADER = [f'leader_joint_{i}' for i in range(1, 7)]
FOLLOWER = [f'follower_joint_{i}' for i in range(1, 7)]


def cols(row, first):
    return np.array(row[COL[first] : COL[first] + 6])


@pytest.fixture(scope='module')
def reference():
    scenario = load_scenario(SCENARIO)
    ts = HeadlessSimulation(scenario).run(STEPS)
    sensor = ForceTorqueSensor(ArmModel(scenario.robot), Wall(scenario.wall), scenario.sensor, scenario.control_period)
    wrenches = [sensor.measure(cols(r, 'q1'), cols(r, 'qd1')) for r in ts]
    return scenario, ts, wrenches


class Driver:
    """Publishes the follower's inputs and collects its outputs, on one executor with the node under test."""

    def __init__(self, ctx, nodes, reference):
        self.scenario, self.ts, self.wrenches = reference
        self.node = rclpy.create_node('driver', context=ctx)
        n = self.node
        self.pub = {
            'leader': n.create_publisher(JointState, '/leader/joint_states', STATE_QOS),
            'leader_full': n.create_publisher(JointTrajectory, '/leader/joint_state_full', STATE_QOS),
            'follower': n.create_publisher(JointState, '/follower/joint_states', STATE_QOS),
            'wrench': n.create_publisher(WrenchStamped, '/follower/wrench', SENSOR_QOS),
        }
        self.commands: dict[int, np.ndarray] = {}
        self.command_count = 0
        self.status: list[StatusReport] = []  # the follower's diagnostics reports, in arrival order
        self.typed: dict[str, dict[int, object]] = {spec.name: {} for spec in STATUS_TOPICS}
        self._subs = [
            n.create_subscription(JointState, '/follower/joint_command', self._on_command, COMMAND_QOS),
            n.create_subscription(DIAGNOSTICS.msg_type, DIAGNOSTICS.name, self._on_diagnostics, DIAGNOSTICS.profile),
        ]
        for spec in STATUS_TOPICS:
            self._subs.append(
                n.create_subscription(
                    spec.msg_type,
                    spec.in_namespace('follower'),
                    lambda m, name=spec.name: self.typed[name].__setitem__(step_index(m.header.stamp, 0.01), m),
                    spec.profile,
                )
            )
        self.executor = SingleThreadedExecutor(context=ctx)
        for node in (*nodes, self.node):
            self.executor.add_node(node)
        self.nodes = nodes

    def _on_command(self, msg):
        try:
            k = step_index(msg.header.stamp, 0.01)
        except ValueError:
            return  # the test's own malformed commands
        self.commands[k] = np.array(msg.effort)
        self.command_count += 1

    def spin(self, until=lambda: False, timeout=5.0, at_least=0.0):
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            self.executor.spin_once(timeout_sec=0.01)
            if time.monotonic() - start >= at_least and until():
                return True
        return until()

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.hardware_id == 'follower':
                self.status.append(StatusReport.from_values({kv.key: kv.value for kv in status.values}))

    def status_for(self, k, timeout=3.0):
        """The follower's report as of step k: the newest one about a step <= k that is not an own-state
        watchdog report. Reports come on every change of mode, flags or a counter and at least once a
        second, in step order: once one about step k or later is here, every earlier one is."""
        assert self.spin(lambda: any(r.step >= k for r in self.status), timeout), f'no report up to step {k}'
        return next(r for r in reversed(self.status) if r.step <= k and not r.flags & FLAG['state_stale'])

    def force_at(self, k, timeout=3.0):
        """F (world) that the follower published for step k."""
        assert self.spin(lambda: k in self.typed['force'], timeout), f'no force for step {k}'
        f = self.typed['force'][k].wrench.force
        return np.array([f.x, f.y, f.z])

    def wait_matched(self, topics=('leader', 'leader_full', 'follower', 'wrench')):
        assert self.spin(lambda: all(self.pub[t].get_subscription_count() > 0 for t in topics), 10.0)

    # --- messages ---------------------------------------------------------------------------
    def leader(self, k, names=LEADER, position=None, velocity=None, stamp_ns=None):
        r = self.ts[k]
        self.pub['leader'].publish(
            joint_state(
                stamp_from_ns(k * PERIOD_NS if stamp_ns is None else stamp_ns),
                names,
                cols(r, 'ql1') if position is None else position,
                cols(r, 'qdl1') if velocity is None else velocity,
            )
        )

    def leader_full(self, k, points=1, names=LEADER):
        r = self.ts[k]
        msg = JointTrajectory()
        msg.header.stamp = stamp_from_ns(k * PERIOD_NS)
        msg.joint_names = names
        for _ in range(points):
            p = JointTrajectoryPoint()
            p.positions, p.velocities = cols(r, 'ql1').tolist(), cols(r, 'qdl1').tolist()
            p.accelerations = cols(r, 'qddl1').tolist()
            msg.points.append(p)
        self.pub['leader_full'].publish(msg)

    def follower(self, k, names=FOLLOWER, position=None, velocity=None, stamp_ns=None):
        r = self.ts[k]
        self.pub['follower'].publish(
            joint_state(
                stamp_from_ns(k * PERIOD_NS if stamp_ns is None else stamp_ns),
                names,
                cols(r, 'q1') if position is None else position,
                cols(r, 'qd1') if velocity is None else velocity,
            )
        )

    def wrench(self, k, frame=FRAME, values=None):
        msg = WrenchStamped()
        msg.header.stamp = stamp_from_ns(k * PERIOD_NS)
        msg.header.frame_id = frame
        set_wrench(msg.wrench, self.wrenches[k] if values is None else values)
        self.pub['wrench'].publish(msg)

    def step(self, k, leader=True, wrench=True, follower=True):
        if leader:
            self.leader(k)
            self.leader_full(k)
        if wrench:
            self.wrench(k)
        if follower:
            self.follower(k)

    def expected_tau(self, k):
        return cols(self.ts[k], 'tau1')

    def close(self):
        self.executor.shutdown()
        for node in (*self.nodes, self.node):
            node.destroy_node()


def follower_node(ctx, *extra):
    return FollowerNode(context=ctx, parameter_overrides=[Parameter('scenario_file', value=SCENARIO), *extra])


def status_value(report, key):
    """A diagnostic value by its key (mode and flags as numbers, counters as integers, ages in s)."""
    if key == 'mode':
        return report.mode
    if key == 'flags':
        return report.flags
    value = dict(report.values())[key]
    return float(value) if key.endswith('_s') else int(value)


# --- bad messages (validation rows) ----------------------------------------------------------


def test_bad_messages_are_dropped_counted_per_reason_and_healthy_steps_match_headless(context, reference):
    node = follower_node(context)
    d = Driver(context, [node], reference)
    try:
        d.wait_matched()
        d.step(0)
        assert d.spin(lambda: 0 in d.commands)
        np.testing.assert_array_equal(d.commands[0], d.expected_tau(0))
        # step 1: every input once malformed first, then valid
        bad = [
            ('length', lambda: d.follower(1, position=np.zeros(5))),
            ('non_finite', lambda: d.follower(1, velocity=np.array([0, 0, math.nan, 0, 0, 0]))),
            ('names', lambda: d.follower(1, names=[*FOLLOWER[:5], 'elbow'])),
            ('empty', lambda: d.leader(1, position=np.array([]))),
            ('stamp_off_grid', lambda: d.leader(1, stamp_ns=PERIOD_NS + 1)),
            ('stamp_future', lambda: d.leader(1, stamp_ns=500 * PERIOD_NS)),
            ('stamp_backwards', lambda: d.wrench(0)),
            ('frame', lambda: d.wrench(1, frame='world')),
            ('non_finite', lambda: d.wrench(1, values=np.array([0, math.inf, 0, 0, 0, 0]))),
            ('empty', lambda: d.leader_full(1, points=0)),
            ('length', lambda: d.leader_full(1, points=2)),
        ]
        expected = dict.fromkeys(DROP_REASONS, 0)
        for reason, send in bad:
            send()
            expected[reason] += 1
            assert d.spin(lambda: node.dropped_by_reason == expected, 3.0), (reason, node.dropped_by_reason)
        assert 1 not in d.commands  # nothing computed from bad data
        # the same step, valid, and with the follower's joints listed in another order: reordered by name
        order = [3, 0, 5, 1, 4, 2]
        r = d.ts[1]
        d.leader(1)
        d.leader_full(1)
        d.wrench(1)
        d.follower(1, names=[FOLLOWER[i] for i in order], position=cols(r, 'q1')[order], velocity=cols(r, 'qd1')[order])
        assert d.spin(lambda: 1 in d.commands)
        np.testing.assert_array_equal(d.commands[1], d.expected_tau(1))  # bit-identical after reordering
        last = d.status_for(1)
        assert status_value(last, 'dropped') == len(bad)
        for reason in DROP_REASONS:
            assert status_value(last, f'dropped_{reason}') == expected[reason], reason
        assert status_value(last, 'mode') == MODE_HYBRID and status_value(last, 'flags') == 0
        assert node.faults == 0
    finally:
        d.close()


# --- watchdogs, lockstep (stamp rule) ---------------------------------------------------------


def test_lockstep_leader_stale_by_stamps_holds_then_recovers(context, reference):
    node = follower_node(context)
    d = Driver(context, [node], reference)
    try:
        d.wait_matched()
        for k in range(3):
            d.step(k)
        assert d.spin(lambda: 2 in d.commands)
        # the leader goes silent while follower states keep arriving (something else drives the plant)
        for k in range(3, 6):
            d.step(k, leader=False)
            d.spin(at_least=0.05, timeout=0.05)
        assert not any(k in d.commands for k in (3, 4, 5))  # newest follower step 5 - leader 2 = 3: not yet stale
        d.step(6, leader=False)
        assert d.spin(lambda: 6 in d.commands)
        assert not any(k in d.commands for k in (3, 4, 5))  # abandoned: the newest step is answered
        s = d.status_for(6)
        assert status_value(s, 'mode') == MODE_SAFE and int(status_value(s, 'flags')) & FLAG['leader_stale']
        assert status_value(s, 'leader_age_s') == pytest.approx(0.04)
        assert status_value(s, 'dropped_unsynchronised') >= 3
        assert np.all(np.isfinite(d.commands[6]))
        # The leader is back. Step 7 may still be held (its follower state can arrive before its leader
        # sample, and the leader was stale then); from step 8 on the leader is fresh again.
        d.step(7)
        assert d.spin(lambda: 7 in d.commands)
        d.step(8)
        assert d.spin(lambda: 8 in d.commands)
        s = d.status_for(8)
        assert status_value(s, 'mode') == MODE_HYBRID and status_value(s, 'flags') == 0
        assert status_value(s, 'leader_stale_steps') in (1, 2)
    finally:
        d.close()


def test_lockstep_wrench_stale_by_stamps_force_axes_fall_back(context, reference):
    node = follower_node(context)
    d = Driver(context, [node], reference)
    try:
        d.wait_matched()
        for k in range(45):  # in contact from ~0.4 s
            d.step(k)
        assert d.spin(lambda: 44 in d.commands)
        for k in range(45, 49):
            d.step(k, wrench=False)
        assert d.spin(lambda: 48 in d.commands)
        s = d.status_for(48)
        assert status_value(s, 'mode') == MODE_SAFE and int(status_value(s, 'flags')) == FLAG['wrench_stale']
        assert math.isnan(d.force_at(48)[1])  # F unknown
        assert np.all(np.isfinite(d.commands[48]))
        d.step(49)
        assert d.spin(lambda: 49 in d.commands)
        assert status_value(d.status_for(49), 'mode') == MODE_HYBRID
    finally:
        d.close()


# --- watchdogs, realtime (wall clock) ---------------------------------------------------------


def test_realtime_leader_stale_and_own_state_stale(context, reference):
    # 8 periods (80 ms) rather than the default 3: a loaded CI machine must not make a healthy step stale
    node = follower_node(
        context,
        Parameter('clock_mode', value='realtime'),
        *(Parameter(f'{x}_stale_periods', value=8) for x in ('leader', 'wrench', 'state')),
    )
    d = Driver(context, [node], reference)
    try:
        d.wait_matched()

        def tick(k, leader=True, follower=True):
            d.step(k, leader=leader, follower=follower, wrench=follower)
            d.spin(timeout=0.01, at_least=0.01)

        for k in range(10):
            tick(k)
        assert d.spin(lambda: 9 in d.commands, 2.0)
        assert status_value(d.status_for(9), 'mode') == MODE_HYBRID
        # leader silent for 20 periods of wall time: hold after 8
        for k in range(10, 30):
            tick(k, leader=False)
        assert d.spin(lambda: 29 in d.commands, 2.0)
        s = d.status_for(29)
        assert status_value(s, 'mode') == MODE_SAFE and int(status_value(s, 'flags')) & FLAG['leader_stale']
        assert all(np.all(np.isfinite(d.commands[k])) for k in range(10, 30) if k in d.commands)
        for k in range(30, 35):  # leader back after more than resync_after_periods: the law again, on the
            tick(k)  # reference blended back to the leader (resync_time_s), every input fresh
        assert d.spin(lambda: 34 in d.commands, 2.0)
        s, k = d.status_for(34), 34
        while int(status_value(s, 'flags')) & FLAG['leader_stale'] and k < 50:  # a loaded run (2026-12-17): the
            k += 1  # leader's first samples were taken after step 34's state; the blend lasts 50 steps
            tick(k)
            s = d.status_for(k)
        assert status_value(s, 'mode') == MODE_SAFE and int(status_value(s, 'flags')) == FLAG['resync'], k
        # own state stale: no state, no command; the watchdog reports mode 3 + state_stale
        count = d.command_count
        assert d.spin(lambda: int(status_value(d.status[-1], 'flags')) & FLAG['state_stale'], 2.0)
        assert status_value(d.status[-1], 'mode') == MODE_FAULT and node.state_stale
        assert d.command_count == count
        # Fresh data again: automatic recovery. Every input was silent, so step 25 (its state arriving
        # first) may still be answered by the fallbacks; from step 26 on everything is fresh.
        tick(35)
        assert d.spin(lambda: 35 in d.commands, 2.0) and not node.state_stale
        tick(36)
        assert d.spin(lambda: 36 in d.commands, 2.0)
        s = d.status_for(36)  # still blending (0.5 s from step 31): no stale flag, the blend only
        assert status_value(s, 'mode') == MODE_SAFE and int(status_value(s, 'flags')) == FLAG['resync']
    finally:
        d.close()


# --- guards through the node ------------------------------------------------------------------


def test_euler_singular_leader_gives_a_hold_command_not_a_stall(context, reference):
    from arm_sim.ik import solve_ik

    scenario, ts, _ = reference
    node = follower_node(context)
    d = Driver(context, [node], reference)
    try:
        d.wait_matched()
        d.step(0)
        assert d.spin(lambda: 0 in d.commands)
        q_sing = solve_ik(ArmModel(scenario.robot), np.array([0.0, 0.8, 1.0, 0.0, np.pi / 2, 0.0]), cols(ts[0], 'ql1'))
        d.leader(1, position=q_sing, velocity=np.zeros(6))
        d.leader_full(1)
        d.wrench(1)
        d.follower(1)
        assert d.spin(lambda: 1 in d.commands)  # lockstep is not stalled
        s = d.status_for(1)
        assert status_value(s, 'mode') == MODE_SAFE and int(status_value(s, 'flags')) & FLAG['euler_singularity']
        assert np.all(np.isfinite(d.commands[1])) and node.faults == 1
    finally:
        d.close()


def test_max_contact_force_runtime_parameter(context):
    node = follower_node(context)
    try:
        assert node.set_parameters([Parameter('max_contact_force', value=40)])[0].successful  # integer accepted
        assert node.safe.params.max_contact_force == 40.0
        bad = node.set_parameters_atomically(
            [Parameter('max_contact_force', value=-5.0), Parameter('K_pp', value=[1.0] * 6)]
        )
        assert not bad.successful and 'max_contact_force' in bad.reason
        assert node.safe.params.max_contact_force == 40.0 and node.get_parameter('K_pp').value[0] == 400.0
        ro = node.set_parameters([Parameter('leader_stale_periods', value=5)])[0]
        assert not ro.successful  # read-only
    finally:
        node.destroy_node()


# --- config validation of every node -----------------------------------------------------------

SCEN = Parameter('scenario_file', value=SCENARIO)


@pytest.mark.parametrize(
    'factory, overrides, key',
    [
        (FollowerNode, [SCEN, Parameter('K_pq', value=[1.0] * 6)], "'K_pq': unknown"),
        (FollowerNode, [SCEN, Parameter('leader_stale_periods', value=0)], "'leader_stale_periods': expected"),
        (FollowerNode, [SCEN, Parameter('max_contact_force', value='lots')], "'max_contact_force': expected"),
        (FollowerNode, [SCEN, Parameter('selection_force', value=[0, 1, 0])], "'selection_force': expected 6"),
        (FollowerNode, [SCEN, Parameter('K_fd', value=[40.0, 40.0, 0.0, 10.0, 10.0, 10.0])], "'K_fd': expected"),
        (PlantNode, [SCEN, Parameter('arm', value='leader'), Parameter('stepz', value=3)], "'stepz': unknown"),
        (
            PlantNode,
            [SCEN, Parameter('arm', value='leader'), Parameter('command_timeout_periods', value=-1)],
            "'command_timeout_periods'",
        ),
        (WallSensorNode, [SCEN, Parameter('clock', value='lockstep')], "'clock': unknown"),
        (WallSensorNode, [SCEN, Parameter('clock_mode', value='fast')], "'clock_mode'"),
        (LeaderNode, [SCEN, Parameter('scenario', value=SCENARIO)], "'scenario': unknown"),
        (LockstepClock, [Parameter('perod', value=0.01)], "'perod': unknown"),
        (LockstepClock, [Parameter('plants', value=['leader', 'leader'])], "'plants': duplicate"),
    ],
)
def test_nodes_refuse_bad_or_unknown_parameters(context, factory, overrides, key):
    with pytest.raises(ParameterError, match=key):
        factory(context=context, parameter_overrides=overrides)


@pytest.mark.parametrize(
    'factory, overrides',
    [
        (FollowerNode, [SCEN, Parameter('world_frame', value=3)]),
        (LockstepClock, [Parameter('period', value=1)]),  # an integer for a double
        (PlantNode, [SCEN, Parameter('steps', value='many')]),
    ],
)
def test_wrong_parameter_types_name_the_key(context, factory, overrides):
    from rclpy.exceptions import ParameterException

    with pytest.raises(ParameterException, match=overrides[-1].name):
        factory(context=context, parameter_overrides=overrides)


@pytest.mark.parametrize(
    'factory, name, value',
    [
        (PlantNode, 'arm', 'follower'),
        (WallSensorNode, 'scenario_file', 'const_step'),
        (LeaderNode, 'clock_mode', 'realtime'),
        (LockstepClock, 'steps', 5),
    ],
)
def test_other_nodes_reject_runtime_parameter_changes(context, factory, name, value):
    overrides = [] if factory is LockstepClock else [SCEN]
    kwargs = {'namespace': 'leader'} if factory in (PlantNode, LeaderNode) else {}
    node = factory(context=context, parameter_overrides=overrides, **kwargs)
    try:
        before = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and node.get_parameter(name).value == before
        atomic = node.set_parameters_atomically([Parameter(name, value=value)])
        assert not atomic.successful
    finally:
        node.destroy_node()


def test_bad_scenario_file_refuses_with_one_line_naming_the_key(tmp_path):
    import subprocess
    import sys

    import yaml

    source = load_scenario(SCENARIO).source
    source['follower']['gains']['K_pp'] = [400, 400, 400]
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(source))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    res = subprocess.run(
        [sys.executable, '-m', 'hybrid_follower.follower_node', '--ros-args', '-p', f'scenario_file:={bad}'],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert res.returncode == 1
    lines = [line for line in (res.stdout + res.stderr).splitlines() if 'refusing to start' in line]
    assert len(lines) == 1 and 'follower.gains.K_pp: expected a list of 6' in lines[0]
    bad.write_text('steps: [\n')  # an unparsable parameter file given to rcl
    res = subprocess.run(
        [sys.executable, '-m', 'arm_sim.clock_node', '--ros-args', '--params-file', str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert res.returncode == 1 and 'Traceback' not in res.stderr
    assert 'refusing to start: cannot parse the ROS arguments' in res.stdout + res.stderr


# --- the other subscribers -------------------------------------------------------------------


def test_plant_drops_bad_commands_per_reason_and_accepts_reordered_names(context, reference):
    _, ts, _ = reference
    plant = PlantNode(context=context, namespace='follower', parameter_overrides=[SCEN])
    d = Driver(context, [plant], reference)
    clock_pub = d.node.create_publisher(__import__('rosgraph_msgs.msg', fromlist=['Clock']).Clock, '/clock', 10)
    cmd_pub = d.node.create_publisher(JointState, '/follower/joint_command', COMMAND_QOS)
    try:
        from rosgraph_msgs.msg import Clock

        assert d.spin(lambda: clock_pub.get_subscription_count() > 0 and cmd_pub.get_subscription_count() > 0, 10)
        clock_pub.publish(Clock(clock=stamp_from_ns(0)))
        assert d.spin(lambda: plant._published_k == 0)
        tau = cols(ts[0], 'tau1')
        sends = [
            ('length', joint_state(stamp_from_ns(0), FOLLOWER, effort=tau[:5])),
            ('names', joint_state(stamp_from_ns(0), LEADER, effort=tau)),
            ('non_finite', joint_state(stamp_from_ns(0), FOLLOWER, effort=np.full(6, np.nan))),
            ('stamp_future', joint_state(stamp_from_ns(3 * PERIOD_NS), FOLLOWER, effort=tau)),
            ('stamp_off_grid', joint_state(stamp_from_ns(7), FOLLOWER, effort=tau)),
        ]
        for i, (reason, msg) in enumerate(sends):
            cmd_pub.publish(msg)
            assert d.spin(lambda i=i: plant.dropped == i + 1, 3.0), reason
            assert plant.dropped_by_reason[reason] >= 1
        assert plant.k == 0  # never moved by a bad command
        order = [5, 4, 3, 2, 1, 0]
        cmd_pub.publish(joint_state(stamp_from_ns(0), [FOLLOWER[i] for i in order], effort=tau[order]))
        assert d.spin(lambda: plant.k == 1)
        np.testing.assert_array_equal(plant.plant.q, cols(ts[1], 'q1'))  # the reordered torque, bit for bit
        cmd_pub.publish(joint_state(stamp_from_ns(0), FOLLOWER, effort=tau))  # the same step again
        assert d.spin(lambda: plant.dropped_by_reason['stamp_backwards'] == 1, 3.0)
    finally:
        d.close()


def test_realtime_plant_command_watchdog_applies_its_own_hold(context, reference):
    from rosgraph_msgs.msg import Clock

    plant = PlantNode(
        context=context,
        namespace='follower',
        parameter_overrides=[
            SCEN,
            Parameter('clock_mode', value='realtime'),
            Parameter('command_timeout_periods', value=5),
        ],
    )
    d = Driver(context, [plant], reference)
    clock_pub = d.node.create_publisher(Clock, '/clock', 10)
    try:
        assert d.spin(lambda: clock_pub.get_subscription_count() > 0, 10)
        clock_pub.publish(Clock(clock=stamp_from_ns(0)))
        assert d.spin(lambda: plant.k >= 20, 3.0)  # no controller at all
        assert plant.held_periods >= 10
        assert np.all(np.isfinite(plant.plant.q))
        assert np.max(np.abs(plant.plant.qd)) < 0.05  # braked, not falling
    finally:
        d.close()


def test_sensor_and_leader_drop_bad_states_per_reason(context, reference):
    sensor = WallSensorNode(context=context, namespace='follower', parameter_overrides=[SCEN])
    leader = LeaderNode(context=context, namespace='leader', parameter_overrides=[SCEN])
    d = Driver(context, [sensor, leader], reference)
    try:
        d.wait_matched(('leader', 'follower'))
        d.follower(0)
        d.leader(0)
        assert d.spin(lambda: sensor.last_k == 0 and leader.last_k == 0)
        d.follower(1, names=['a'] * 6)
        d.leader(1, velocity=np.array([0.0, math.nan, 0, 0, 0, 0]))
        d.follower(0)
        d.leader(2, stamp_ns=400 * PERIOD_NS)
        assert d.spin(lambda: sensor.dropped == 2 and leader.dropped == 2, 3.0)
        assert sensor.dropped_by_reason['names'] == 1 and sensor.dropped_by_reason['stamp_backwards'] == 1
        assert leader.dropped_by_reason['non_finite'] == 1 and leader.dropped_by_reason['stamp_future'] == 1
    finally:
        d.close()


def test_realtime_plant_integrates_skipped_periods_and_publishes_its_loop_timing(context, reference):
    """A stalled timer (simulated: the plant's clock origin moved 3 periods back) makes the next tick
    integrate the skipped periods too, so the stamps stay on the wall-clock grid; the plant's own
    loop_timing rows report every tick, with the stall as a long period."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    plant = PlantNode(
        context=context,
        namespace='follower',
        parameter_overrides=[
            SCEN,
            Parameter('clock_mode', value='realtime'),
            Parameter('command_timeout_periods', value=0),
        ],
    )
    d = Driver(context, [plant], reference)
    clock_pub = d.node.create_publisher(Clock, '/clock', 10)
    rows = []
    d.node.create_subscription(
        Float64MultiArray,
        '/follower/plant_loop_timing',
        lambda m: rows.append(np.reshape(m.data, (m.layout.dim[0].size, 5))),
        10,
    )
    try:
        assert d.spin(lambda: clock_pub.get_subscription_count() > 0, 10)
        clock_pub.publish(Clock(clock=stamp_from_ns(0)))
        assert d.spin(lambda: plant.k >= 5, 3.0)
        k_before, skipped_before = plant.k, plant.skipped_periods  # a loaded machine may have skipped some already
        # as if this tick came four periods after the last one (three ticks missed); half a period of slack for
        # the time until _on_tick reads the clock (a loaded run, 2026-12-17: with a tenth, 4 skipped, not 3)
        plant._start_ns = time.monotonic_ns() - (k_before + 4) * plant._period_ns - plant._period_ns // 2
        plant._on_tick()
        jump = plant.k - k_before
        assert jump >= 4 and plant.skipped_periods - skipped_before == jump - 1, (jump, plant.skipped_periods)
        assert d.spin(lambda: bool(rows), 3.0)  # published about once a second
        data = np.concatenate(rows)
        assert data[0, 0] == 0 and np.all(np.diff(data[:, 0]) >= 1)  # steps in order (the jump: 4)
        assert np.max(np.diff(data[:, 0])) >= jump
    finally:
        d.close()
