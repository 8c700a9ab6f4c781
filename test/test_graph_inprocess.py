"""The whole node graph in one process, on one executor, against the headless loop.

In the style of rclpy's own tests: a fresh rclpy ``Context`` per test, an explicit
``SingleThreadedExecutor`` holding every node (lockstep coordinator, both plants, the wrist sensor,
the leader and follower controllers and a small recorder), nodes configured through
``parameter_overrides``. ROS traffic stays on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
in a per-process domain, both set before rclpy is imported.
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
from arm_sim.clock_node import LockstepClock
from arm_sim.plant_node import PlantNode
from geometry_msgs.msg import WrenchStamped
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, resolve_scenario_path
from hybrid_common.graph import DIAGNOSTICS, STATUS_TOPICS
from hybrid_common.parameters import ParameterError
from hybrid_common.qos import COMMAND_QOS, STATE_QOS, TARGET_QOS
from hybrid_common.stamps import step_index, step_stamp
from hybrid_follower.follower_node import FollowerNode
from hybrid_follower.safety import MODE_HYBRID
from hybrid_follower.status import StatusReport
from hybrid_leader.leader_node import LeaderNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from wall_sensor.sensor_node import WallSensorNode

REALTIME_SCENARIO = (
    Path(__file__).resolve().parents[1] / 'config' / 'scenarios' / 'extra' / 'stall_contact.yaml'
)  # delay-tolerant K_fp (its header)
SCENARIO = 'circle_step'
STEPS = 300  # 3 s at 100 Hz
TOLERANCE = 1e-9  # graph vs headless, per step; the design makes them bit-identical (checked and reported below)
SPIN_DEADLINE_S = 120.0

COL = {name: i for i, name in enumerate(TIMESERIES_COLUMNS)}
Q = slice(COL['q1'], COL['q6'] + 1)
QD = slice(COL['qd1'], COL['qd6'] + 1)
TAU = slice(COL['tau1'], COL['tau6'] + 1)
QL = slice(COL['ql1'], COL['ql6'] + 1)
QDL = slice(COL['qdl1'], COL['qdl6'] + 1)
FD = slice(COL['fdx'], COL['mdz'] + 1)


class Recorder(Node):
    """Collects every state and command of both arms and the follower's typed status, keyed by step
    (duplicates kept, to count them), and the follower's diagnostics reports."""

    def __init__(self, period: float, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        self.period = period
        self.states: dict[str, dict[int, list[JointState]]] = {'leader': {}, 'follower': {}}
        self.commands: dict[str, dict[int, list[JointState]]] = {'leader': {}, 'follower': {}}
        self.status: dict[str, dict[int, list]] = {spec.name: {} for spec in STATUS_TOPICS}
        self.reports: list[StatusReport] = []
        self._subs = []
        for arm in ('leader', 'follower'):
            self._subs.append(
                self.create_subscription(
                    JointState, f'/{arm}/joint_states', lambda m, a=arm: self._keep(self.states[a], m), STATE_QOS
                )
            )
            self._subs.append(
                self.create_subscription(
                    JointState, f'/{arm}/joint_command', lambda m, a=arm: self._keep(self.commands[a], m), COMMAND_QOS
                )
            )
        for spec in STATUS_TOPICS:
            self._subs.append(
                self.create_subscription(
                    spec.msg_type,
                    spec.in_namespace('follower'),
                    lambda m, n=spec.name: self._keep(self.status[n], m),
                    spec.profile,
                )
            )
        self._subs.append(
            self.create_subscription(DIAGNOSTICS.msg_type, DIAGNOSTICS.name, self._on_diagnostics, DIAGNOSTICS.profile)
        )

    def _keep(self, store: dict[int, list], msg) -> None:
        store.setdefault(step_index(msg.header.stamp, self.period), []).append(msg)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            assert status.hardware_id == 'follower' and status.name == '/follower/follower_controller'
            self.reports.append(StatusReport.from_values({kv.key: kv.value for kv in status.values}))

    def complete(self, steps: int) -> bool:
        return (
            bool(self.reports)
            and self.reports[-1].step >= steps - 1
            and all(
                all(k in d for k in range(steps))
                for d in (*self.states.values(), *self.commands.values(), *self.status.values())
            )
        )


def build_graph(ctx, steps: int, scenario_file: str, period: float):
    common = {'context': ctx}
    scenario_param = Parameter('scenario_file', value=scenario_file)
    clock = LockstepClock(
        **common,
        parameter_overrides=[
            Parameter('period', value=period),
            Parameter('steps', value=steps),
            Parameter('plants', value=['leader', 'follower']),
            Parameter('step_timeout_s', value=20.0),
        ],
    )
    leader_plant = PlantNode(
        **common,
        namespace='leader',
        parameter_overrides=[
            scenario_param,
            Parameter('arm', value='leader'),
            Parameter('clock_mode', value='lockstep'),
        ],
    )
    follower_plant = PlantNode(
        **common,
        namespace='follower',
        parameter_overrides=[
            scenario_param,
            Parameter('arm', value='follower'),
            Parameter('clock_mode', value='lockstep'),
        ],
    )
    sensor = WallSensorNode(**common, namespace='follower', parameter_overrides=[scenario_param])
    leader = LeaderNode(**common, namespace='leader', parameter_overrides=[scenario_param])
    follower = FollowerNode(
        **common, parameter_overrides=[scenario_param, Parameter('leader_acceleration', value='measured')]
    )
    recorder = Recorder(period, **common)
    return clock, [leader_plant, follower_plant, sensor, leader, follower], recorder


def stack(messages: dict[int, list[JointState]], field: str, steps: int) -> np.ndarray:
    return np.array([np.asarray(getattr(messages[k][0], field)) for k in range(steps)])


def test_lockstep_graph_matches_headless(context):
    scenario = load_scenario(SCENARIO)
    expected = HeadlessSimulation(scenario).run(STEPS)
    period = scenario.control_period
    clock, nodes, recorder = build_graph(context, STEPS, str(resolve_scenario_path(SCENARIO)), period)
    follower = nodes[-1]
    executor = SingleThreadedExecutor(context=context)
    for node in (clock, *nodes, recorder):
        executor.add_node(node)
    try:
        start = time.monotonic()
        deadline = start + SPIN_DEADLINE_S
        while not clock.done and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        wall = time.monotonic() - start
        # The recorder may still have the last command of step STEPS-1 queued, and the follower's newest
        # diagnostics report comes at the latest with its next once-a-second report.
        drain = time.monotonic() + 5.0
        while not recorder.complete(STEPS) and time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.05)

        assert clock.done, f'lockstep did not finish within {SPIN_DEADLINE_S} s (at step {clock.k})'
        assert clock.failed is None, clock.failed
        assert recorder.complete(STEPS)
        print(
            f'\n{STEPS} lockstep steps ({STEPS * period:.2f} s simulated): {clock.wall_time_s:.2f} s from t_0 to '
            f'done, {wall:.2f} s including start-up'
        )

        # Every state published once per step, every command answered its own step exactly once.
        for arm in ('leader', 'follower'):
            for k in range(STEPS):
                states, commands = recorder.states[arm][k], recorder.commands[arm][k]
                assert len(states) == 1, f'{arm} state for step {k} published {len(states)}x'
                assert len(commands) == 1, f'{arm} command for step {k} sent {len(commands)}x'
                assert commands[0].header.stamp == states[0].header.stamp
            assert list(recorder.commands[arm][0][0].name) == [f'{arm}_joint_{i}' for i in range(1, 7)]

        # The graph reproduces the headless loop.
        diffs = {
            'follower q': stack(recorder.states['follower'], 'position', STEPS) - expected[:, Q],
            'follower qd': stack(recorder.states['follower'], 'velocity', STEPS) - expected[:, QD],
            'follower tau': stack(recorder.commands['follower'], 'effort', STEPS) - expected[:, TAU],
            'leader q': stack(recorder.states['leader'], 'position', STEPS) - expected[:, QL],
            'leader qd': stack(recorder.states['leader'], 'velocity', STEPS) - expected[:, QDL],
        }
        worst = {name: float(np.max(np.abs(d))) for name, d in diffs.items()}
        print(
            'max |graph - headless|:',
            {n: f'{v:.3g}' for n, v in worst.items()},
            '(bit-identical)' if not any(worst.values()) else '',
        )
        for name, value in worst.items():
            assert value <= TOLERANCE, f'{name} differs from headless by {value:.3g} (tolerance {TOLERANCE:g})'

        # Nothing dropped anywhere; one message per step on each typed status topic, stamped t_k in the
        # world frame (F_d: the scenario's, as headless uses it); the newest report has the counters.
        drops = {n.get_fully_qualified_name(): n.dropped for n in nodes}
        assert not any(drops.values()), drops
        assert follower.last_k >= STEPS - 1 and follower.faults == 0
        for name, by_step in recorder.status.items():
            assert all(len(by_step[k]) == 1 and by_step[k][0].header.frame_id == 'world' for k in range(STEPS)), name
        assert recorder.status['force_desired'][STEPS - 1][0].header.stamp == step_stamp(STEPS - 1, period)
        desired = np.array(
            [
                [getattr(getattr(m.wrench, part), axis) for part in ('force', 'torque') for axis in 'xyz']
                for m in (recorder.status['force_desired'][k][0] for k in range(STEPS))
            ]
        )
        np.testing.assert_array_equal(desired, expected[:, FD])
        last = recorder.reports[-1]
        assert last.step >= STEPS - 1 and last.mode == MODE_HYBRID and last.flags == 0
        assert last.dropped == 0
        assert last.saturated_steps == follower.saturated
    finally:
        executor.shutdown()
        for node in (clock, *nodes, recorder):
            node.destroy_node()


