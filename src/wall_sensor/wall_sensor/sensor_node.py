"""Wall sensor node: the follower's wrist force/torque sensor (``ForceTorqueSensor``) on the graph.

    python -m wall_sensor.sensor_node --ros-args -r __ns:=/follower -p scenario_file:=circle_step

Parameters (read-only, validated at start-up)
    ``scenario_file`` (string)  scenario name or path: robot, wall, sensor options, sample period

Topics (relative, i.e. in the follower's namespace)
    sub ``joint_states``  sensor_msgs/JointState of the follower plant
    pub ``wrench``        geometry_msgs/WrenchStamped: the wrench the environment exerts *on the
                          sensor*, in the sensor frame (``header.frame_id`` = the scenario's
                          ``sensor.frame_id``, the flange frame), as a real wrist sensor reports it;
                          ``header.stamp`` = the stamp of the joint state it measured, so the
                          controller can pair the two exactly

One state in, one wrench out, in stamp order: a state whose stamp is not newer than the last one
measured, or that is malformed (not 6 finite positions/velocities, off-grid stamp), is dropped and
counted (``dropped``), so the sensor's filter/noise state advances exactly once per control step,
as in the headless loop.

Dependency note: the scenario schema (``load_scenario``) lives in ``hybrid_follower``, which this node
imports at run time although ``wall_sensor``'s package.xml does not declare it.
"""

from __future__ import annotations

from arm_sim.contact import Wall
from arm_sim.model import ArmModel
from arm_sim.robot_config import N_JOINTS
from arm_sim.ros_common import (
    SENSOR_QOS,
    STATE_QOS,
    MessageError,
    as_vector,
    declare,
    latest_only,
    require,
    run_node,
    set_wrench,
    step_index,
)
from geometry_msgs.msg import WrenchStamped
from hybrid_follower.scenario import Scenario, load_scenario
from rclpy.node import Node
from sensor_msgs.msg import JointState

from wall_sensor.sensor import ForceTorqueSensor


class WallSensorNode(Node):
    """Measures the contact wrench of every follower state and publishes it like a real F/T sensor."""

    def __init__(self, scenario: Scenario | None = None, node_name: str = 'wall_sensor', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        scenario_file = declare(self, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
        clock_mode = declare(self, 'clock_mode', 'lockstep',
                             "'lockstep' or 'realtime' (realtime: act on the newest input only)")
        require(clock_mode in ('lockstep', 'realtime'), 'clock_mode',
                f"expected 'lockstep' or 'realtime', got {clock_mode!r}")
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_scenario(scenario_file)
        self.period = scenario.control_period
        self.frame_id = scenario.sensor.frame_id
        self.sensor = ForceTorqueSensor(ArmModel(scenario.robot), Wall(scenario.wall), scenario.sensor,
                                        scenario.control_period)
        self.dropped = 0
        self.last_k = -1
        self._pub = self.create_publisher(WrenchStamped, 'wrench', SENSOR_QOS)
        self._sub = self.create_subscription(JointState, 'joint_states', self._on_state,
                                             STATE_QOS if clock_mode == 'lockstep' else latest_only(STATE_QOS))
        self.get_logger().info(f'wrist sensor ready (frame {self.frame_id!r})')

    def _on_state(self, msg: JointState) -> None:
        try:
            k = step_index(msg.header.stamp, self.period)
            q = as_vector(msg.position, N_JOINTS, 'joint_states.position')
            qd = as_vector(msg.velocity, N_JOINTS, 'joint_states.velocity')
        except MessageError as exc:
            self._drop(str(exc))
            return
        if k <= self.last_k:
            self._drop(f'state for step {k} is not newer than step {self.last_k}')
            return
        self.last_k = k
        out = WrenchStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self.frame_id
        set_wrench(out.wrench, self.sensor.measure(q, qd))
        self._pub.publish(out)

    def _drop(self, reason: str) -> None:
        self.dropped += 1
        self.get_logger().warning(f'dropped ({self.dropped} so far): {reason}', throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    return run_node(WallSensorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
