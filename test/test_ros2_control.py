"""The ros2_control interface profile: conversions, and the plant node speaking it (realtime)."""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import time

import numpy as np
import pytest
from hybrid_common.ros2_control import (
    ROS2_CONTROL_QOS,
    broadcast_vectors,
    command_vector,
    commands_topic,
    wrench_topic,
)
from hybrid_common.validation import MessageError

SPIN_DEADLINE_S = 30.0


def test_broadcast_vectors_pick_the_wanted_joints_in_any_order() -> None:
    names = ['finger', 'j3', 'j1', 'j2']
    fields = {'position': [9.0, 3.0, 1.0, 2.0], 'velocity': [0.0, 30.0, 10.0, 20.0]}
    out = broadcast_vectors(names, fields, ['j1', 'j2', 'j3'], 'joint_states')
    np.testing.assert_array_equal(out['position'], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out['velocity'], [10.0, 20.0, 30.0])
    with pytest.raises(MessageError, match='missing') as info:
        broadcast_vectors(names, fields, ['j1', 'j4'], 'joint_states')
    assert info.value.reason == 'names'
    with pytest.raises(MessageError) as info:
        broadcast_vectors(names, {'position': [1.0, 2.0]}, ['j1'], 'joint_states')
    assert info.value.reason == 'length'
    with pytest.raises(MessageError) as info:
        broadcast_vectors(names, {'position': [0.0, 0.0, float('nan'), 0.0]}, ['j1'], 'joint_states')
    assert info.value.reason == 'non_finite'
    with pytest.raises(MessageError) as info:
        command_vector([1.0, 2.0], 3)
    assert info.value.reason == 'length'
    assert wrench_topic('/ft/') == 'ft/wrench' and commands_topic('effort_controller') == 'effort_controller/commands'
    with pytest.raises(ValueError, match='force torque broadcaster'):
        wrench_topic('  ')