def test_follower_runtime_parameters_validated(context):
    node = FollowerNode(context=context, parameter_overrides=[Parameter('scenario_file', value=SCENARIO)])
    try:
        gains_before = node.controller.config.gains.K_pp.copy()

        bad = node.set_parameters([Parameter('selection_force', value=[0, 2, 0, 0, 0, 0])])[0]
        assert not bad.successful and 'selection_force' in bad.reason
        bad = node.set_parameters([Parameter('K_pp', value=[-400.0, 400.0, 400.0, 100.0, 100.0, 100.0])])[0]
        assert not bad.successful and 'K_pp' in bad.reason
        bad = node.set_parameters([Parameter('K_fd', value=[40.0, 40.0])])[0]
        assert not bad.successful and 'K_fd' in bad.reason
        assert not node.set_parameters([Parameter('scenario_file', value='const_step')])[0].successful  # read-only

        # Atomic: one valid and one invalid value -> neither is applied.
        both = node.set_parameters_atomically([Parameter('K_pd', value=[1.0] * 6), Parameter('K_fp', value=[0.0] * 6)])
        assert not both.successful and 'K_fp' in both.reason
        assert list(node.get_parameter('K_pd').value) == [40.0, 40.0, 40.0, 20.0, 20.0, 20.0]
        np.testing.assert_array_equal(node.controller.config.gains.K_pp, gains_before)

        bad = node.set_parameters([Parameter('K_pd', value='fast')])[0]
        assert not bad.successful and 'K_pd' in bad.reason

        good = node.set_parameters(
            [
                Parameter('selection_force', value=[0, 1, 1, 0, 0, 0]),
                Parameter('K_pp', value=[500.0] * 6),
                Parameter('K_fd', value=[30, 30, 30, 5, 5, 5]),
            ]
        )  # integers accepted for gains
        assert all(r.successful for r in good), [r.reason for r in good]
        np.testing.assert_array_equal(node.controller.config.selection_force, [0, 1, 1, 0, 0, 0])
        np.testing.assert_array_equal(node.controller.config.gains.K_pp, [500.0] * 6)
        np.testing.assert_array_equal(node.controller.config.gains.K_fd, [30.0, 30.0, 30.0, 5.0, 5.0, 5.0])
    finally:
        node.destroy_node()


