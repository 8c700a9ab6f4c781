"""Leader node: the leader arm's own tracking controller (``TrackingController``) on the graph.

    python -m hybrid_leader.leader_node --ros-args -r __ns:=/leader -p scenario_file:=circle_step

Lifecycle (:mod:`hybrid_common.lifecycle`)
    A managed node, as ros2_control's controllers are (``ros2 lifecycle set /leader/controller ...`` in
    a graph run; ``leader_controller`` started by hand): configure loads the scenario, builds the
    tracking law and creates the topics below; active answers the states; inactive answers none
    (realtime: the plant's command watchdog holds the arm; lockstep: the newest unanswered state is kept
    and answered on activation, so the graph waits, until the coordinator's ``step_timeout_s``); cleanup
    removes the topics.

Parameters (read-only, validated at start-up; unknown ones are refused; ``docs/parameters.md``)
    ``autostart`` (bool)        configure and activate on start-up (default true)
    ``scenario_file`` (string)  scenario name or path: robot, leader trajectory X_d(t) and gains
    ``clock_mode`` (string)     'lockstep' (default) or 'realtime' (act on the newest state only)
    ``joint_name_prefix``       expected joint names ``<prefix>1..6``; '' (default) = '<namespace>_joint_'
                                ('leader_joint_' at the root namespace)
    ``reference_pause_after_periods`` (int)  realtime: a gap of more than this many periods between two
                                answered states (the plant held the arm: a stall) pauses X_d(t) for the
                                gap, so the reference resumes where the arm was held
                                (:mod:`hybrid_leader.reference_clock`); default 10 = the plant's
                                ``command_timeout_periods``; 0 never pauses

Topics (relative, i.e. in the leader's namespace; specified in :mod:`hybrid_common.graph`)
    sub ``joint_states``   sensor_msgs/JointState of the leader plant, stamped t_k
    pub ``joint_command``  sensor_msgs/JointState: ``effort`` = τ_l [N m] for the state t_k, clipped to
                           the robot's torque limits (as the headless loop does), ``header.stamp`` = t_k,
                           ``name`` = the arm's joint names, in order
    pub ``controller_loop_timing``  realtime only: std_msgs/Float64MultiArray, per answered state its step, the
                           time since the previous one and the callback's compute time
                           (:mod:`hybrid_common.loop_timing`), about once a second

The controller tracks X_d(t_k) with t_k = k T taken from the state's stamp (k exact, see
:mod:`hybrid_common.stamps`); realtime, less the gaps it paused for (``reference_pause_after_periods``,
counted in ``reference_pauses``). Every state is answered once, in stamp order; a state that is not newer
than the last one answered, more than 10 periods ahead of the newest accepted one, or malformed
(see ``hybrid_common.validation``; reordered joint names are reordered) is dropped and counted per reason
(``dropped``, ``dropped_by_reason``). ``saturated`` counts the steps in which a joint torque was clipped.

Configuration: :func:`hybrid_leader.tracking.load_leader_setup` (built on :mod:`arm_sim.world`); no
dependency on the follower package.
"""

from __future__ import annotations

import time
from typing import Any

from arm_sim.model import ArmModel
from arm_sim.plant import saturate
from arm_sim.robot_config import graph_joint_names, robot_joint_names
from hybrid_common.conversions import JointStateWriter
from hybrid_common.graph import CONTROLLER, CONTROLLER_LOOP_TIMING, JOINT_COMMAND, JOINT_STATES
from hybrid_common.inputs import CountsDrops, DropCounter, StateInput
from hybrid_common.lifecycle import ManagedNode
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import declare, declare_graph_node, require
from hybrid_common.ros2_control import (
    DEFAULT_EFFORT_CONTROLLER,
    INTERFACE_PROFILES,
    JOINT_STATES_TOPIC,
    ROS2_CONTROL_QOS,
    StepCounter,
    broadcast_vectors,
    commands_topic,
)
from hybrid_common.stamps import period_ns, stamp_to_ns
from hybrid_common.validation import MessageError, all_finite
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hybrid_leader.reference_clock import DEFAULT_PAUSE_AFTER_PERIODS, ReferenceClock
from hybrid_leader.tracking import LeaderSetup, TrackingController, load_leader_setup


