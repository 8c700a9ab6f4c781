"""Issue 14's perturbations in the node graph: the sensor's transport delay, the tool on the sensor, the
robust law's wrench age.

* pure: the follower's input synchroniser pairs the reading stamped t_{k-n} with step k (both modes),
  gives steps 0..n-1 a zero wrench without counting it as a drop, and reports the age n T;
* the in-process lockstep graph (every node on one executor, as ``test_graph_inprocess``) of const_step
  with ``sensor.delay_steps: 2`` and a 1 kg tool on the sensor equals the headless loop bit for bit, with
  ``hybrid_robust`` (told the tool, and the age from the stamps) and with ``hybrid_thesis`` (delay only).
"""

from __future__ import annotations

import copy
import math
import os
import time
from pathlib import Path
from typing import Any

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(120 + os.getpid() % 20))

import numpy as np
import pytest
import yaml
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, scenario_from_dict
from hybrid_follower.input_sync import InputSynchroniser
from hybrid_follower.safety import SafetyParams

STEPS = 350  # 3.5 s: the first contact (≈ 0.4 s) and ~3 s in contact
DELAY = 2
TOOL = {'mass': 1.0, 'center_of_mass': [0.0, 0.0, 0.1]}
SPIN_DEADLINE_S = 180.0
COL = {name: i for i, name in enumerate(TIMESERIES_COLUMNS)}
Q = slice(COL['q1'], COL['q6'] + 1)
QD = slice(COL['qd1'], COL['qd6'] + 1)
TAU = slice(COL['tau1'], COL['tau6'] + 1)
PERIOD = 0.01


# ---------------------------------------------------------------------------------------------
# the synchroniser (no ROS)
# ---------------------------------------------------------------------------------------------
def synchroniser(realtime: bool, delay: int) -> tuple[InputSynchroniser, list[str]]:
    drops: list[str] = []
    sync = InputSynchroniser(
        PERIOD, realtime, True, SafetyParams(), lambda reason, detail: drops.append(reason), wrench_delay_steps=delay
    )
    return sync, drops


def feed_step(sync: InputSynchroniser, k: int, delay: int, now_ns: int) -> None:
    """What the graph delivers on step k: the leader's state and acceleration, the follower state, and the
    sensor's reading stamped t_{k-n} (none for k < n)."""
    sync.add_leader_state(k, np.full(6, k), np.zeros(6), now_ns)
    sync.add_leader_acceleration(k, np.zeros(6), now_ns)
    sync.add_follower_state(k, np.full(6, k), np.zeros(6), now_ns)
    if k >= delay:
        sync.add_wrench(k - delay, np.full(6, float(k - delay)), now_ns)


@pytest.mark.parametrize('realtime', [False, True])
@pytest.mark.parametrize('delay', [0, 1, 3, 7])
def test_delayed_reading_is_paired_with_the_step_it_arrives_for(realtime: bool, delay: int) -> None:
    """Step k gets the reading stamped t_{k-n} (zeros for k < n), its age is n T, nothing is dropped and a
    delay beyond ``wrench_stale_periods`` (3) is not stale."""
    sync, drops = synchroniser(realtime, delay)
    now = 1_000_000_000
    for k in range(12):
        now += int(PERIOD * 1e9)
        feed_step(sync, k, delay, now)
        step = sync.next_step(now)
        assert step is not None and step.k == k and step.wrench is not None
        np.testing.assert_array_equal(step.wrench, np.zeros(6) if k < delay else np.full(6, float(k - delay)))
        assert step.wrench_age_s == delay * PERIOD  # exactly n T, as the headless sensor's reading_age_s
        assert sync.next_step(now) is None
        status_age = sync.age('wrench', k)
        if k < delay:
            assert math.isnan(status_age)  # no reading has come through the delay yet
        else:
            assert status_age == pytest.approx(delay * PERIOD)
    assert drops == []


def test_lockstep_waits_for_the_delayed_reading() -> None:
    """With n = 2, step 2 is not computed from its own-stamp reading: it waits for the one stamped t_0."""
    sync, drops = synchroniser(False, DELAY)
    for k in range(DELAY):
        feed_step(sync, k, DELAY, 0)
        assert sync.next_step(0) is not None
    sync.add_leader_state(DELAY, np.zeros(6), np.zeros(6), 0)
    sync.add_leader_acceleration(DELAY, np.zeros(6), 0)
    sync.add_follower_state(DELAY, np.zeros(6), np.zeros(6), 0)
    assert sync.next_step(0) is None
    sync.add_wrench(0, np.ones(6), 0)
    step = sync.next_step(0)
    assert step is not None and step.k == DELAY and step.wrench is not None and step.wrench[0] == 1.0
    assert drops == []


def test_delay_must_fit_the_buffer() -> None:
    with pytest.raises(ValueError, match='wrench_delay_steps'):
        InputSynchroniser(PERIOD, False, True, SafetyParams(), lambda r, d: None, max_pending=10, wrench_delay_steps=10)


# ---------------------------------------------------------------------------------------------
# the graph against headless
# ---------------------------------------------------------------------------------------------
def scenario_source(controller: str, tool: bool) -> dict[str, Any]:
    """const_step with the delay (and the tool on the sensor, which the robust law is told of)."""
    src = copy.deepcopy(load_scenario('const_step').source)
    src['sensor'] = {**src.get('sensor', {}), 'delay_steps': DELAY}
    src['follower']['controller'] = controller
    if tool:
        src['sensor']['tool'] = TOOL
        src['follower']['controller_params'] = {'tool': TOOL}
    src.pop('extends', None)
    return src


