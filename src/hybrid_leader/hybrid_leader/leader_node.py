"""Leader node: the leader arm's own tracking controller (``TrackingController``) on the graph.

    python -m hybrid_leader.leader_node --ros-args -r __ns:=/leader -p scenario_file:=circle_step

Parameters (read-only, validated at start-up)
    ``scenario_file`` (string)  scenario name or path: robot, leader trajectory X_d(t) and gains

Topics (relative, i.e. in the leader's namespace)
    sub ``joint_states``   sensor_msgs/JointState of the leader plant, stamped t_k
    pub ``joint_command``  sensor_msgs/JointState: ``effort`` = τ_l [N m] for the state t_k, clipped to
                           the robot's torque limits (as the headless loop does), ``header.stamp`` = t_k,
                           ``name`` = the state's joint names

The controller tracks X_d(t_k) with t_k = k T taken from the state's stamp (k exact, see
:mod:`arm_sim.ros_common`). Every state is answered once, in stamp order; a state that is not newer
than the last one answered or is malformed is dropped and counted (``dropped``). ``saturated``
counts the steps in which a joint torque was clipped.

Dependency note: the scenario schema (``load_scenario``) and ``saturate`` live in ``hybrid_follower``,
which this node imports at run time although ``hybrid_leader``'s package.xml does not declare it.
"""

from __future__ import annotations

from arm_sim.model import ArmModel
from arm_sim.robot_config import N_JOINTS
from arm_sim.ros_common import (
    COMMAND_QOS,
    STATE_QOS,
    MessageError,
    as_vector,
    declare,
    joint_state,
    latest_only,
    require,
    run_node,
    step_index,
    step_time,
)
from hybrid_follower.headless import saturate
from hybrid_follower.scenario import Scenario, load_scenario
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hybrid_leader.tracking import TrackingController


class LeaderNode(Node):
    """Answers every leader state t_k with the tracking torque for X_d(t_k)."""

    def __init__(self, scenario: Scenario | None = None, node_name: str = 'leader_controller', **kwargs) -> None:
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
        self.limits = scenario.robot.torque_limits
        self.controller = TrackingController(ArmModel(scenario.robot), scenario.leader.trajectory,
                                             scenario.leader.gains)
        self.dropped = 0
        self.saturated = 0
        self.last_k = -1
        self._sub = self.create_subscription(JointState, 'joint_states', self._on_state,
                                             STATE_QOS if clock_mode == 'lockstep' else latest_only(STATE_QOS))
        self._pub = self.create_publisher(JointState, 'joint_command', COMMAND_QOS)  # last: see clock_node start-up
        self.get_logger().info(f'leader controller ready ({type(scenario.leader.trajectory).__name__} reference)')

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
        tau, clipped = saturate(self.controller.compute(step_time(k, self.period), q, qd), self.limits)
        self.saturated += clipped
        self._pub.publish(joint_state(msg.header.stamp, msg.name, effort=tau))

    def _drop(self, reason: str) -> None:
        self.dropped += 1
        self.get_logger().warning(f'dropped ({self.dropped} so far): {reason}', throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    return run_node(LeaderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
