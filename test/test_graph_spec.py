"""The graph specification (hybrid_common.graph): the topology it describes, and that the nodes build exactly it."""

from __future__ import annotations

import time

import pytest
from hybrid_common.graph import GraphOptions, expected_readers, graph_topics
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from hybrid_common import graph


@pytest.mark.parametrize('followers', [['follower'], ['follower_1', 'follower_2', 'follower_3']])
def test_reader_counts_are_those_of_the_graph(followers):
    """The readers the coordinator waits for (formerly counted by hand in the runner)."""
    n = len(followers)
    expected = {'/leader/joint_states': n + 2, '/leader/joint_state_full': n + 1, '/leader/joint_command': 3}
    for ns in followers:
        expected.update(
            {f'/{ns}/joint_states': 3, f'/{ns}/joint_state_full': 1, f'/{ns}/wrench': 2, f'/{ns}/joint_command': 3}
        )
    assert expected_readers(graph_topics('leader', followers)) == expected
    assert len(graph_topics('leader', followers)['/clock'].readers) == n + 2  # every plant and the recorder


def test_options_select_topics_and_readers():
    lockstep = graph_topics('leader', ['follower'])
    estimated = graph_topics('leader', ['follower'], GraphOptions(leader_acceleration='estimated', recorder=False))
    realtime = graph_topics('leader', ['follower'], GraphOptions(clock_mode='realtime'))
    assert lockstep['/leader/joint_state_full'].readers == ('/follower/controller', 'recorder')
    assert estimated['/leader/joint_state_full'].readers == ()
    assert not any(name.endswith('_loop_timing') for name in lockstep)
    assert {n for n in realtime if n.endswith('_loop_timing')} == {
        '/leader/plant_loop_timing',
        '/leader/controller_loop_timing',
        '/follower/plant_loop_timing',
        '/follower/controller_loop_timing',
        '/follower/sensor_loop_timing',
    }
    diagnostics = graph_topics('leader', ['a', 'b'])['/diagnostics']
    assert diagnostics.publishers == ('/a/controller', '/b/controller') and diagnostics.readers == ('recorder',)
    with pytest.raises(ValueError, match='clock_mode'):
        GraphOptions(clock_mode='fast')


def test_reader_profiles():
    from hybrid_common.qos import HISTORY_DEPTH

    assert graph.JOINT_STATES.reader_profile(graph.CONTROLLER, 'realtime').depth == 1  # newest only
    assert graph.JOINT_STATES.reader_profile(graph.CONTROLLER, 'lockstep').depth == HISTORY_DEPTH
    assert graph.TARGET_WRENCH.reader_profile(graph.CONTROLLER, 'realtime').depth == 10  # operator input: not the loop
    assert graph.TARGET_WRENCH.reader_profile(graph.RECORDER).depth == HISTORY_DEPTH
    clock = graph.CLOCK.reader_profile(graph.PLANT)
    assert clock.durability == DurabilityPolicy.VOLATILE  # any clock source matches the plants
    assert graph.CLOCK.profile.durability == DurabilityPolicy.VOLATILE  # live: a late reader gets no history
    assert graph.DIAGNOSTICS.type_name == 'diagnostic_msgs/msg/DiagnosticArray'
    with pytest.raises(ValueError, match='no sensor'):
        graph.TopicSpec(
            'x',
            graph.JOINT_STATES.msg_type,
            'STATE_QOS',
            graph.PLANT,
            (graph.Reader(graph.SENSOR),),
            'a sensor on the leader arm',
            arms=graph.ARM_KINDS,
        )


def test_plant_engine_selects_the_sensor_input():
    """MuJoCo plant: the follower plant publishes its raw F/T reading; the wrist sensor reads it, not the state."""
    from arm_sim.plant import ENGINES
    from hybrid_bringup.recorder import graph_topics as recorded_topics

    assert graph.PLANT_ENGINES == ENGINES  # the graph's engines are the plant's
    builtin = graph_topics('leader', ['follower'])
    mujoco = graph_topics('leader', ['a', 'b'], GraphOptions(plant_engine='mujoco'))
    assert not any(name.endswith('ft_sensor_raw') for name in builtin)
    assert builtin['/follower/joint_states'].readers == ('/follower/controller', '/follower/sensor', 'recorder')
    for ns in ('a', 'b'):
        raw = mujoco[f'/{ns}/ft_sensor_raw']
        assert raw.publishers == (f'/{ns}/plant',) and raw.readers == (f'/{ns}/sensor', 'recorder')
        assert raw.spec.type_name == 'geometry_msgs/msg/WrenchStamped' and raw.spec.loop
        assert mujoco[f'/{ns}/joint_states'].readers == (f'/{ns}/controller', 'recorder')
        assert mujoco[f'/{ns}/wrench'].readers == (f'/{ns}/controller', 'recorder')  # unchanged
    assert '/leader/ft_sensor_raw' not in mujoco  # only followers have a wrist sensor
    counts = expected_readers(mujoco)
    assert counts['/a/ft_sensor_raw'] == 2 and counts['/a/joint_states'] == 2 and counts['/leader/joint_states'] == 4
    assert len(mujoco['/clock'].readers) == 4  # every plant and the recorder, as on the builtin plant
    assert graph.FT_SENSOR_RAW.reader_profile(graph.SENSOR, 'realtime').depth == 1  # newest only, as states
    assert '/follower/ft_sensor_raw' in recorded_topics(['follower'], plant_engine='mujoco')
    assert '/follower/ft_sensor_raw' not in recorded_topics(['follower'])
    assert graph.Condition(plant_engine='mujoco').holds(GraphOptions(plant_engine='mujoco'))
    assert not graph.Condition(plant_engine='mujoco').holds(GraphOptions())
    with pytest.raises(ValueError, match='plant_engine'):
        GraphOptions(plant_engine='ode')