def run_graph(
    ctx: Any, scenario_file: str, steps: int, period: float, max_contact_force: float
) -> tuple[np.ndarray, np.ndarray, Any, list]:
    """The lockstep graph in one executor: (follower q, follower τ) per step, the follower node, all nodes."""
    from arm_sim.clock_node import LockstepClock
    from arm_sim.plant_node import PlantNode
    from hybrid_common.qos import COMMAND_QOS, STATE_QOS
    from hybrid_common.stamps import step_index
    from hybrid_follower.follower_node import FollowerNode
    from hybrid_leader.leader_node import LeaderNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from wall_sensor.sensor_node import WallSensorNode

    common = {'context': ctx}
    scenario = Parameter('scenario_file', value=scenario_file)
    lockstep = Parameter('clock_mode', value='lockstep')
    clock = LockstepClock(
        **common,
        parameter_overrides=[
            Parameter('period', value=period),
            Parameter('steps', value=steps),
            Parameter('plants', value=['leader', 'follower']),
            Parameter('step_timeout_s', value=30.0),
        ],
    )
    nodes = [
        *(
            PlantNode(**common, namespace=arm, parameter_overrides=[scenario, Parameter('arm', value=arm), lockstep])
            for arm in ('leader', 'follower')
        ),
        WallSensorNode(**common, namespace='follower', parameter_overrides=[scenario]),
        LeaderNode(**common, namespace='leader', parameter_overrides=[scenario]),
        FollowerNode(**common, parameter_overrides=[scenario, Parameter('max_contact_force', value=max_contact_force)]),
    ]
    recorder = Node('delay_recorder', **common)
    states: dict[int, list[JointState]] = {}
    commands: dict[int, list[JointState]] = {}

    def keep(store: dict[int, list[JointState]], msg: JointState) -> None:
        store.setdefault(step_index(msg.header.stamp, period), []).append(msg)

    subs = [
        recorder.create_subscription(JointState, '/follower/joint_states', lambda m: keep(states, m), STATE_QOS),
        recorder.create_subscription(JointState, '/follower/joint_command', lambda m: keep(commands, m), COMMAND_QOS),
    ]
    executor = SingleThreadedExecutor(context=ctx)
    for node in (clock, *nodes, recorder):
        executor.add_node(node)
    try:
        deadline = time.monotonic() + SPIN_DEADLINE_S
        while not clock.done and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        drain = time.monotonic() + 5.0
        while not all(k in commands and k in states for k in range(steps)) and time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.05)
        assert clock.done, f'lockstep did not finish within {SPIN_DEADLINE_S} s (at step {clock.k})'
        assert clock.failed is None, clock.failed
        for k in range(steps):
            assert len(states[k]) == 1 and len(commands[k]) == 1, f'step {k}: {len(states[k])}, {len(commands[k])}'
        q = np.array([states[k][0].position for k in range(steps)])
        tau = np.array([commands[k][0].effort for k in range(steps)])
        drops = {n.get_fully_qualified_name(): n.dropped for n in nodes}
        assert not any(drops.values()), drops
        return q, tau, nodes[-1], nodes
    finally:
        del subs
        executor.shutdown()
        for node in (clock, *nodes, recorder):
            node.destroy_node()


@pytest.mark.parametrize(
    ('controller', 'tool'), [('hybrid_robust', True), ('hybrid_thesis', False)], ids=['robust+tool', 'thesis']
)
def test_delayed_graph_equals_headless(context: Any, tmp_path: Path, controller: str, tool: bool) -> None:
    """The lockstep graph with ``sensor.delay_steps: 2`` (and a 1 kg tool 0.1 m off the sensor) reproduces the
    headless loop bit for bit: the follower plant carries the tool, the follower pairs the delayed readings,
    the robust law is told the age 2 T from the stamps."""
    src = scenario_source(controller, tool)
    path = tmp_path / f'const_step_delay_{controller}.yaml'
    path.write_text(yaml.safe_dump(src))
    sim = HeadlessSimulation(scenario_from_dict(src, 'const_step'))
    expected = sim.run(STEPS)
    assert np.abs(expected[:, COL['fy']]).max() > 5.0  # contact: the comparison covers the force loop (the thesis
    # law bounces with this delay on the repulsive wall, the point; the robust law holds F_d = 10 N)
    if tool:
        assert sim.plant_model is not sim.model  # the headless follower plant carries the tool
    peak = float(np.linalg.norm(expected[:, COL['fx'] : COL['fz'] + 1], axis=1).max())
    # The headless loop has no safety layer: the graph's force limit (default 100 N) must not fire. The robust
    # law's first contact with the tool and the delay peaks at ~912 N (reported to its owner), so the guard
    # is set above the headless peak here; the equality is about the pairing, not the guard.
    q, tau, follower, nodes = run_graph(context, str(path), STEPS, src['control_period_s'], max(100.0, 2.0 * peak))
    if tool:  # the graph's follower plant carries it too: 1 kg more than the controller's arm
        plant_mass, arm_mass = (sum(i.mass for i in m.model.inertias) for m in (nodes[1].model, follower.model))
        assert plant_mass - arm_mass == pytest.approx(TOOL['mass'])
    worst_q = float(np.max(np.abs(q - expected[:, Q])))
    worst_tau = float(np.max(np.abs(tau - expected[:, TAU])))
    print(f'\n{controller}: max |graph - headless| q {worst_q:.3g}, tau {worst_tau:.3g}')
    np.testing.assert_array_equal(q, expected[:, Q])
    np.testing.assert_array_equal(tau, expected[:, TAU])
    assert follower.sensor_delay_steps == DELAY
    if controller == 'hybrid_robust':
        assert follower.controller.delay.steps == DELAY == sim.controller.delay.steps
