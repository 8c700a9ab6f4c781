"""The follower controller's services, the expiry of the target override and rejected messages on
``/diagnostics``: real ``std_srvs/Trigger`` clients and a default-QoS ``/diagnostics`` subscriber (what
``ros2 service call`` and ``ros2 topic echo`` use), in one process with a fresh Context per test.
The pure parts (override expiry, tare) are tested without ROS first.
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import time
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from hybrid_common.qos import TARGET_QOS
from hybrid_follower.follower_node import FollowerNode
from hybrid_follower.follower_setup import load_follower_setup
from hybrid_follower.operator_inputs import SensorTare, TargetOverride
from hybrid_follower.status import StatusReport
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from test_faults_inprocess import SCENARIO, Driver
from test_faults_inprocess import reference as reference  # the fixture, shared

SCEN = Parameter('scenario_file', value=SCENARIO)


# --- pure ---------------------------------------------------------------------------------------


def test_target_override_expires_unless_refreshed():
    target = TargetOverride(1.0)
    assert not target.expire(0.0) and target.force is None
    target.set(np.array([0.0, 15.0, 0.0]), now_s=10.0)
    assert not target.expire(10.9) and target.age_s(10.9) == pytest.approx(0.9)
    target.set(np.array([0.0, 16.0, 0.0]), now_s=10.9)  # refreshed
    assert not target.expire(11.8) and target.force[1] == 16.0
    assert target.expire(11.95) and target.force is None  # 1.05 s without a message
    assert not target.expire(12.0)  # once
    never = TargetOverride(0.0)
    never.set(np.ones(3), now_s=0.0)
    assert not never.expire(1e9) and never.force is not None
    assert never.clear() and not never.clear()
    with pytest.raises(ValueError, match='timeout_s'):
        TargetOverride(-1.0)


def test_tare_subtracts_the_reading_taken_at_tare_time():
    tare = SensorTare()
    assert tare.tare() is None  # no reading yet
    bias = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    assert tare.apply(bias) is bias  # untared: the reading itself
    np.testing.assert_array_equal(tare.tare(), bias)
    np.testing.assert_array_equal(tare.apply(bias + [0.0, 5.0, 0.0, 0.0, 0.0, 0.0]), [0.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    tare.clear()
    assert tare.offset is None


# --- through ROS ----------------------------------------------------------------------------------


class Operator:
    """Trigger clients for the follower's services, a target_wrench publisher and a default-QoS
    ``/diagnostics`` subscriber, spun on ``executor``."""

    def __init__(self, ctx, executor, node_path: str = '/follower_controller') -> None:
        self.node = rclpy.create_node('operator', context=ctx)
        self.executor = executor
        executor.add_node(self.node)
        self.clients = {
            name: self.node.create_client(Trigger, f'{node_path}/{name}')
            for name in ('clear_target', 'tare_sensor', 'reset_integrators')
        }
        self.target = self.node.create_publisher(WrenchStamped, '/follower/target_wrench', TARGET_QOS)
        self.reports: list[StatusReport] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)  # default QoS

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.reports.append(StatusReport.from_values({kv.key: kv.value for kv in status.values}))

    def spin(self, until, timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if until():
                return True
        return until()

    def call(self, name: str) -> Trigger.Response:
        client = self.clients[name]
        assert self.spin(client.service_is_ready, 10.0), f'{name}: service not available'
        future = client.call_async(Trigger.Request())
        assert self.spin(future.done, 10.0), f'{name}: no answer'
        return future.result()

    def send_target(self, force, frame: str = 'world', until=lambda: True) -> None:
        msg = WrenchStamped()
        msg.header.frame_id = frame
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
        assert self.spin(lambda: self.target.get_subscription_count() > 0, 10.0)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # volatile topic: resend until the node has reacted
            self.target.publish(msg)
            if self.spin(until, 0.05):
                return
        raise AssertionError(f'no reaction to target_wrench {force} in {frame!r}')


def test_services_answer_false_while_unconfigured(context):
    node = FollowerNode(context=context, parameter_overrides=[SCEN, Parameter('autostart', value=False)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    op = Operator(context, executor)
    try:
        for name in op.clients:
            response = op.call(name)
            assert not response.success and 'not configured' in response.message
    finally:
        executor.shutdown()
        op.node.destroy_node()
        node.destroy_node()


def test_clear_target_service(context):
    node = FollowerNode(context=context, parameter_overrides=[SCEN])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    op = Operator(context, executor)
    try:
        response = op.call('clear_target')
        assert not response.success and 'no target_wrench override' in response.message
        op.send_target((0.0, 15.0, 0.0), until=lambda: node.force_override is not None)
        response = op.call('clear_target')
        assert response.success and node.force_override is None
    finally:
        executor.shutdown()
        op.node.destroy_node()
        node.destroy_node()


def test_a_wrong_frame_target_is_reported_on_diagnostics_with_its_reason(context):
    """No step computed yet (an idle controller): the rejection still reaches a default-QoS subscriber."""
    node = FollowerNode(context=context, parameter_overrides=[SCEN])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    op = Operator(context, executor)
    try:
        op.send_target((0.0, 99.0, 0.0), frame='follower_ft_sensor', until=lambda: node.dropped > 0)
        assert node.force_override is None
        assert op.spin(lambda: any(r.last_drop_reason == 'frame' for r in op.reports), 5.0)
        report = next(r for r in op.reports if r.last_drop_reason == 'frame')
        assert report.last_drop_topic == '/follower/target_wrench'
        assert "frame 'follower_ft_sensor'" in report.last_drop_detail and "'world'" in report.last_drop_detail
        assert report.dropped_by_reason['frame'] >= 1 and report.step == -1
    finally:
        executor.shutdown()
        op.node.destroy_node()
        node.destroy_node()


def test_target_override_expires_in_the_running_loop(context, reference):
    """Lockstep steps: the override applies while fresh, expires after target_timeout_s, and with
    target_timeout_s = 0 (set at run time) never expires."""
    node = FollowerNode(context=context, parameter_overrides=[SCEN, Parameter('target_timeout_s', value=0.3)])
    d = Driver(context, [node], reference)
    op = Operator(context, d.executor)

    def force_desired_y(k: int) -> float:
        assert d.spin(lambda: k in d.typed['force_desired'])
        return d.typed['force_desired'][k].wrench.force.y

    try:
        d.wait_matched()
        op.send_target((0.0, 15.0, 0.0), until=lambda: node.force_override is not None)
        d.step(0)
        assert force_desired_y(0) == 15.0
        time.sleep(0.45)  # no refresh for longer than 0.3 s
        d.step(1)
        assert force_desired_y(1) == pytest.approx(10.0) and node.force_override is None  # the scenario's F_d
        assert node.set_parameters([Parameter('target_timeout_s', value=0)])[0].successful  # integer: 0.0
        assert node.get_parameter('target_timeout_s').type_ == Parameter.Type.DOUBLE
        op.send_target((0.0, 12.0, 0.0), until=lambda: node.force_override is not None)
        time.sleep(0.45)
        d.step(2)
        assert force_desired_y(2) == 12.0
    finally:
        op.node.destroy_node()
        d.close()


def test_tare_sensor_service_subtracts_the_bias_from_later_readings(context, reference):
    """The arm is out of contact at the start of circle_step: the wrench is a pure sensor bias. After
    the tare the reading the law uses is exactly zero again, so the command is the headless one."""
    node = FollowerNode(context=context, parameter_overrides=[SCEN])
    d = Driver(context, [node], reference)
    op = Operator(context, d.executor)
    bias = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    try:
        d.wait_matched()
        assert not op.call('tare_sensor').success  # no reading yet
        np.testing.assert_array_equal(d.wrenches[0], np.zeros(6))  # out of contact
        d.leader(0), d.leader_full(0), d.wrench(0, values=bias), d.follower(0)
        assert np.linalg.norm(d.force_at(0)) == pytest.approx(np.linalg.norm(bias[:3]))  # the bias, as force
        response = op.call('tare_sensor')
        assert response.success and 'tare offset' in response.message
        np.testing.assert_array_equal(node.tare_offset, bias)
        d.leader(1), d.leader_full(1), d.wrench(1, values=bias + d.wrenches[1]), d.follower(1)
        np.testing.assert_array_equal(d.force_at(1), np.zeros(3))
        np.testing.assert_array_equal(d.commands[1], d.expected_tau(1))
    finally:
        op.node.destroy_node()
        d.close()


def test_reset_integrators_service(context, reference):
    """The parallel law integrates F_e on the force axis while |F| exceeds its threshold; the service
    zeroes the integrator and forgets the Euler continuity."""
    setup = load_follower_setup(SCENARIO)
    control = replace(setup.follower.control, controller='parallel')
    setup = replace(setup, follower=replace(setup.follower, control=control))
    node = FollowerNode(setup, context=context, parameter_overrides=[SCEN])
    d = Driver(context, [node], reference)
    op = Operator(context, d.executor)
    try:
        d.wait_matched()
        pressing = np.array([30.0, 30.0, 30.0, 0.0, 0.0, 0.0])
        for k in range(3):
            d.leader(k), d.leader_full(k), d.wrench(k, values=pressing), d.follower(k)
        assert d.spin(lambda: 2 in d.commands)
        law = node.controller
        assert np.any(law.integrator.state != 0) and law.previous_euler is not None
        response = op.call('reset_integrators')
        assert response.success and 'parallel' in response.message
        np.testing.assert_array_equal(law.integrator.state, np.zeros(6))
        assert law.previous_euler is None
    finally:
        op.node.destroy_node()
        d.close()