def test_follower_target_wrench_override(context):
    node = FollowerNode(context=context, parameter_overrides=[Parameter('scenario_file', value=SCENARIO)])
    operator = rclpy.create_node('operator', context=context)
    publisher = operator.create_publisher(WrenchStamped, '/follower/target_wrench', TARGET_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(operator)

    def send(force, frame='world', until=lambda: True):
        msg = WrenchStamped()
        msg.header.frame_id = frame
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # volatile topic: resend until the node has reacted
            publisher.publish(msg)
            executor.spin_once(timeout_sec=0.05)
            if until():
                return
        raise AssertionError(f'follower did not react to target_wrench {force} in {frame!r}')

    try:
        send((0.0, 15.0, 0.0), until=lambda: node.force_override is not None)
        np.testing.assert_array_equal(node.force_override, [0.0, 15.0, 0.0])
        send((0.0, 99.0, 0.0), frame='follower_ft_sensor', until=lambda: node.dropped > 0)  # not the world frame
        np.testing.assert_array_equal(node.force_override, [0.0, 15.0, 0.0])
        send((float('nan'),) * 3, until=lambda: node.force_override is None)  # all NaN clears the override
    finally:
        executor.shutdown()
        operator.destroy_node()
        node.destroy_node()


def test_nodes_refuse_to_start_with_bad_parameters(context):
    with pytest.raises(ParameterError, match="'K_pp'"):
        FollowerNode(
            context=context,
            parameter_overrides=[Parameter('scenario_file', value=SCENARIO), Parameter('K_pp', value=[-1.0] * 6)],
        )
    with pytest.raises(ParameterError, match="'leader_acceleration'"):
        FollowerNode(
            context=context,
            parameter_overrides=[
                Parameter('scenario_file', value=SCENARIO),
                Parameter('leader_acceleration', value='guessed'),
            ],
        )
    with pytest.raises(ParameterError, match="'arm'"):
        PlantNode(
            context=context,
            parameter_overrides=[Parameter('scenario_file', value=SCENARIO), Parameter('arm', value='middle')],
        )
    with pytest.raises(ParameterError, match="'scenario_file'"):
        WallSensorNode(context=context)
    with pytest.raises(ParameterError, match="'steps'"):
        LockstepClock(context=context, parameter_overrides=[Parameter('steps', value=0)])


# Wall-clock timing on a shared 2-core VM: six nodes on one single-threaded executor, so commands come
# periods late. With circle_step_near (the thesis's K_fp = 10) the force loop is unstable at two periods of
# delay and 2 of 6 runs diverged on an idle machine; stall_contact (K_fp = 2 on the force axis) passed 8 of
# 8 idle and 3 of 4 with both cores kept busy by scripts/cpu_load.py. Rerun once before failing
# (pytest-rerunfailures, in the lock).
@pytest.mark.flaky(reruns=1)
def test_realtime_graph_runs(context, realtime_priority):
    """Smoke test of clock_mode realtime: both plants tick on the wall clock, the controllers keep up.

    Uses the extra scenario circle_step_near (no pi-rad initial reorientation): with the thesis's X(0),
    whether the first 0.3 s survive depends on scheduling (README, "Choices the thesis leaves open").
    """
    scenario_param = Parameter('scenario_file', value=str(REALTIME_SCENARIO))
    realtime = Parameter('clock_mode', value='realtime')
    nodes = [
        PlantNode(context=context, namespace='leader', parameter_overrides=[scenario_param, realtime]),
        PlantNode(context=context, namespace='follower', parameter_overrides=[scenario_param, realtime]),
        WallSensorNode(context=context, namespace='follower', parameter_overrides=[scenario_param, realtime]),
        LeaderNode(context=context, namespace='leader', parameter_overrides=[scenario_param, realtime]),
        FollowerNode(context=context, parameter_overrides=[scenario_param, realtime]),
        # the common start signal: t_0 once every plant and controller is matched
        LockstepClock(
            context=context,
            parameter_overrides=[
                Parameter('period', value=0.01),
                Parameter('steps', value=1),
                Parameter('plants', value=['leader', 'follower']),
                Parameter('clock_mode', value='realtime'),
            ],
        ),
    ]
    leader_plant, follower_plant, _, leader, follower, clock = nodes
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        while not clock.done and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert clock.done and not clock.failed
        # Progress, not a wall-clock window: wait until both plants have ticked 100 periods (1 s on an idle
        # machine), then until both controllers have answered those steps. A plant's k follows the wall-clock
        # grid (skipped ticks are integrated), so it can never be far ahead of the time since t_0.
        start = time.monotonic()
        deadline = start + 30.0
        while min(leader_plant.k, follower_plant.k) < 100 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        elapsed = time.monotonic() - start
        assert min(leader_plant.k, follower_plant.k) >= 100, (leader_plant.k, follower_plant.k)
        assert max(leader_plant.k, follower_plant.k) <= elapsed / 0.01 + 10, (leader_plant.k, follower_plant.k, elapsed)
        reached = min(leader_plant.k, follower_plant.k)
        while min(leader.last_k, follower.last_k) < reached - 5 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert leader.last_k >= reached - 5 and follower.last_k >= reached - 5, (leader.last_k, follower.last_k)
        assert follower.faults == 0
        assert np.all(np.isfinite(follower_plant.plant.q))
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
