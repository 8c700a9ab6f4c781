"""Wall sensor node: the follower's wrist force/torque sensor (``ForceTorqueSensor``) on the graph.

    python -m wall_sensor.sensor_node --ros-args -r __ns:=/follower -p scenario_file:=circle_step

Parameters (read-only, validated at start-up; unknown ones are refused)
    ``scenario_file`` (string)  scenario name or path: robot, wall, sensor options, sample period, plant engine
    ``clock_mode`` (string)     'lockstep' (default) or 'realtime' (act on the newest input only)
    ``joint_name_prefix``       expected joint names ``<prefix>1..6``; '' (default) = '<namespace>_joint_'
                                ('follower_joint_' at the root namespace)
    ``delay_steps`` (integer)   transport delay n of the readings, 0..50 steps; -1 (default) = the scenario's
                                ``sensor.delay_steps``. The follower pairs the reading stamped t_{k-n} with
                                step k by its own ``sensor_delay_steps`` (same default): set both to the
                                same value (a graph run leaves both at the scenario's)

Two modes, by the scenario's ``plant.engine`` (specified in :mod:`hybrid_common.graph`)
    ``builtin``  the sensor *computes* the reading: from each follower state (``joint_states``) and the
                 scenario's wall model, the wrench the wall exerts on the flange
                 (:meth:`ForceTorqueSensor.measure`), then noise, bias and filter.
    ``mujoco``   the plant has its own F/T sensor (MuJoCo's force/torque sensors at the sensor frame) and
                 publishes its raw reading (``ft_sensor_raw``); the sensor node only *conditions* it
                 (:meth:`ForceTorqueSensor.condition`: the same noise, bias and filter), as the headless
                 loop does with ``MujocoPlant.sensor_wrench``. It does not subscribe ``joint_states``.

Topics (relative, i.e. in the follower's namespace)
    sub ``joint_states``  builtin: sensor_msgs/JointState of the follower plant
    sub ``ft_sensor_raw`` mujoco: geometry_msgs/WrenchStamped, the plant's raw reading (sensor frame,
                          ``header.frame_id`` = the scenario's ``sensor.frame_id``, stamp t_k of its state)
    pub ``wrench``        geometry_msgs/WrenchStamped: the wrench the environment exerts *on the
                          sensor*, in the sensor frame (``header.frame_id`` = the scenario's
                          ``sensor.frame_id``, the flange frame), as a real wrist sensor reports it;
                          ``header.stamp`` = the stamp of the joint state (or raw reading) it measured,
                          so the controller can pair the two exactly. With a delay of n steps the
                          reading published on input k is the one measured on input k - n, stamped with
                          *its* measurement time (t_{k-n}, the stamp of that input); nothing is published
                          for the first n inputs (no reading has come through the delay yet)
    pub ``sensor_loop_timing``  realtime only: std_msgs/Float64MultiArray, per measured state its
                          step, the time since the previous one and the callback's compute time
                          (:mod:`hybrid_common.loop_timing`), about once a second

One input in, one wrench out, in stamp order: an input whose stamp is not newer than the last one
measured, too far ahead (``stamp_future``, more than 10 periods past the newest accepted step), or
that is malformed (states: not 6 finite positions/velocities, joint names that are not a permutation
of the arm's; raw readings: not 6 finite values, a frame other than ``sensor.frame_id``; either: an
off-grid stamp), is dropped and counted per reason (``dropped``, ``dropped_by_reason``), so the
sensor's filter/noise state advances exactly once per control step, as in the headless loop.
Reordered joint names are reordered.

Configuration: :func:`wall_sensor.sensor.load_sensor_setup` (built on :mod:`arm_sim.world`); no
dependency on the controller packages.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
from arm_sim.contact import Wall
from arm_sim.model import ArmModel
from arm_sim.robot_config import graph_joint_names
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import set_wrench, wrench_vector
from hybrid_common.graph import FT_SENSOR_RAW, JOINT_STATES, SENSOR, SENSOR_LOOP_TIMING, WRENCH, GraphOptions
from hybrid_common.inputs import MAX_LEAD_PERIODS, CountsDrops, DropCounter, StateInput
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import declare, declare_graph_node, require
from hybrid_common.stamps import period_ns, stamp_to_ns
from hybrid_common.validation import MessageError, StepReference, step_of
from hybrid_common.validation import wrench as valid_wrench
from rclpy.node import Node
from sensor_msgs.msg import JointState

from wall_sensor.sensor import MAX_DELAY_STEPS, ForceTorqueSensor, SensorSetup, load_sensor_setup

SCENARIO_DELAY = -1
"""``delay_steps`` parameter value that keeps the scenario's ``sensor.delay_steps``."""