def test_plant_node_speaks_the_ros2_control_profile(context) -> None:
    """A Panda follower plant in ros2_control mode: broadcaster-style joint_states (finger joints included),
    the F/T broadcaster's wrench, and Float64MultiArray efforts applied from their arrival."""
    from arm_sim.plant_node import PlantNode
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    params = [
        Parameter('scenario_file', value='robots/panda_table_circle'),
        Parameter('clock_mode', value='realtime'),
        Parameter('interface_profile', value='ros2_control'),
        Parameter('command_timeout_periods', value=0),
    ]
    plant = PlantNode(context=context, namespace='follower', parameter_overrides=params)
    probe = rclpy_node(context)
    states: list[JointState] = []
    wrenches: list[WrenchStamped] = []
    probe.create_subscription(JointState, '/follower/joint_states', states.append, 10)  # default QoS, as echo
    probe.create_subscription(WrenchStamped, '/follower/force_torque_sensor_broadcaster/wrench', wrenches.append, 10)
    commands = probe.create_publisher(Float64MultiArray, '/follower/effort_controller/commands', ROS2_CONTROL_QOS)
    clock = probe.create_publisher(Clock, '/clock', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(plant)
    executor.add_node(probe)
    try:
        deadline = time.monotonic() + SPIN_DEADLINE_S
        while (plant.count_subscribers('/follower/joint_states') < 1 or commands.get_subscription_count() < 1) and (
            time.monotonic() < deadline
        ):
            executor.spin_once(timeout_sec=0.05)
        clock.publish(Clock())  # the start signal
        while len(states) < 5 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if plant.count_subscribers('/clock') and plant._timer is None:
                clock.publish(Clock())
        assert len(states) >= 5 and wrenches, (len(states), len(wrenches))
        names = list(states[-1].name)
        assert names[:7] == [f'panda_joint{i}' for i in range(1, 8)]
        assert set(names[7:]) == {'panda_finger_joint1', 'panda_finger_joint2'}  # extra joints a controller ignores
        np.testing.assert_allclose(states[-1].position[:7], plant.plant.q, atol=1.0)
        assert wrenches[-1].header.frame_id == plant.sensor_frame
        hold = np.array(plant.plant.tau, dtype=float)
        commands.publish(Float64MultiArray(data=[float(v) for v in hold + 0.5]))
        # until the command has arrived (a deadline, not a wall-clock window: a loaded machine delivers later)
        deadline = time.monotonic() + SPIN_DEADLINE_S
        while not np.allclose(plant.plant.tau, hold + 0.5) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        np.testing.assert_allclose(plant.plant.tau, hold + 0.5)  # the command is being held
        commands.publish(Float64MultiArray(data=[1.0, 2.0]))  # wrong length: dropped and counted
        deadline = time.monotonic() + SPIN_DEADLINE_S
        while plant.dropped_by_reason['length'] < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert plant.dropped_by_reason['length'] == 1
        np.testing.assert_allclose(plant.plant.tau, hold + 0.5)  # the dropped command changed nothing
    finally:
        executor.shutdown()
        plant.destroy_node()
        probe.destroy_node()


def rclpy_node(context):
    from rclpy.node import Node

    return Node('ros2_control_probe', context=context)


def _run_realtime(context, profile: str, seconds: float, scenario: str = 'robots/ur5_table_circle') -> dict[str, float]:
    """A realtime run of ``scenario`` in one process on ``profile``: the follower's mean contact force and
    distance to the leader's tool over the second half."""
    from arm_sim.clock_node import LockstepClock
    from arm_sim.plant_node import PlantNode
    from hybrid_follower.follower_node import FollowerNode
    from hybrid_leader.leader_node import LeaderNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from wall_sensor.sensor_node import WallSensorNode

    common = [Parameter('scenario_file', value=scenario), Parameter('clock_mode', value='realtime')]
    rc = [Parameter('interface_profile', value=profile)]
    estimated = [Parameter('leader_acceleration', value='estimated')]
    nodes = [
        PlantNode(context=context, namespace='leader', parameter_overrides=common + rc),
        PlantNode(context=context, namespace='follower', parameter_overrides=common + rc),
        LeaderNode(context=context, namespace='leader', parameter_overrides=common + rc),
        FollowerNode(context=context, parameter_overrides=common + rc + estimated),
    ]
    if profile == 'native':
        nodes.append(WallSensorNode(context=context, namespace='follower', parameter_overrides=common))
    start = Node_start(context)
    executor = SingleThreadedExecutor(context=context)
    for node in [*nodes, start.node]:
        executor.add_node(node)
    leader_plant, follower_plant = nodes[0], nodes[1]
    try:
        deadline = time.monotonic() + SPIN_DEADLINE_S
        while leader_plant._timer is None and time.monotonic() < deadline:  # the start signal, once all are up
            executor.spin_once(timeout_sec=0.05)
            start.kick(
                ready=follower_plant.count_subscribers('/clock') > 0 and leader_plant.count_subscribers('/clock') > 0
            )
        assert leader_plant._timer is not None, 'the plants never started'
        begin = time.monotonic()
        plant, model, leader = follower_plant.plant, follower_plant.model, leader_plant.plant
        data, leader_data = model.new_data(), leader_plant.model.new_data()
        forces, errors = [], []
        contact = (
            plant.contact_wrench if hasattr(plant, 'sensor_wrench') else lambda: plant.contact_wrench(plant.q, plant.qd)
        )
        while time.monotonic() - begin < seconds:
            executor.spin_once(timeout_sec=0.02)
            if time.monotonic() - begin > seconds / 2:  # the settled half: sample the plants as they are
                forces.append(contact()[2])
                _, tool = model.flange_pose(data, plant.q)
                _, leader_tool = leader_plant.model.flange_pose(leader_data, leader.q)
                errors.append(np.linalg.norm(tool[:2] - leader_tool[:2]))
        return {'force_z': float(np.mean(forces)), 'xy_error': float(np.mean(errors)), 'samples': len(forces)}
    finally:
        executor.shutdown()
        for node in [*nodes, start.node]:
            node.destroy_node()
    _ = LockstepClock  # the graph's coordinator is not needed: one process, one start signal


class Node_start:
    """Publishes the /clock start signal (what the coordinator's start_only mode does) until the plants run."""

    def __init__(self, context) -> None:
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        self.node = Node('start_signal', context=context)
        self._pub = self.node.create_publisher(Clock, '/clock', 10)
        self._clock = Clock

    def kick(self, ready: bool) -> None:
        if ready:
            self._pub.publish(self._clock())


# Wall-clock realtime, five nodes on one single-threaded executor in pytest's process, under SCHED_FIFO
# (conftest.realtime_priority): 8 runs at normal priority on an idle machine (2026-12-16) gave mean |F|
# 14.9-15.1 N and xy 0.4-0.9 mm in 5, but 13.1-13.7 N / 2.0-2.5 mm and once 17.6 N / 24 mm in the runs where
# the executor came round a third less often; under full CPU load 31 N / 187 mm. Bounds: 3 N and 10 mm, a
# follower on a broken profile (wrong joint order, no wrench) is off by far more; rerun up to twice.
@pytest.mark.flaky(reruns=2)
def test_follower_on_the_ros2_control_profile_tracks_and_regulates_force(context, tmp_path, realtime_priority) -> None:
    """The whole loop on ros2_control's conventions (broadcaster joint_states and wrench, Float64MultiArray
    efforts, estimated leader q̈) presses 15 N and follows the leader as the loop on our own topics does
    (the headless loop, which the lockstep graph reproduces bit for bit: test_graph_*)."""
    from hybrid_bringup.headless import HeadlessSimulation
    from hybrid_bringup.scenario import load_scenario

    sim = HeadlessSimulation(
        load_scenario('robots/ur5_table_circle').with_duration(4.0), leader_acceleration='estimated'
    )
    sim.run()
    reference = sim.follower_plant.contact_wrench(sim.follower_plant.q, sim.follower_plant.qd)[2]  # settled at 4 s
    result = _run_realtime(context, 'ros2_control', 4.0)
    assert reference == pytest.approx(-15.0, abs=0.2)
    assert result['samples'] > 20, result
    assert result['force_z'] == pytest.approx(reference, abs=3.0), result  # mean F on the table, 15 N down
    assert result['xy_error'] < 10e-3, result  # mean distance to the leader's tool (latency at 0.09 m/s)
