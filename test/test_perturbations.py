"""The plant/sensor perturbations of issue 14: sensor delay, a tool on the sensor, the sensor bias.

* ``sensor.delay_steps`` n: the reading returned at step k is the conditioned reading of step k - n (zeros
  before), with its age n T and its measurement stamp; the headless loop tells a controller that asks
  (``observe_wrench_age``) the age before every compute; the sensor node stamps the delayed reading with its
  measurement time.
* ``sensor.tool``: the plant carries the point mass (:func:`arm_sim.payload.payload_model`), the reading
  includes its static weight; both checked against pinocchio independently of the code under test.
* ``sensor.bias`` is a sensor-frame offset.
* The defaults change nothing (an explicit zero delay and massless tool run bit-identically to the default).
"""

from __future__ import annotations

import copy
import dataclasses
import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.contact import Wall, sensor_to_world
from arm_sim.model import LWA, ArmModel
from arm_sim.payload import ToolConfig, payload_model, tool_from_source, tool_gravity_wrench
from arm_sim.robot_config import load_robot_file
from conftest import ROOT
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario, load_scenario, scenario_from_dict
from hybrid_common.config import ConfigError
from wall_sensor.sensor import MAX_DELAY_STEPS, DelayLine, ForceTorqueSensor, SensorConfig

from hybrid_bringup import headless

TOOL = {'mass': 1.0, 'center_of_mass': [0.02, -0.03, 0.1]}
"""The issue's tool: 1 kg, its COM 0.1 m off the sensor (along the sensor's z, with a small lateral offset)."""
PANDA = ROOT / 'config' / 'robots' / 'panda.yaml'
"""A URDF arm whose sensor frame (panda_link8) is not its tool frame (panda_hand_tcp)."""


def variant(name: str, sensor: dict[str, Any], duration: float | None = None) -> Scenario:
    """A shipped scenario with its ``sensor`` section updated by ``sensor``."""
    src = copy.deepcopy(load_scenario(name).source)
    src.setdefault('sensor', {}).update(sensor)
    if duration is not None:
        src['duration_s'] = duration
    return scenario_from_dict(src, name)


def random_configurations(model: ArmModel, count: int, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-np.pi, np.pi, model.n_joints) for _ in range(count)]


# ---------------------------------------------------------------------------------------------
# delay
# ---------------------------------------------------------------------------------------------
def test_delay_line_returns_the_value_of_n_pushes_ago() -> None:
    line = DelayLine(3)
    out = [line.push(np.full(6, float(k)), k) for k in range(8)]
    for k, (value, stamp) in enumerate(out):
        if k < 3:
            assert stamp is None and not value.any()
        else:
            assert stamp == k - 3
            np.testing.assert_array_equal(value, np.full(6, float(k - 3)))
    same = np.ones(6)
    assert DelayLine(0).push(same, 'now') == (same, 'now')  # no delay: the very value, no copy


@pytest.mark.parametrize('n', [1, 2, 7])
def test_delayed_reading_is_the_conditioned_reading_of_n_steps_ago(n: int) -> None:
    """With noise, bias and filter on, the delayed sensor returns exactly the undelayed sensor's reading of
    step k - n (conditioning happens when the reading is taken), with its stamp and age n T."""
    scenario = load_scenario('const_step')
    options = {'noise_std': [0.5] * 6, 'bias': [1, -2, 3, 0.1, -0.2, 0.3], 'cutoff_hz': 20.0, 'seed': 4}
    period = scenario.control_period
    model = ArmModel(scenario.robot)
    wall = Wall(scenario.wall)
    plain = ForceTorqueSensor(model, wall, SensorConfig.from_dict(options), period)
    delayed = ForceTorqueSensor(model, wall, SensorConfig.from_dict({**options, 'delay_steps': n}), period)
    assert plain.reading_age_s == 0.0 and delayed.reading_age_s == n * period
    ts = HeadlessSimulation(scenario).run(60)  # states through first contact
    q, qd = ts[:, 1:7], ts[:, 7:13]
    reference = [plain.measure(q[k], qd[k], k) for k in range(len(ts))]
    assert plain.measured_at == len(ts) - 1
    assert np.abs(reference[-1]).max() > 1.0  # in contact: readings that differ from step to step
    for k in range(len(ts)):
        reading = delayed.measure(q[k], qd[k], k * period)
        if k < n:
            assert delayed.measured_at is None
            np.testing.assert_array_equal(reading, np.zeros(6))
        else:
            assert delayed.measured_at == (k - n) * period
            np.testing.assert_array_equal(reading, reference[k - n])


