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


REALTIME_STEPS = 400
"""The process graph's run: 4 s at 100 Hz, the settled second half measured."""


class BroadcastRecord:
    """What a probe got from one arm's broadcaster-style ``joint_states``: (q, q̇) of ``joints`` per stamp step
    k (any joint order, extras ignored), and the wall-clock (monotonic) origin of the arm's step grid: the
    earliest receive time minus k T over every message, the instant of step 0 plus the smallest latency."""

    def __init__(self, node, topic: str, joints: list[str], period: float) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.states: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.origin_s = float('inf')
        self._topic, self._joints, self._period = topic, joints, period
        # every sample of the run kept (reliable, deep): a probe that spins late still loses none
        qos = QoSProfile(depth=2 * REALTIME_STEPS, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(JointState, topic, self._keep, qos)

    def _keep(self, msg) -> None:
        from hybrid_common.stamps import step_index

        received = time.monotonic()
        k = step_index(msg.header.stamp, self._period)
        out = broadcast_vectors(
            list(msg.name), {'position': msg.position, 'velocity': msg.velocity}, self._joints, self._topic
        )
        self.states[k] = (out['position'], out['velocity'])
        self.origin_s = min(self.origin_s, received - k * self._period)


def _record_process_graph(context, tmp_path, sim, scenario: str) -> tuple[BroadcastRecord, BroadcastRecord]:
    """The four nodes on the ros2_control profile, each its own process (as a deployment runs them) under
    SCHED_FIFO :data:`conftest.REALTIME_TEST_PRIORITY` (refused: a warning, normal priority), started by one
    /clock signal once that writer has matched both plants; the plants stop after :data:`REALTIME_STEPS`
    and must exit 0 (not diverged). Returns what the two broadcasters published, (q, q̇) per stamp step k:
    (leader, follower)."""
    from conftest import REALTIME_TEST_PRIORITY
    from hybrid_bringup.graph_runner import ros_command
    from hybrid_bringup.processes import GraphRun, NodeProcess, isolated_env
    from hybrid_common.loop_timing import RT_PRIORITY_ENV
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    common = {'scenario_file': scenario, 'clock_mode': 'realtime', 'interface_profile': 'ros2_control'}
    plant = {**common, 'steps': REALTIME_STEPS}
    commands = [
        ('/leader/plant', ros_command('arm_sim.plant_node', 'leader', {**plant, 'arm': 'leader'}, 'plant')),
        ('/follower/plant', ros_command('arm_sim.plant_node', 'follower', {**plant, 'arm': 'follower'}, 'plant')),
        ('/leader/controller', ros_command('hybrid_leader.leader_node', 'leader', common, 'controller')),
        (
            '/follower/controller',
            ros_command(
                'hybrid_follower.follower_node',
                'follower',
                {**common, 'leader_acceleration': 'estimated', 'follower_namespace': 'follower'},
                'controller',
            ),
        ),
    ]
    processes = [
        NodeProcess(name, argv, tmp_path / f'{name.strip("/").replace("/", "_")}.log') for name, argv in commands
    ]
    env = isolated_env(int(os.environ['ROS_DOMAIN_ID']))
    env[RT_PRIORITY_ENV] = str(REALTIME_TEST_PRIORITY)
    period = sim.scenario.control_period
    probe = rclpy_node(context)
    leader = BroadcastRecord(probe, '/leader/joint_states', list(sim.leader_model.joint_names), period)
    follower = BroadcastRecord(probe, '/follower/joint_states', list(sim.plant_model.joint_names), period)
    start = probe.create_publisher(Clock, '/clock', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    run = GraphRun(processes, env)
    wanted = {  # topic -> (publishers, subscribers) every node of the loop adds, the probe's included
        '/clock': (1, 2),
        '/leader/joint_states': (1, 3),  # the leader controller, the follower controller, the probe
        '/follower/joint_states': (1, 2),
        '/follower/force_torque_sensor_broadcaster/wrench': (1, 1),
        '/leader/effort_controller/commands': (1, 1),
        '/follower/effort_controller/commands': (1, 1),
    }

    def missing() -> list[str]:
        return [
            t
            for t, (pubs, subs) in wanted.items()
            if probe.count_publishers(t) < pubs or probe.count_subscribers(t) < subs
        ]

    def ended() -> str:
        return '; '.join(
            f'{p.name} {p.how_it_ended()}: {p.tail(5)}' for p in processes if p.returncode() not in (None, 0)
        )

    try:
        run.start()
        deadline = time.monotonic() + 60.0  # four interpreters importing pinocchio on a loaded machine
        # the one start signal, once this writer has matched both plants (its own count, not the graph's
        # view: a plant that gets it later starts later, and its steps are then offset from the other's)
        while (missing() or start.get_subscription_count() < 2) and not ended() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert not missing() and not ended(), f'the graph never formed: missing {missing()}; {ended()}'
        assert start.get_subscription_count() == 2, 'the plants never matched the start signal'
        start.publish(Clock())
        while not (leader.states and follower.states) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert leader.states and follower.states, 'the plants never started'
        deadline = time.monotonic() + 3 * REALTIME_STEPS * period + 10.0
        last = REALTIME_STEPS - 1
        plants = [p for p in processes if p.name.endswith('/plant')]
        while not (last in leader.states and last in follower.states) and not ended() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        while any(p.returncode() is None for p in plants) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)  # a plant exits 0 after its last period (1 if it diverged)
    finally:
        executor.shutdown()
        probe.destroy_node()
        codes = run.stop()
    assert codes['/leader/plant'] == 0 and codes['/follower/plant'] == 0, (codes, ended())
    return leader, follower


def _settled_half(sim, leader: BroadcastRecord, follower: BroadcastRecord) -> dict[str, float]:
    """Mean follower contact F_z (the plant's own contact model at the published (q, q̇)) and distance of its
    tool to the leader's in the table plane at the same instant, over the follower's steps of the second half.

    Same instant: follower step k with leader step k + offset, offset = the two grids' origins apart in
    periods. One start signal starts both plants, but a plant that has not matched the signal's writer from
    its own side yet gets it later, by the writer's repair (only a graph run's start barrier waits for both
    sides). Measured with the probe at normal priority under the SCHED_FIFO nodes: 3 runs of 8 started 10-15
    periods apart; with the probe at their priority (:func:`conftest.realtime_priority`) 0-1 in 8 of 8."""
    period = sim.scenario.control_period
    offset = round((follower.origin_s - leader.origin_s) / period)
    steps = [k for k in sorted(follower.states) if k >= REALTIME_STEPS // 2 and k + offset in leader.states]
    data, leader_data = sim.plant_model.new_data(), sim.leader_model.new_data()
    forces, errors = [], []
    for k in steps:
        q, qd = follower.states[k]
        forces.append(sim.follower_plant.contact_wrench(q, qd)[2])
        _, tool = sim.plant_model.flange_pose(data, q)
        _, leader_tool = sim.leader_model.flange_pose(leader_data, leader.states[k + offset][0])
        errors.append(np.linalg.norm(tool[:2] - leader_tool[:2]))
    return {
        'force_z': float(np.mean(forces)),
        'xy_error': float(np.mean(errors)),
        'samples': len(steps),
        'start_offset_steps': offset,
    }


# Wall-clock realtime, as a deployment runs it: a process per node on both cores under SCHED_FIFO, one start
# signal for both plants, the arms compared at the same instant (_settled_half), and the probe (this process,
# a reliable reader and the start signal's writer) at the nodes' priority: at normal priority, starved by
# them, 2 runs of 19 had a node stalled for 310-320 ms, none of 14 at theirs (the cause not traced further).
# It replaced five nodes on one executor in pytest's own process, which measured that executor's load more
# than the profile: alone, 5 of 8 idle runs within 1 mm and 3 at 2-24 mm; in the full suite (CI 2026-12-17,
# and a local suite run) |F| 24-28 N and 20 mm, the follower controller without a state for 60 ms every
# second. Bounds 1 N and 3 mm: a broken profile (wrong joint order, no wrench) is off by far more; one
# period of lag is 0.9 mm at 0.09 m/s.
def test_follower_on_the_ros2_control_profile_tracks_and_regulates_force(context, tmp_path, realtime_priority) -> None:
    """The whole loop on ros2_control's conventions (broadcaster joint_states and wrench, Float64MultiArray
    efforts, estimated leader q̈), a process per node, presses 15 N and follows the leader as the loop on
    our own topics does (the headless loop, which the lockstep graph reproduces bit for bit: test_graph_*)."""
    from hybrid_bringup.headless import HeadlessSimulation
    from hybrid_bringup.scenario import load_scenario

    scenario = 'robots/ur5_table_circle'
    sc = load_scenario(scenario)
    sim = HeadlessSimulation(sc.with_duration(REALTIME_STEPS * sc.control_period), leader_acceleration='estimated')
    sim.run()
    reference = sim.follower_plant.contact_wrench(sim.follower_plant.q, sim.follower_plant.qd)[2]  # settled at 4 s
    result = _settled_half(sim, *_record_process_graph(context, tmp_path, sim, scenario))
    assert reference == pytest.approx(-15.0, abs=0.2)
    assert result['samples'] > 0.8 * REALTIME_STEPS / 2, result  # nearly every step of the half, by stamp
    assert result['force_z'] == pytest.approx(reference, abs=1.0), result  # mean F on the table, 15 N down
    assert result['xy_error'] < 3e-3, result  # mean distance to the leader's tool, same step
