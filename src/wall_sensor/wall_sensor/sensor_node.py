"""Wall sensor node: the follower's wrist force/torque sensor (``ForceTorqueSensor``) on the graph.

    python -m wall_sensor.sensor_node --ros-args -r __ns:=/follower -p scenario_file:=circle_step

Parameters (read-only, validated at start-up; unknown ones are refused)
    ``scenario_file`` (string)  scenario name or path: robot, wall, sensor options, sample period
    ``clock_mode`` (string)     'lockstep' (default) or 'realtime' (act on the newest state only)
    ``joint_name_prefix``       expected joint names ``<prefix>1..6``; '' (default) = '<namespace>_joint_'
                                ('follower_joint_' at the root namespace)

Topics (relative, i.e. in the follower's namespace; specified in :mod:`hybrid_common.graph`)
    sub ``joint_states``  sensor_msgs/JointState of the follower plant
    pub ``wrench``        geometry_msgs/WrenchStamped: the wrench the environment exerts *on the
                          sensor*, in the sensor frame (``header.frame_id`` = the scenario's
                          ``sensor.frame_id``, the flange frame), as a real wrist sensor reports it;
                          ``header.stamp`` = the stamp of the joint state it measured, so the
                          controller can pair the two exactly
    pub ``sensor_loop_timing``  realtime only: std_msgs/Float64MultiArray, per measured state its
                          step, the time since the previous one and the callback's compute time
                          (:mod:`hybrid_common.loop_timing`), about once a second

One state in, one wrench out, in stamp order: a state whose stamp is not newer than the last one
measured, too far ahead (``stamp_future``, more than 10 periods past the newest accepted step), or
that is malformed (not 6 finite positions/velocities, joint names that are not a permutation of the
arm's, off-grid stamp), is dropped and counted per reason (``dropped``, ``dropped_by_reason``), so
the sensor's filter/noise state advances exactly once per control step, as in the headless loop.
Reordered joint names are reordered.

Configuration: :func:`wall_sensor.sensor.load_sensor_setup` (built on :mod:`arm_sim.world`); no
dependency on the controller packages.
"""

from __future__ import annotations

import time

from arm_sim.contact import Wall
from arm_sim.model import ArmModel
from arm_sim.robot_config import graph_joint_names
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import set_wrench
from hybrid_common.graph import JOINT_STATES, SENSOR, SENSOR_LOOP_TIMING, WRENCH
from hybrid_common.inputs import CountsDrops, DropCounter, StateInput
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import declare_graph_node, require
from hybrid_common.stamps import period_ns
from rclpy.node import Node
from sensor_msgs.msg import JointState

from wall_sensor.sensor import ForceTorqueSensor, SensorSetup, load_sensor_setup


class WallSensorNode(CountsDrops, FlushesLoopTiming, Node):
    """Measures the contact wrench of every follower state and publishes it like a real F/T sensor."""

    def __init__(self, scenario: SensorSetup | None = None, node_name: str = 'wall_sensor', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        scenario_file, clock_mode, prefix, arm = declare_graph_node(self, 'follower')
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_sensor_setup(scenario_file)
        self.joint_names = graph_joint_names(scenario.robot, prefix, arm)
        self.period = scenario.control_period
        self.frame_id = scenario.sensor.frame_id
        self.sensor = ForceTorqueSensor(
            ArmModel(scenario.robot), Wall(scenario.wall), scenario.sensor, scenario.control_period
        )
        self._drops = DropCounter(self.get_logger())
        self._states = StateInput(period_ns(self.period), clock_mode == 'realtime', self.joint_names, self._drops)
        self._out = WrenchStamped()
        self._out.header.frame_id = self.frame_id
        self._pub = self.create_publisher(WRENCH.msg_type, WRENCH.name, WRENCH.profile)
        self._timing = (
            LoopTimingPublisher(self, CONTROLLER_FIELDS, SENSOR_LOOP_TIMING) if clock_mode == 'realtime' else None
        )
        self._sub = self.create_subscription(
            JOINT_STATES.msg_type, JOINT_STATES.name, self._on_state, JOINT_STATES.reader_profile(SENSOR, clock_mode)
        )
        self.get_logger().info(f'wrist sensor ready (frame {self.frame_id!r})')

    @property
    def last_k(self) -> int:
        """The last state measured (-1 before the first)."""
        return self._states.last_k

    def _on_state(self, msg: JointState) -> None:
        start_ns = time.monotonic_ns()
        state = self._states.accept(msg)
        if state is None:
            return
        k, q, qd = state
        out = self._out  # reused (rclpy serializes on publish)
        out.header.stamp = msg.header.stamp
        set_wrench(out.wrench, self.sensor.measure(q, qd))
        self._pub.publish(out)
        if self._timing is not None:
            self._timing.answered(k, start_ns)


def main(args: list[str] | None = None) -> int:
    return run_node(WallSensorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
