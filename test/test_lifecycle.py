"""The controllers as managed nodes: transitions through the standard lifecycle services, as
``ros2 lifecycle set`` calls them, and what each state does (in one process, fresh Context per test).

Lockstep: an inactive controller commands nothing and keeps its inputs, so activation answers the
pending step (bit-identical to headless). Realtime: an inactive controller commands nothing and the
plant's own hold takes over.
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from arm_sim.plant_node import PlantNode
from hybrid_common.qos import COMMAND_QOS, STATE_QOS
from hybrid_common.stamps import stamp_from_ns
from hybrid_follower.follower_node import FollowerNode
from hybrid_leader.leader_node import LeaderNode
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from test_faults_inprocess import PERIOD_NS, SCENARIO, Driver, cols
from test_faults_inprocess import reference as reference  # the fixture, shared
from wall_sensor.sensor_node import WallSensorNode

REALTIME_SCENARIO = (
    Path(__file__).resolve().parents[1] / 'config' / 'scenarios' / 'extra' / 'stall_contact.yaml'
)  # delay-tolerant K_fp (its header)
MANUAL = Parameter('autostart', value=False)


class LifecycleClient:
    """``ros2 lifecycle get|set`` for one node: the standard ``~/get_state`` and ``~/change_state`` services."""

    def __init__(self, node: rclpy.node.Node, executor, target: str) -> None:
        self.executor = executor
        self._get = node.create_client(GetState, f'{target}/get_state')
        self._change = node.create_client(ChangeState, f'{target}/change_state')

    def _call(self, client, request, timeout: float = 10.0):
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            assert time.monotonic() < deadline, f'{client.srv_name} not available'
            self.executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done():
            assert time.monotonic() < deadline, f'{client.srv_name}: no answer'
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def state(self) -> int:
        return self._call(self._get, GetState.Request()).current_state.id

    def set(self, transition_id: int) -> bool:
        return self._call(self._change, ChangeState.Request(transition=Transition(id=transition_id))).success


def _spin(executor, seconds: float, until=lambda: False) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if until():
            return True
    return until()


def test_follower_transitions_through_the_lifecycle_services(context):
    node = FollowerNode(context=context, parameter_overrides=[Parameter('scenario_file', value=SCENARIO), MANUAL])
    client_node = rclpy.create_node('lifecycle_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client_node)
    lc = LifecycleClient(client_node, executor, '/follower_controller')

    def command_publishers() -> int:
        return len(node.get_publishers_info_by_topic('/follower/joint_command'))

    try:
        assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED and command_publishers() == 0
        assert node.get_parameter('K_pp').type_ == Parameter.Type.NOT_SET  # the scenario's, from configure
        assert not lc.set(Transition.TRANSITION_ACTIVATE)  # not from unconfigured
        assert lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == State.PRIMARY_STATE_INACTIVE and not node.active and command_publishers() == 1
        assert list(node.get_parameter('K_pp').value) == [400.0, 400.0, 400.0, 100.0, 100.0, 100.0]
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        assert lc.state() == State.PRIMARY_STATE_ACTIVE and node.active
        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        assert lc.state() == State.PRIMARY_STATE_INACTIVE and not node.active
        assert lc.set(Transition.TRANSITION_CLEANUP)
        assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED and command_publishers() == 0 and node.safe is None
        assert lc.set(Transition.TRANSITION_CONFIGURE)  # again: a cleaned-up node configures anew
        assert lc.state() == State.PRIMARY_STATE_INACTIVE
        assert lc.set(Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert lc.state() == State.PRIMARY_STATE_FINALIZED and node.finalized  # run_node ends the process
    finally:
        executor.shutdown()
        client_node.destroy_node()
        node.destroy_node()


def test_failed_configure_reports_failure_and_stays_unconfigured(context):
    node = FollowerNode(context=context, parameter_overrides=[Parameter('scenario_file', value='no_such'), MANUAL])
    try:
        assert node.trigger_configure() != rclpy.lifecycle.TransitionCallbackReturn.SUCCESS
        assert node.lifecycle_state == 'unconfigured' and "unknown scenario 'no_such'" in str(node.transition_error)
    finally:
        node.destroy_node()


def test_inactive_follower_commands_nothing_and_activation_answers_the_pending_step(context, reference):
    """Lockstep: inputs of step 0 arrive while inactive -> no command; activate -> the headless command."""
    node = FollowerNode(context=context, parameter_overrides=[Parameter('scenario_file', value=SCENARIO), MANUAL])
    d = Driver(context, [node], reference)
    lc = LifecycleClient(d.node, d.executor, '/follower_controller')
    try:
        assert lc.set(Transition.TRANSITION_CONFIGURE)
        d.wait_matched()
        d.step(0)
        assert not d.spin(lambda: 0 in d.commands, timeout=0.5)  # inactive: nothing
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        assert d.spin(lambda: 0 in d.commands)
        np.testing.assert_array_equal(d.commands[0], d.expected_tau(0))
        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        d.step(1)
        assert not d.spin(lambda: 1 in d.commands, timeout=0.5)
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        assert d.spin(lambda: 1 in d.commands)
        np.testing.assert_array_equal(d.commands[1], d.expected_tau(1))
        assert node.dropped == 0
    finally:
        d.close()


def test_inactive_leader_answers_nothing_and_activation_answers_the_newest_state(context, reference):
    _, ts, _ = reference
    overrides = [Parameter('scenario_file', value=SCENARIO), MANUAL]
    node = LeaderNode(context=context, namespace='leader', parameter_overrides=overrides)
    probe = rclpy.create_node('leader_probe', context=context)
    commands: dict[int, np.ndarray] = {}
    states = probe.create_publisher(JointState, '/leader/joint_states', STATE_QOS)
    probe.create_subscription(
        JointState,
        '/leader/joint_command',
        lambda m: commands.__setitem__((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) // PERIOD_NS, m),
        COMMAND_QOS,
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)
    lc = LifecycleClient(probe, executor, '/leader/leader_controller')
    names = [f'leader_joint_{i}' for i in range(1, 7)]
    try:
        assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert lc.set(Transition.TRANSITION_CONFIGURE)
        assert _spin(executor, 10.0, lambda: states.get_subscription_count() > 0)
        msg = JointState(name=names, position=cols(ts[0], 'ql1').tolist(), velocity=cols(ts[0], 'qdl1').tolist())
        msg.header.stamp = stamp_from_ns(0)
        states.publish(msg)
        assert not _spin(executor, 0.5, lambda: bool(commands))  # inactive: no answer
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        assert _spin(executor, 5.0, lambda: 0 in commands) and node.last_k == 0
        assert lc.set(Transition.TRANSITION_DEACTIVATE) and lc.set(Transition.TRANSITION_CLEANUP)
        assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED and node.controller is None
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


@pytest.mark.flaky(reruns=1)  # wall-clock timing on a shared machine (as test_graph_inprocess's realtime test)
def test_inactive_follower_in_realtime_commands_nothing_while_the_plant_holds(context, realtime_priority):
    scen = Parameter('scenario_file', value=str(REALTIME_SCENARIO))
    realtime = Parameter('clock_mode', value='realtime')
    follower_plant = PlantNode(context=context, namespace='follower', parameter_overrides=[scen, realtime])
    follower = FollowerNode(context=context, parameter_overrides=[scen, realtime, MANUAL])
    nodes = [
        PlantNode(context=context, namespace='leader', parameter_overrides=[scen, realtime]),
        follower_plant,
        WallSensorNode(context=context, namespace='follower', parameter_overrides=[scen, realtime]),
        LeaderNode(context=context, namespace='leader', parameter_overrides=[scen, realtime]),
        follower,
    ]
    probe = rclpy.create_node('command_probe', context=context)
    commands: list[int] = []
    probe.create_subscription(JointState, '/follower/joint_command', lambda m: commands.append(1), COMMAND_QOS)
    start = probe.create_publisher(Clock, '/clock', 10)  # the coordinator's t_0: the plants' common start
    executor = SingleThreadedExecutor(context=context)
    for n in (*nodes, probe):
        executor.add_node(n)
    lc = LifecycleClient(probe, executor, '/follower_controller')

    def graph_up() -> bool:
        return (
            start.get_subscription_count() == 2
            and probe.count_subscribers('/follower/joint_states') >= 2
            and probe.count_subscribers('/leader/joint_states') >= 2
            and probe.count_publishers('/leader/joint_command') == 1
            and probe.count_publishers('/follower/joint_command') == 1
        )

    try:
        assert lc.set(Transition.TRANSITION_CONFIGURE)  # inactive: topics exist, commanding nothing
        assert _spin(executor, 30.0, graph_up)
        start.publish(Clock())
        assert _spin(executor, 5.0, lambda: follower_plant.k > 0)
        q0 = follower_plant.plant.q.copy()
        # the plant's own hold takes over after command_timeout_periods (10) without a command
        assert _spin(executor, 5.0, lambda: follower_plant.held_periods > 20), follower_plant.held_periods
        assert not commands and follower.last_k == -1
        assert np.all(np.isfinite(follower_plant.plant.q)) and np.max(np.abs(follower_plant.plant.q - q0)) < 0.05
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        # commands flow and the hold ends (the late start's catch-up with the leader is not this test's subject)
        assert _spin(executor, 3.0, lambda: len(commands) >= 5) and follower.last_k > 0
        held = follower_plant.held_periods
        _spin(executor, 0.2)
        assert follower_plant.held_periods == held
    finally:
        executor.shutdown()
        for n in (*nodes, probe):
            n.destroy_node()