class RawWrenchInput:
    """The plant's raw F/T readings (``ft_sensor_raw``), each accepted once, in stamp order: :meth:`accept`
    gives the step and the 6-vector, or None after counting why it was dropped (as :class:`StateInput`
    for states: not newer than the last one, more than :data:`MAX_LEAD_PERIODS` ahead, off-grid, not 6
    finite values, another frame)."""

    def __init__(self, period_ns: int, realtime: bool, frame_id: str, drops: DropCounter) -> None:
        self.period_ns = period_ns
        self.frame_id = frame_id
        self.last_k = -1
        self._reference = StepReference(period_ns, realtime)
        self._drops = drops

    def accept(self, msg: WrenchStamped) -> tuple[int, np.ndarray] | None:
        try:
            k = step_of(stamp_to_ns(msg.header.stamp), self.period_ns, FT_SENSOR_RAW.name, last=self.last_k)
            self._reference.check_future(k, time.monotonic_ns(), MAX_LEAD_PERIODS, FT_SENSOR_RAW.name)
            raw = valid_wrench(wrench_vector(msg.wrench), msg.header.frame_id, self.frame_id, FT_SENSOR_RAW.name)
        except MessageError as exc:
            self._drops.exc(exc)
            return None
        self._reference.observe(k, time.monotonic_ns())
        self.last_k = k
        return k, raw


class WallSensorNode(CountsDrops, FlushesLoopTiming, Node):
    """Measures (builtin plant) or conditions (MuJoCo plant) the contact wrench of every follower state and
    publishes it like a real F/T sensor."""

    def __init__(self, scenario: SensorSetup | None = None, node_name: str = 'wall_sensor', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        delay = declare(
            self,
            'delay_steps',
            SCENARIO_DELAY,
            f"Transport delay of the readings [control steps], 0..{MAX_DELAY_STEPS}; {SCENARIO_DELAY} = the scenario's "
            "sensor.delay_steps. A delayed reading is stamped with its measurement time. The follower's "
            'sensor_delay_steps must be the same',
            value_range=(SCENARIO_DELAY, MAX_DELAY_STEPS),
        )
        scenario_file, clock_mode, prefix, arm = declare_graph_node(self, 'follower')
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_sensor_setup(scenario_file)
        if delay != SCENARIO_DELAY:
            scenario = dataclasses.replace(scenario, sensor=dataclasses.replace(scenario.sensor, delay_steps=delay))
        self.delay_steps = scenario.sensor.delay_steps
        self.joint_names = graph_joint_names(scenario.robot, prefix, arm)
        self.period = scenario.control_period
        self.frame_id = scenario.sensor.frame_id
        self.plant_engine = scenario.plant_engine
        self.sensor = ForceTorqueSensor(
            ArmModel(scenario.robot), Wall(scenario.wall), scenario.sensor, scenario.control_period
        )
        self._drops = DropCounter(self.get_logger())
        realtime = clock_mode == 'realtime'
        self._states = StateInput(period_ns(self.period), realtime, self.joint_names, self._drops)
        self._raw = RawWrenchInput(period_ns(self.period), realtime, self.frame_id, self._drops)
        self._out = WrenchStamped()
        self._out.header.frame_id = self.frame_id
        self._pub = self.create_publisher(WRENCH.msg_type, WRENCH.name, WRENCH.profile)
        self._timing = LoopTimingPublisher(self, CONTROLLER_FIELDS, SENSOR_LOOP_TIMING) if realtime else None
        options = GraphOptions(clock_mode, plant_engine=self.plant_engine)
        if FT_SENSOR_RAW.when.holds(options):  # the plant reads the wrench: condition it
            self._sub = self.create_subscription(
                FT_SENSOR_RAW.msg_type,
                FT_SENSOR_RAW.name,
                self._on_raw,
                FT_SENSOR_RAW.reader_profile(SENSOR, clock_mode),
            )
        else:  # compute it from the state and the wall model
            self._sub = self.create_subscription(
                JOINT_STATES.msg_type,
                JOINT_STATES.name,
                self._on_state,
                JOINT_STATES.reader_profile(SENSOR, clock_mode),
            )
        self.get_logger().info(
            f'wrist sensor ready (frame {self.frame_id!r}, from {self._sub.topic_name}, {self.plant_engine} plant)'
        )

    @property
    def last_k(self) -> int:
        """The last state measured (-1 before the first)."""
        return max(self._states.last_k, self._raw.last_k)

    def _on_state(self, msg: JointState) -> None:
        start_ns = time.monotonic_ns()
        state = self._states.accept(msg)
        if state is None:
            return
        k, q, qd = state
        self._publish(k, self.sensor.measure(q, qd, msg.header.stamp), start_ns)

    def _on_raw(self, msg: WrenchStamped) -> None:
        start_ns = time.monotonic_ns()
        reading = self._raw.accept(msg)
        if reading is None:
            return
        k, raw = reading
        self._publish(k, self.sensor.condition(raw, msg.header.stamp), start_ns)

    def _publish(self, k: int, wrench: np.ndarray, start_ns: int) -> None:
        """``wrench`` (sensor frame, the reading the delay line gave back on input ``k``) stamped with the
        stamp of the input it measured; nothing while the delay line is still filling."""
        stamp: Any = self.sensor.measured_at
        if stamp is not None:
            out = self._out  # reused (rclpy serializes on publish)
            out.header.stamp = stamp
            set_wrench(out.wrench, wrench)
            self._pub.publish(out)
        if self._timing is not None:
            self._timing.answered(k, start_ns)


def main(args: list[str] | None = None) -> int:
    return run_node(WallSensorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