def test_clock_refuses_an_unknown_plant_engine(context):
    from arm_sim.clock_node import LockstepClock
    from hybrid_common.parameters import ParameterError
    from rclpy.parameter import Parameter

    with pytest.raises(ParameterError, match="'plant_engine'"):
        LockstepClock(context=context, parameter_overrides=[Parameter('plant_engine', value='ode')])


def _endpoints(node, name, publishers):
    return node.get_publishers_info_by_topic(name) if publishers else node.get_subscriptions_info_by_topic(name)


@pytest.mark.parametrize('engine', ['builtin', 'mujoco'])
@pytest.mark.parametrize('clock_mode', ['lockstep', 'realtime'])
def test_the_nodes_build_the_specified_graph(context, tmp_path, clock_mode, engine):
    """Every topic has the specified number of writers and readers, with the specified type and QoS.

    ``mujoco``: the UR5 table scenario on the MuJoCo plant (its follower plant publishes ``ft_sensor_raw``)."""
    from arm_sim.clock_node import LockstepClock
    from arm_sim.plant_node import PlantNode
    from hybrid_bringup.recorder import BagRecorder, optional_topics
    from hybrid_bringup.recorder import graph_topics as recorded_topics
    from hybrid_follower.follower_node import FollowerNode
    from hybrid_leader.leader_node import LeaderNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from test_graph_mujoco import write_mujoco_scenario
    from wall_sensor.sensor_node import WallSensorNode

    scenario_file = 'circle_step' if engine == 'builtin' else str(write_mujoco_scenario(tmp_path, 1.0))
    scen, mode = Parameter('scenario_file', value=scenario_file), Parameter('clock_mode', value=clock_mode)
    nodes = [
        PlantNode(context=context, namespace='leader', parameter_overrides=[scen, mode]),
        PlantNode(context=context, namespace='follower', parameter_overrides=[scen, mode]),
        WallSensorNode(context=context, namespace='follower', parameter_overrides=[scen, mode]),
        LeaderNode(context=context, namespace='leader', parameter_overrides=[scen, mode]),
        FollowerNode(context=context, parameter_overrides=[scen, mode]),
        LockstepClock(
            context=context,
            parameter_overrides=[
                Parameter('recorder', value=True),
                Parameter('plant_engine', value=engine),
                Parameter('clock_mode', value=clock_mode),
            ],
        ),
        BagRecorder(
            tmp_path / 'bag',
            recorded_topics(['follower'], clock_mode=clock_mode, plant_engine=engine),
            optional_topics(['follower'], clock_mode=clock_mode, plant_engine=engine),
            context=context,
        ),
    ]
    probe = nodes[0]
    topics = graph_topics('leader', ['follower'], GraphOptions(clock_mode=clock_mode, plant_engine=engine))
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:

        def counts():
            return {name: (len(_endpoints(probe, name, True)), len(_endpoints(probe, name, False))) for name in topics}

        want = {
            name: (len([p for p in t.publishers if p != graph.OPERATOR]), len(t.readers)) for name, t in topics.items()
        }
        deadline = time.monotonic() + 20.0
        while counts() != want and time.monotonic() < deadline:  # the recorder subscribes /clock once ready
            executor.spin_once(timeout_sec=0.05)
        assert counts() == want
        for name, t in topics.items():
            for info in _endpoints(probe, name, True) + _endpoints(probe, name, False):
                assert info.topic_type == t.spec.type_name, name
            for info in _endpoints(probe, name, True):
                assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE, name
                assert info.qos_profile.durability == t.spec.profile.durability, name
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