class AgeObserver:
    """Wraps a controller: records the ages it is told and the wrenches it computes from, in call order."""

    def __init__(self, law: Any) -> None:
        self.law = law
        self.calls: list[tuple[str, Any]] = []

    def observe_wrench_age(self, age_s: float) -> None:
        self.calls.append(('age', age_s))

    def compute(self, *args: Any, **kwargs: Any) -> Any:
        self.calls.append(('compute', args[3].copy()))
        return self.law.compute(*args, **kwargs)


def test_headless_loop_passes_the_delayed_reading_and_its_age(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each step the controller is told the age n T before it computes, from the reading of step k - n."""
    n, steps = 3, 80
    scenario = variant('const_step', {'delay_steps': n})
    observers: list[AgeObserver] = []
    make_controller = headless.make_controller

    def make(*args: Any, **kwargs: Any) -> AgeObserver:
        observers.append(AgeObserver(make_controller(*args, **kwargs)))
        return observers[-1]

    monkeypatch.setattr(headless, 'make_controller', make)
    ts = HeadlessSimulation(scenario).run(steps)
    calls = observers[0].calls
    assert [c[0] for c in calls] == ['age', 'compute'] * steps
    assert all(age == n * scenario.control_period for kind, age in calls if kind == 'age')
    sensor = ForceTorqueSensor(ArmModel(scenario.robot), Wall(scenario.wall), SensorConfig(), scenario.control_period)
    undelayed = [sensor.measure(row[1:7], row[7:13]) for row in ts]
    given = [w for kind, w in calls if kind == 'compute']
    for k in range(steps):
        np.testing.assert_array_equal(given[k], np.zeros(6) if k < n else undelayed[k - n])
    assert np.abs(given[-1]).max() > 1.0  # the delayed loop is in contact: the comparison above means something


# ---------------------------------------------------------------------------------------------
# tool
# ---------------------------------------------------------------------------------------------
def gravity_torque(model: ArmModel, q: np.ndarray) -> np.ndarray:
    return pin.computeGeneralizedGravity(model.model, model.new_data(), q).copy()


def com_jacobian(model: ArmModel, q: np.ndarray, com_sensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear Jacobian of the point rigidly at ``com_sensor`` (sensor frame) and the sensor rotation, from the
    sensor frame's own Jacobian: v_c = v_s + ω x r, r = R_s c."""
    data = model.new_data()
    jac = pin.computeFrameJacobian(model.model, data, q, model.sensor_frame_id, LWA)
    pin.forwardKinematics(model.model, data, q)
    placement = pin.updateFramePlacement(model.model, data, model.sensor_frame_id)
    r = placement.rotation @ com_sensor
    return jac[:3] - pin.skew(r) @ jac[3:], placement.rotation.copy()


@pytest.mark.parametrize('robot', ['thesis', 'panda'])
def test_payload_plant_carries_the_tool_weight_at_its_com(robot: str) -> None:
    """g_payload(q) - g(q) = -J_c^T m g (the torque that holds the point mass), and the mass matrix grows by
    m J_c^T J_c: the point mass sits at the COM on the sensor-carrying link."""
    model = ArmModel(load_robot_file(ROOT / 'config' / 'robot.yaml' if robot == 'thesis' else PANDA))
    tool = ToolConfig.from_dict(TOOL)
    assert tool is not None
    loaded = payload_model(model, tool)
    gravity = np.asarray(model.config.gravity)
    for q in random_configurations(model, 4):
        j_c, _ = com_jacobian(model, q, tool.center_of_mass)
        np.testing.assert_allclose(
            gravity_torque(loaded, q) - gravity_torque(model, q), -j_c.T @ (tool.mass * gravity), atol=1e-12
        )
        mass = pin.crba(model.model, model.new_data(), q)
        mass_loaded = pin.crba(loaded.model, loaded.new_data(), q)
        upper = np.triu_indices(model.n_joints)
        np.testing.assert_allclose((mass_loaded - mass)[upper], (tool.mass * j_c.T @ j_c)[upper], atol=1e-12)


@pytest.mark.parametrize('robot', ['thesis', 'panda'])
def test_free_space_reading_at_rest_is_the_wrench_that_holds_the_tool(robot: str) -> None:
    """At rest in free space the reading is the tool's weight in the sensor frame: mapped to the world (the
    thesis's F, what the flange applies to the tool) and through the sensor Jacobian it gives exactly the
    gravity-torque difference of the arm with and without the payload, J_s^T F = g_payload - g."""
    model = ArmModel(load_robot_file(ROOT / 'config' / 'robot.yaml' if robot == 'thesis' else PANDA))
    scenario = load_scenario('const_step')
    far_wall = Wall(dataclasses.replace(scenario.wall, offset=100.0))  # never touched
    config = SensorConfig.from_dict({'tool': TOOL})
    sensor = ForceTorqueSensor(model, far_wall, config)
    loaded = payload_model(model, config.tool)
    for q in random_configurations(model, 4, seed=8):
        reading = sensor.measure(q, np.zeros(model.n_joints))
        data = model.new_data()
        pin.forwardKinematics(model.model, data, q)
        rotation = pin.updateFramePlacement(model.model, data, model.sensor_frame_id).rotation
        jac = pin.computeFrameJacobian(model.model, data, q, model.sensor_frame_id, LWA)
        expected = gravity_torque(loaded, q) - gravity_torque(model, q)
        np.testing.assert_allclose(jac.T @ sensor_to_world(reading, rotation), expected, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(reading[:3]), 9.81 * TOOL['mass'], rtol=1e-12)


def test_tool_gravity_wrench_sign_and_lever() -> None:
    """Sensor frame = world frame, COM 0.1 m along x: the weight pulls down on the sensor (f_z = -m g) and
    its moment about the sensor origin is c x f = (0, +0.1 m g, 0); no tool, no mass: zeros."""
    tool = ToolConfig(2.0, np.array([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(
        tool_gravity_wrench(tool, np.array([0, 0, -9.81]), np.eye(3)), [0, 0, -19.62, 0, 0.1 * 19.62, 0]
    )
    assert not tool_gravity_wrench(None, np.array([0, 0, -9.81]), np.eye(3)).any()
    assert not tool_gravity_wrench(ToolConfig(0.0, np.ones(3)), np.array([0, 0, -9.81]), np.eye(3)).any()


def test_no_tool_is_the_same_model_and_the_controller_keeps_the_arm_without_it() -> None:
    model = ArmModel(load_robot_file(ROOT / 'config' / 'robot.yaml'))
    assert payload_model(model, None) is model
    assert payload_model(model, ToolConfig(0.0, np.array([0.0, 0.0, 0.1]))) is model
    sim = HeadlessSimulation(variant('const_step', {'tool': TOOL}, duration=0.05))
    assert sim.plant_model is not sim.model and sim.follower_plant.arm is sim.plant_model
    assert sim.leader_plant.arm is sim.leader_model is sim.model  # the leader carries no tool
    assert sim.controller.model is sim.model  # the controller's model: the arm without the tool
    plant_tool, sensor_tool = tool_from_source(sim.scenario.source), sim.scenario.tool  # plant node / sensor parse
    assert plant_tool is not None and sensor_tool is not None and plant_tool.mass == sensor_tool.mass == 1.0
    np.testing.assert_array_equal(plant_tool.center_of_mass, sensor_tool.center_of_mass)


def test_tool_run_reads_its_weight_before_contact() -> None:
    """Headless with a tool: before contact the follower's measured force is the tool's weight (a controller
    without gravity compensation regulates it as contact force: the problem the extended law addresses)."""
    scenario = variant('const_step', {'tool': TOOL}, duration=0.05)
    sim = HeadlessSimulation(scenario)
    ts = sim.run()
    force = ts[:, sim.columns.index('fx') : sim.columns.index('fz') + 1]
    np.testing.assert_allclose(np.linalg.norm(force[0]), 9.81 * TOOL['mass'], rtol=1e-12)  # at rest, free space
    np.testing.assert_allclose(force[0], -TOOL['mass'] * np.array([0.0, 0.0, -9.81]), atol=1e-12)  # F holds it up


# ---------------------------------------------------------------------------------------------
# bias
# ---------------------------------------------------------------------------------------------
def test_bias_is_a_sensor_frame_offset() -> None:
    """Biased minus unbiased reading = the bias in the sensor frame whatever the orientation: in the world it
    turns with the flange (-R_s b, the thesis's F convention)."""
    scenario = load_scenario('const_step')
    model = ArmModel(scenario.robot)
    bias = np.array([2.0, 0.0, 0.0, 0.0, 0.2, 0.0])
    plain = ForceTorqueSensor(model, Wall(scenario.wall))
    biased = ForceTorqueSensor(model, Wall(scenario.wall), SensorConfig.from_dict({'bias': bias.tolist()}))
    for q in random_configurations(model, 3, seed=5):
        qd = np.zeros(6)
        difference = biased.measure(q, qd) - plain.measure(q, qd)
        np.testing.assert_allclose(difference, bias, atol=1e-12)
        rotation, _ = model.flange_pose(model.new_data(), q)
        world = sensor_to_world(biased.measure(q, qd), rotation) - sensor_to_world(plain.measure(q, qd), rotation)
        np.testing.assert_allclose(world, -np.concatenate([rotation @ bias[:3], rotation @ bias[3:]]), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ('sensor', 'key'),
    [
        ({'delay_steps': MAX_DELAY_STEPS + 1}, 'sensor.delay_steps'),
        ({'delay_steps': -1}, 'sensor.delay_steps'),
        ({'delay_steps': 1.5}, 'sensor.delay_steps'),
        ({'delay_steps': True}, 'sensor.delay_steps'),
        ({'tool': {'mass': -1.0}}, 'sensor.tool.mass'),
        ({'tool': {'center_of_mass': [0, 0, 0.1]}}, 'sensor.tool.mass'),
        ({'tool': {'mass': 1.0, 'center_of_mass': [0, 0.1]}}, 'sensor.tool.center_of_mass'),
        ({'tool': {'mass': 1.0, 'com': [0, 0, 0.1]}}, 'sensor.tool.com'),
        ({'tool': [1.0]}, 'sensor.tool'),
    ],
)
def test_bad_perturbation_config_is_rejected_naming_the_key(sensor: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError, match=f'^{re.escape(key)}:'):
        variant('const_step', sensor)


def test_tool_on_the_mujoco_plant_is_rejected() -> None:
    src = copy.deepcopy(load_scenario('const_step').source)
    src['sensor']['tool'] = TOOL
    src['plant'] = {'engine': 'mujoco'}
    with pytest.raises(ConfigError, match=r'^sensor\.tool: not supported with plant\.engine mujoco'):
        scenario_from_dict(src, 'const_step')


def test_explicit_defaults_run_bit_identically() -> None:
    """delay_steps 0 and a massless tool are the default sensor: the same run, bit for bit (the ten thesis
    scenarios against their committed baseline: scripts/check_identical.py)."""
    default = HeadlessSimulation(load_scenario('circle_step').with_duration(1.0)).run()
    explicit = variant('circle_step', {'delay_steps': 0, 'tool': {'mass': 0.0, 'center_of_mass': [0, 0, 0.1]}}, 1.0)
    np.testing.assert_array_equal(HeadlessSimulation(explicit).run(), default)


@pytest.mark.parametrize('scale', [0.8, 1.2])
def test_mass_scale_twenty_percent_runs(scale: float) -> None:
    """The comparison's model-error case at ±20 %: a scaled controller model runs beside the payload plant."""
    from hybrid_analysis.comparison.cases import scaled_model

    scenario = variant('const_step', {'tool': TOOL}, duration=0.3)
    sim = HeadlessSimulation(scenario, controller_model=scaled_model(scenario, scale))
    assert sim.controller.model is not sim.model
    assert np.isfinite(sim.run()).all()


# ---------------------------------------------------------------------------------------------
# the sensor node
# ---------------------------------------------------------------------------------------------
def test_sensor_node_publishes_delayed_readings_with_their_measurement_stamps(context: Any, tmp_path: Any) -> None:
    """Fed follower states k = 0..9 with ``delay_steps`` 3, the node publishes 7 readings, the one of state k - 3
    on state k, stamped t_{k-3}, equal to the pure sensor's undelayed reading of that state."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from hybrid_common.conversions import wrench_vector
    from hybrid_common.qos import SENSOR_QOS, STATE_QOS
    from hybrid_common.stamps import stamp_from_ns, stamp_to_ns
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from wall_sensor.sensor_node import WallSensorNode

    n, states = 3, 10
    scenario = load_scenario('const_step')
    ts = HeadlessSimulation(scenario).run(60)[-states:]  # in contact: distinct readings
    sensor = WallSensorNode(
        context=context,
        namespace='follower',
        parameter_overrides=[Parameter('scenario_file', value='const_step'), Parameter('delay_steps', value=n)],
    )
    probe = rclpy.create_node('probe', context=context)
    pub = probe.create_publisher(JointState, '/follower/joint_states', STATE_QOS)
    received: list[Any] = []
    sub = probe.create_subscription(WrenchStamped, '/follower/wrench', received.append, SENSOR_QOS)
    executor = SingleThreadedExecutor(context=context)
    for node in (sensor, probe):
        executor.add_node(node)

    def spin_until(condition: Callable[[], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return condition()

    period_ns = 10_000_000
    try:
        assert sensor.delay_steps == n
        assert spin_until(lambda: pub.get_subscription_count() == 1 and sub.get_publisher_count() == 1)
        for k, row in enumerate(ts):
            msg = JointState()
            msg.header.stamp = stamp_from_ns(k * period_ns)
            msg.name = sensor.joint_names
            msg.position, msg.velocity = row[1:7].tolist(), row[7:13].tolist()
            pub.publish(msg)
            assert spin_until(lambda k=k: sensor.last_k == k)
        assert spin_until(lambda: len(received) == states - n)
        plain = ForceTorqueSensor(ArmModel(scenario.robot), Wall(scenario.wall), scenario.sensor)
        expected = [plain.measure(row[1:7], row[7:13]) for row in ts]
        for i, msg in enumerate(received):
            assert stamp_to_ns(msg.header.stamp) == i * period_ns
            np.testing.assert_array_equal(wrench_vector(msg.wrench), expected[i])
    finally:
        executor.shutdown()
        probe.destroy_node()
        sensor.destroy_node()
