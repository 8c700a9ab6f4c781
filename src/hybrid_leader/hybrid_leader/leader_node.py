"""Leader node: the leader arm's own tracking controller (``TrackingController``) on the graph.

    python -m hybrid_leader.leader_node --ros-args -r __ns:=/leader -p scenario_file:=circle_step

Parameters (read-only, validated at start-up; unknown ones are refused)
    ``scenario_file`` (string)  scenario name or path: robot, leader trajectory X_d(t) and gains
    ``clock_mode`` (string)     'lockstep' (default) or 'realtime' (act on the newest state only)
    ``joint_name_prefix``       expected joint names ``<prefix>1..6``; '' (default) = '<namespace>_joint_'
                                ('leader_joint_' at the root namespace)

Topics (relative, i.e. in the leader's namespace; specified in :mod:`hybrid_common.graph`)
    sub ``joint_states``   sensor_msgs/JointState of the leader plant, stamped t_k
    pub ``joint_command``  sensor_msgs/JointState: ``effort`` = τ_l [N m] for the state t_k, clipped to
                           the robot's torque limits (as the headless loop does), ``header.stamp`` = t_k,
                           ``name`` = the arm's joint names, in order
    pub ``controller_loop_timing``  realtime only: std_msgs/Float64MultiArray, per answered state its step, the
                           time since the previous one and the callback's compute time
                           (:mod:`hybrid_common.loop_timing`), about once a second

The controller tracks X_d(t_k) with t_k = k T taken from the state's stamp (k exact, see
:mod:`hybrid_common.stamps`). Every state is answered once, in stamp order; a state that is not newer
than the last one answered, more than 10 periods ahead of the newest accepted one, or malformed
(see ``hybrid_common.validation``; reordered joint names are reordered) is dropped and counted per reason
(``dropped``, ``dropped_by_reason``). ``saturated`` counts the steps in which a joint torque was clipped.

Configuration: :func:`hybrid_leader.tracking.load_leader_setup` (built on :mod:`arm_sim.world`); no
dependency on the follower package.
"""

from __future__ import annotations

import time

from arm_sim.model import ArmModel
from arm_sim.plant import saturate
from arm_sim.robot_config import graph_joint_names
from hybrid_common.conversions import JointStateWriter
from hybrid_common.graph import CONTROLLER, CONTROLLER_LOOP_TIMING, JOINT_COMMAND, JOINT_STATES
from hybrid_common.inputs import CountsDrops, DropCounter, StateInput
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import declare_graph_node, require
from hybrid_common.stamps import period_ns, step_time
from hybrid_common.validation import all_finite
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hybrid_leader.tracking import LeaderSetup, TrackingController, load_leader_setup


class LeaderNode(CountsDrops, FlushesLoopTiming, Node):
    """Answers every leader state t_k with the tracking torque for X_d(t_k)."""

    def __init__(self, scenario: LeaderSetup | None = None, node_name: str = 'leader_controller', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        scenario_file, clock_mode, prefix, arm = declare_graph_node(self, 'leader')
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_leader_setup(scenario_file)
        self.joint_names = graph_joint_names(scenario.robot, prefix, arm)
        self.period = scenario.control_period
        self.limits = scenario.robot.torque_limits
        self.controller = TrackingController(ArmModel(scenario.robot), scenario.trajectory, scenario.gains)
        self._drops = DropCounter(self.get_logger())
        self._states = StateInput(period_ns(self.period), clock_mode == 'realtime', self.joint_names, self._drops)
        self.saturated = 0
        self._sub = self.create_subscription(
            JOINT_STATES.msg_type,
            JOINT_STATES.name,
            self._on_state,
            JOINT_STATES.reader_profile(CONTROLLER, clock_mode),
        )
        self._timing = (
            LoopTimingPublisher(self, CONTROLLER_FIELDS, CONTROLLER_LOOP_TIMING) if clock_mode == 'realtime' else None
        )
        self._command = JointStateWriter(self.joint_names)
        # created last: a matched command publisher is what the clock_node start-up takes as 'controller up'
        self._pub = self.create_publisher(JOINT_COMMAND.msg_type, JOINT_COMMAND.name, JOINT_COMMAND.profile)
        reference = getattr(scenario.trajectory, 'trajectory', scenario.trajectory)  # inside BaseFrameTrajectory
        self.get_logger().info(f'leader controller ready ({type(reference).__name__} reference)')

    @property
    def last_k(self) -> int:
        """The last state answered (-1 before the first)."""
        return self._states.last_k

    def _on_state(self, msg: JointState) -> None:
        start_ns = time.monotonic_ns()
        state = self._states.accept(msg)
        if state is None:
            return
        k, q, qd = state
        tau, clipped = saturate(self.controller.compute(step_time(k, self.period), q, qd), self.limits)
        self.saturated += clipped
        if not all_finite(tau):
            self._drops('non_finite', f'step {k}: the tracking law gave a non-finite torque; no command')
            return
        self._pub.publish(self._command.fill(msg.header.stamp, effort=tau))
        if self._timing is not None:
            self._timing.answered(k, start_ns)


def main(args: list[str] | None = None) -> int:
    return run_node(LeaderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