class LeaderNode(CountsDrops, FlushesLoopTiming, ManagedNode):
    """Answers every leader state t_k with the tracking torque for X_d(t_k) (a managed node)."""

    def __init__(self, scenario: LeaderSetup | None = None, node_name: str = 'leader_controller', **kwargs) -> None:
        """``scenario``: an already-loaded leader setup (tests, embedding); otherwise ``scenario_file`` at configure.

        ``kwargs`` go to :class:`rclpy.lifecycle.LifecycleNode` (``context``, ``namespace``, ``parameter_overrides``).
        """
        super().__init__(node_name, **kwargs)
        self.interface_profile = declare(
            self,
            'interface_profile',
            'native',
            "'native' (joint_states / joint_command) or 'ros2_control' (joint_states as joint_state_broadcaster, "
            '<effort_controller>/commands; realtime only)',
        )
        self.effort_controller = declare(
            self, 'effort_controller', DEFAULT_EFFORT_CONTROLLER, 'ros2_control: the JointGroupEffortController name'
        )
        self.scenario_file, self.clock_mode, self.prefix, self.arm = declare_graph_node(self, 'leader')
        self.reference_pause_after_periods = declare(
            self,
            'reference_pause_after_periods',
            DEFAULT_PAUSE_AFTER_PERIODS,
            'realtime: a gap of more than this many periods between answered states (the plant held the arm) '
            'pauses X_d(t) for the gap; 0 never pauses',
            value_range=(0, 1_000_000),
        )
        require(
            self.interface_profile in INTERFACE_PROFILES,
            'interface_profile',
            f'expected one of {list(INTERFACE_PROFILES)}, got {self.interface_profile!r}',
        )
        require(
            self.interface_profile == 'native' or self.clock_mode == 'realtime',
            'interface_profile',
            "'ros2_control' needs clock_mode 'realtime'",
        )
        self._given_scenario = scenario
        self.controller: TrackingController | None = None
        self._drops = DropCounter(self.get_logger())
        self._states: StateInput | None = None
        self._reference_clock: ReferenceClock | None = None
        self._sub: Any = None
        self._pub: Any = None
        self._pending: JointState | None = None  # lockstep, inactive: the newest state not answered yet
        self.saturated = 0
        self.start()

    # --- lifecycle ------------------------------------------------------------------------------
    def configure(self) -> None:
        """Load the scenario, build the tracking law, create the topics (the command publisher last)."""
        scenario = self._given_scenario
        if scenario is None:
            require(bool(self.scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_leader_setup(self.scenario_file)
        realtime = self.clock_mode == 'realtime'
        self.joint_names = graph_joint_names(scenario.robot, self.prefix, self.arm)
        self.period = scenario.control_period
        self.limits = scenario.robot.torque_limits
        self.controller = TrackingController(ArmModel(scenario.robot), scenario.trajectory, scenario.gains)
        self._drops = DropCounter(self.get_logger())
        self._states = StateInput(period_ns(self.period), realtime, self.joint_names, self._drops)
        pause_after = self.reference_pause_after_periods if realtime else 0  # lockstep answers every state
        self._reference_clock = ReferenceClock(self.period, pause_after)
        self.saturated = 0
        self._timing = LoopTimingPublisher(self, CONTROLLER_FIELDS, CONTROLLER_LOOP_TIMING) if realtime else None
        if self.interface_profile == 'ros2_control':
            self._connect_ros2_control(robot_joint_names(scenario.robot))
        else:
            self._sub = self.create_subscription(
                JOINT_STATES.msg_type,
                JOINT_STATES.name,
                self._on_state,
                JOINT_STATES.reader_profile(CONTROLLER, self.clock_mode),
            )
            self._command = JointStateWriter(self.joint_names)
            # created last: a matched command publisher is what the clock_node start-up takes as 'controller up'
            self._pub = self.create_lifecycle_publisher(
                JOINT_COMMAND.msg_type, JOINT_COMMAND.name, JOINT_COMMAND.profile
            )
        reference = getattr(scenario.trajectory, 'trajectory', scenario.trajectory)  # inside BaseFrameTrajectory
        self.get_logger().info(f'leader controller configured ({type(reference).__name__} reference)')

    def activate(self) -> None:
        """Lockstep: answer the state that arrived while inactive."""
        pending, self._pending = self._pending, None
        if pending is not None:
            self._on_state(pending)

    def cleanup(self) -> None:
        """Remove the topics and the law (a partly configured node too)."""
        if self._timing is not None:
            self._timing.flush()
            self._timing.destroy()
            self._timing = None
        if self._sub is not None:
            self.destroy_subscription(self._sub)
            self._sub = None
        if self._pub is not None:
            self.destroy_lifecycle_publisher(self._pub)
            self._pub = None
        self.controller = self._states = self._pending = self._reference_clock = None

    @property
    def reference_pauses(self) -> int:
        """The gaps X_d was paused for (realtime stalls)."""
        return self._reference_clock.pauses if self._reference_clock is not None else 0

    def _reference_time(self, k: int) -> float:
        """The time X_d is sampled at for the state of step ``k``."""
        clock = self._reference_clock
        assert clock is not None  # configured
        last_k, pauses = clock.last_k, clock.pauses
        t = clock.time(k)
        if clock.pauses != pauses:
            self.get_logger().warning(
                f'no state answered from step {last_k} to {k}: the plant held the arm; X_d(t) paused '
                f'for the gap ({k - last_k - 1} periods)'
            )
        return t

    @property
    def last_k(self) -> int:
        """The last state answered (-1 before the first)."""
        return self._states.last_k if self._states is not None else -1

    # --- input and output -----------------------------------------------------------------------
    def _on_state(self, msg: JointState) -> None:
        if not self.active:
            if self.clock_mode == 'lockstep':
                self._pending = msg
            return
        start_ns = time.monotonic_ns()
        states, controller = self._states, self.controller
        assert states is not None and controller is not None  # configured: the subscription exists
        state = states.accept(msg)
        if state is None:
            return
        k, q, qd = state
        tau, clipped = saturate(controller.compute(self._reference_time(k), q, qd), self.limits)
        self.saturated += clipped
        if not all_finite(tau):
            self._drops('non_finite', f'step {k}: the tracking law gave a non-finite torque; no command')
            return
        self._publish_command(msg, tau, k, start_ns)

    def _publish_command(self, state: JointState, tau: Any, k: int, start_ns: int) -> None:
        """τ_l for the state (stamp and joint order of the state's answer, :data:`JOINT_COMMAND`)."""
        self._pub.publish(self._command.fill(state.header.stamp, effort=tau))
        if self._timing is not None:
            self._timing.answered(k, start_ns)

    # --- the ros2_control profile (hybrid_common.ros2_control) ----------------------------------
    def _connect_ros2_control(self, joint_names: list[str]) -> None:
        """joint_states as joint_state_broadcaster publishes them; efforts to ``<effort_controller>/commands``."""
        self._broadcast_names = joint_names
        self._broadcast_steps = StepCounter(period_ns(self.period))
        self._sub = self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_broadcast, ROS2_CONTROL_QOS)
        self._pub = self.create_lifecycle_publisher(
            Float64MultiArray, commands_topic(self.effort_controller), ROS2_CONTROL_QOS
        )
        self._command_array = Float64MultiArray()

    def _on_broadcast(self, msg: JointState) -> None:
        if not self.active:
            return
        start_ns = time.monotonic_ns()
        controller = self.controller
        assert controller is not None  # configured: the subscription exists
        try:
            k = self._broadcast_steps(stamp_to_ns(msg.header.stamp), 'joint_states')
            fields = broadcast_vectors(
                msg.name, {'position': msg.position, 'velocity': msg.velocity}, self._broadcast_names, 'joint_states'
            )
        except MessageError as exc:
            self._drops(exc.reason, str(exc))
            return
        tau, clipped = saturate(
            controller.compute(self._reference_time(k), fields['position'], fields['velocity']), self.limits
        )
        self.saturated += clipped
        if not all_finite(tau):
            self._drops('non_finite', f'step {k}: the tracking law gave a non-finite torque; no command')
            return
        self._command_array.data = [float(v) for v in tau]
        self._pub.publish(self._command_array)
        if self._timing is not None:
            self._timing.answered(k, start_ns)


def main(args: list[str] | None = None) -> int:
    return run_node(LeaderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
