"""Parameters as a ROS user meets them: ``ros2 param set / get / describe`` are the node's
``~/set_parameters``, ``~/get_parameters`` and ``~/describe_parameters`` services, called here with real
clients (in one process, fresh Context per test); and the generated parameter table is current.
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
from conftest import ROOT
from hybrid_common.parameters import INT64_MAX, ParameterError, coerce
from hybrid_follower.follower_node import FollowerNode
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

SCEN = Parameter('scenario_file', value='circle_step')
NODE = '/follower_controller'


def test_coerce_keeps_the_declared_kind():
    assert coerce(40, 'double') == 40.0 and isinstance(coerce(40, 'double'), float)
    assert coerce(True, 'double') is True  # a bool is not a number: left for the check to name
    assert coerce([10, 10, 10, 1, 1, 1], 'double_array') == [10.0, 10.0, 10.0, 1.0, 1.0, 1.0]
    assert all(isinstance(x, float) for x in coerce([1, 2.5], 'double_array'))
    assert coerce([0.0, 1.0, 0.0], 'integer_array') == [0, 1, 0]
    assert coerce([0.5, 1.0], 'integer_array') == [0.5, 1.0]  # not integral: unchanged, the check rejects it
    assert coerce('fast', 'double_array') == 'fast'
    with pytest.raises(ValueError, match='kind'):
        coerce(1, 'float')


class ParamClient:
    """What ``ros2 param`` does: the node's parameter services."""

    def __init__(self, ctx, node) -> None:
        self.node = rclpy.create_node('param_client', context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(node)
        self.executor.add_node(self.node)
        self._set = self.node.create_client(SetParameters, f'{NODE}/set_parameters')
        self._get = self.node.create_client(GetParameters, f'{NODE}/get_parameters')
        self._describe = self.node.create_client(DescribeParameters, f'{NODE}/describe_parameters')

    def _call(self, client, request):
        deadline = time.monotonic() + 10.0
        while not client.service_is_ready():
            assert time.monotonic() < deadline, f'{client.srv_name} not available'
            self.executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done():
            assert time.monotonic() < deadline, f'{client.srv_name}: no answer'
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def set(self, name: str, value):
        """``ros2 param set <node> name value``: the value as the command line parses it (ints stay ints)."""
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self._call(self._set, request).results[0]

    def get(self, name: str):
        return self._call(self._get, GetParameters.Request(names=[name])).values[0]

    def describe(self, name: str):
        return self._call(self._describe, DescribeParameters.Request(names=[name])).descriptors[0]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def follower(context):
    node = FollowerNode(context=context, parameter_overrides=[SCEN])
    client = ParamClient(context, node)
    try:
        yield node, client
    finally:
        client.close()
        node.destroy_node()


def test_integer_array_set_through_the_service_stays_a_double_array(follower):
    node, client = follower
    result = client.set('K_fp', [10, 10, 10, 2, 2, 2])  # what `ros2 param set ... K_fp "[10,10,10,2,2,2]"` sends
    assert result.successful, result.reason
    value = client.get('K_fp')
    assert value.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert list(value.double_array_value) == [10.0, 10.0, 10.0, 2.0, 2.0, 2.0]
    np.testing.assert_array_equal(node.controller.config.gains.K_fp, [10.0, 10.0, 10.0, 2.0, 2.0, 2.0])
    assert client.set('max_contact_force', 40).successful
    value = client.get('max_contact_force')
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 40.0
    assert client.set('selection_force', [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]).successful  # integral doubles: integers
    assert client.get('selection_force').type == ParameterType.PARAMETER_INTEGER_ARRAY
    bad = client.set('K_fp', 'fast')
    assert not bad.successful and "'K_fp'" in bad.reason
    assert client.get('K_fp').type == ParameterType.PARAMETER_DOUBLE_ARRAY  # the type never changes


def test_range_violation_is_rejected_with_its_reason(follower):
    node, client = follower
    result = client.set('max_contact_force', -5.0)
    assert not result.successful
    assert 'max_contact_force' in result.reason and 'out of range' in result.reason and 'Min: 0.0' in result.reason
    assert client.get('max_contact_force').double_value == 100.0 and node.safe.params.max_contact_force == 100.0
    result = client.set('target_timeout_s', -1)  # an integer, converted, then out of range
    assert not result.successful and 'target_timeout_s' in result.reason and 'out of range' in result.reason
    result = client.set('max_contact_force', math.inf)  # on the range's edge, but not finite: the node's check
    assert not result.successful and "'max_contact_force': expected a finite positive number" in result.reason
    result = client.set('K_pd', [40, 40, 40, 20, 20, -20])  # an array: the node checks each entry
    assert not result.successful and "'K_pd': expected 6 finite positive numbers" in result.reason


def test_descriptors_carry_ranges_and_say_what_an_array_cannot(follower):
    _, client = follower
    d = client.describe('max_contact_force')
    assert not d.read_only and d.type == ParameterType.PARAMETER_DOUBLE
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, math.inf)
    d = client.describe('leader_stale_periods')
    assert d.read_only and (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, INT64_MAX)
    d = client.describe('euler_guard_cos')
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 1.0)
    d = client.describe('K_fp')
    assert not d.floating_point_range and 'cannot carry a ROS range' in d.additional_constraints
    assert d.type == ParameterType.PARAMETER_DOUBLE_ARRAY


def test_integer_overrides_at_start_up_stay_doubles(context):
    """``-p K_fp:=[10,10,10,1,1,1] -p hold_damping:=25`` on the command line (rcl parses them as integers)."""
    args = ['--ros-args', '-p', 'scenario_file:=circle_step', '-p', 'K_fp:=[10,10,10,1,1,1]', '-p', 'hold_damping:=25']
    node = FollowerNode(context=context, cli_args=args)
    try:
        assert node.get_parameter('K_fp').type_ == Parameter.Type.DOUBLE_ARRAY
        assert list(node.get_parameter('K_fp').value) == [10.0, 10.0, 10.0, 1.0, 1.0, 1.0]
        assert node.get_parameter('hold_damping').type_ == Parameter.Type.DOUBLE and node.safety.hold_damping == 25.0
    finally:
        node.destroy_node()
    with pytest.raises(ParameterError, match=r"'euler_guard_cos': expected a number in \[0, 1\)"):
        FollowerNode(context=context, parameter_overrides=[SCEN, Parameter('euler_guard_cos', value=2)])


def test_committed_parameter_table_is_the_generated_one():
    from hybrid_bringup.parameter_table import render

    committed = (ROOT / 'docs' / 'parameters.md').read_text()
    assert render() == committed, 'docs/parameters.md is out of date: run python scripts/param_table.py'
