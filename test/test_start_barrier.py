"""The start barrier (hybrid_common.start_barrier): what each node of a graph run must have matched, and that a
node passes only once its own publishers and subscriptions have (in-process, one Context: matching is quick)."""

from __future__ import annotations

import time

import pytest
from hybrid_common.graph import GraphOptions
from hybrid_common.start_barrier import (
    GRAPH_ENV,
    START_BARRIER_TOPIC,
    GraphDescription,
    StartBarrier,
    join_start_barrier,
)

GRAPH = GraphDescription('leader', ('follower',), GraphOptions(recorder=False))


def test_every_node_knows_its_peers_from_the_graph():
    with_recorder = GraphDescription('leader', ('follower',))
    assert with_recorder.barrier_nodes() == [
        'follower/controller',
        'follower/plant',
        'follower/sensor',
        'leader/controller',
        'leader/plant',
        'recorder',
    ]
    writes, reads = with_recorder.expectations('/leader/plant')
    # joint_states: its controller, the follower controller, the recorder; joint_state_full: the last two
    assert writes == {'/leader/joint_states': 3, '/leader/joint_state_full': 2}
    assert reads == {'/clock': 1, '/leader/joint_command': 1}
    writes, reads = with_recorder.expectations('/follower/controller')
    assert writes['/follower/joint_command'] == 3  # plant, coordinator, recorder
    assert reads['/follower/target_wrench'] == 0  # operator input: nobody has to be there
    assert GraphDescription.from_json(with_recorder.to_json()) == with_recorder
    assert GRAPH.barrier_nodes() == [n for n in with_recorder.barrier_nodes() if n != 'recorder']


def test_a_node_passes_only_once_its_own_endpoints_are_matched(context, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    plant = context_node(context, 'plant', 'leader')
    plant.create_publisher(JointState, 'joint_states', 10)
    plant.create_publisher(JointTrajectory, 'joint_state_full', 10)
    plant.create_subscription(JointState, 'joint_command', lambda _m: None, 10)
    plant.create_subscription(Clock, '/clock', lambda _m: None, 10)
    barrier = StartBarrier(plant, GRAPH)
    peers = context_node(context, 'peers')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(plant)
    executor.add_node(peers)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)

    try:
        spin(0.3)
        assert not barrier.passed
        assert 'publisher /leader/joint_states: 0 of 2 readers matched' in barrier.missing()
        peers.create_subscription(JointState, '/leader/joint_states', lambda _m: None, 10)  # one of two readers
        peers.create_subscription(JointTrajectory, '/leader/joint_state_full', lambda _m: None, 10)
        peers.create_publisher(JointState, '/leader/joint_command', 10)
        peers.create_publisher(Clock, '/clock', 10)
        one_missing = ['publisher /leader/joint_states: 1 of 2 readers matched']
        deadline = time.monotonic() + 10.0  # until discovery has matched the new peers (slower on a loaded machine)
        while barrier.missing() != one_missing and time.monotonic() < deadline:
            spin(0.05)
        assert barrier.missing() == one_missing and not barrier.passed
        assert peers.count_subscribers(START_BARRIER_TOPIC) == 0
        peers.create_subscription(JointState, '/leader/joint_states', lambda _m: None, 10)
        deadline = time.monotonic() + 5.0
        while not barrier.passed and time.monotonic() < deadline:
            spin(0.05)
        assert barrier.passed and barrier.missing() == []
        deadline = time.monotonic() + 10.0
        while peers.count_subscribers(START_BARRIER_TOPIC) < 1 and time.monotonic() < deadline:
            spin(0.05)
        assert peers.count_subscribers(START_BARRIER_TOPIC) == 1  # what the coordinator counts

        # a node that is not one of the graph's (a viewer) or a run without the variable: no barrier at all
        monkeypatch.setenv(GRAPH_ENV, GRAPH.to_json())
        assert join_start_barrier(peers) is None
        monkeypatch.delenv(GRAPH_ENV)
        assert join_start_barrier(plant) is None
    finally:
        executor.shutdown()
        plant.destroy_node()
        peers.destroy_node()


def context_node(context, name: str, namespace: str = ''):
    import rclpy

    return rclpy.create_node(name, namespace=namespace, context=context)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_the_coordinator_waits_for_every_node_at_the_barrier(context, mode):
    from arm_sim.clock_node import LockstepClock
    from rclpy.parameter import Parameter

    clock = LockstepClock(
        context=context,
        parameter_overrides=[Parameter('start_barrier', value=True), Parameter('clock_mode', value=mode)],
    )
    try:
        waiting = [m for m in clock.missing() if 'start barrier' in m]
        assert waiting and 'leader/plant' in waiting[0] and 'follower/sensor' in waiting[0], clock.missing()
    finally:
        clock.destroy_node()
