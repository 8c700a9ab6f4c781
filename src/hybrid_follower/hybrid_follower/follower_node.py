"""Follower node: the hybrid force/motion synchronization controller (or a comparison law) on the graph.

    python -m hybrid_follower.follower_node --ros-args -p scenario_file:=circle_step

Parameters (:mod:`hybrid_follower.follower_parameters`)
    read-only, validated at start-up (a bad or unknown one is named; the node refuses to start):
    ``scenario_file`` (string)       scenario name or path (robot, gains, S_f, F_d(t), sensor frame, ...)
    ``follower_namespace`` (string)  default 'follower'
    ``leader_namespace`` (string)    default 'leader'
    ``follower_joint_prefix``, ``leader_joint_prefix`` (string)  expected joint names ``<prefix>1..6``;
                                     '' (default) = '<namespace>_joint_'. Incoming joint arrays are
                                     reordered by name; unknown names are dropped.
    ``leader_acceleration`` (string) 'measured' (default): q̈_l from ``/<leader>/joint_state_full``
                                     (the leader plant's measured acceleration, as the headless loop
                                     uses it); 'estimated': backward difference of the leader's
                                     ``joint_states`` velocities, (q̇_l,k - q̇_l,k-1) / T, zero for the
                                     first state. 'estimated' is what a follower without access to the
                                     leader's accelerometer would do; it is *not* bit-comparable with
                                     the headless loop (which uses the measured q̈_l).
    ``clock_mode`` (string)          'lockstep' (default): inputs are paired by exact stamp;
                                     'realtime': each follower state with its wrench (same stamp) is
                                     paired with the newest complete leader data (the two plants'
                                     step counters are independent in realtime)
    ``world_frame`` (string)         frame_id accepted on ``target_wrench`` (default 'world'; '' also)
                                     and written on the status topics
    watchdogs and guards (:mod:`hybrid_follower.safety`; numbers, integers accepted for doubles):
    ``leader_stale_periods`` (3), ``wrench_stale_periods`` (3), ``state_stale_periods`` (3),
    ``max_lead_periods`` (10), ``min_singular_value`` (1e-3), ``euler_guard_cos`` (0.02),
    ``force_release_ratio`` (0.8), ``hold_stiffness`` (100 /s²), ``hold_damping`` (20 /s)
    changeable at run time (validated on set; an invalid set is rejected as a whole, with a reason):
    ``selection_force`` (int[6])     diagonal of S_f, each 0 or 1 (S_p = I - S_f); default: scenario.
                                     No effect in pure position mode (``controller: position``).
    ``K_pp``, ``K_pd``, ``K_fp``, ``K_fd`` (double[6], integers accepted)  gains (4.31, 4.32), each > 0;
                                     default: scenario
    ``max_contact_force`` (double, N) back off above this measured |F| (default 100)

Topics (:mod:`hybrid_common.graph`; absolute, from the namespace parameters)
    sub ``/<leader>/joint_states``      sensor_msgs/JointState: q_l, q̇_l
    sub ``/<leader>/joint_state_full``  trajectory_msgs/JointTrajectory: q̈_l (measured mode only)
    sub ``/<follower>/joint_states``    sensor_msgs/JointState: q, q̇
    sub ``/<follower>/wrench``          geometry_msgs/WrenchStamped: wrist sensor reading (wrench on the
                                        sensor, sensor frame; ``frame_id`` must be the scenario's sensor
                                        frame); converted to the world frame by the controller
    sub ``/<follower>/target_wrench``   geometry_msgs/WrenchStamped, world frame: while set, its force part
                                        replaces the force part of F_d(t) (the moment part stays F_d's);
                                        a message whose force is all NaN clears the override (its stamp
                                        is not checked: an operator tool may send 0)
    pub ``/<follower>/joint_command``   sensor_msgs/JointState: ``effort`` = τ (clipped to the robot's torque
                                        limits; never NaN), ``header.stamp`` = t_k of the follower state it
                                        answers, ``name`` = the follower's joint names in order
    pub ``/<follower>/controller_loop_timing``  realtime only: std_msgs/Float64MultiArray, per command its
                                        step, the time since the previous command's computation started
                                        and the computation time (inputs to publication), about once a
                                        second (:mod:`hybrid_common.loop_timing`)

Status (:mod:`hybrid_follower.status_publisher`)
    One message on each of these per computed step, after its command; ``header.stamp`` = t_k of
    the step, ``header.frame_id`` = ``world_frame`` (the world = follower base frame):

    ``/<follower>/force``           geometry_msgs/WrenchStamped: F, the measured wrench the end-effector
                                    applies to the environment (force N, torque N m)
    ``/<follower>/force_desired``   geometry_msgs/WrenchStamped: F_d used in the step (the scenario's
                                    F_d(t_k), or with the target_wrench force part, the held value
                                    while the leader is stale, or reduced by the force limit)
    ``/<follower>/force_error``     geometry_msgs/WrenchStamped: F_e = F_d - F (4.22)
    ``/<follower>/pose_error``      geometry_msgs/TwistStamped used as a 6-vector: X_e = X_l - X (4.21);
                                    ``linear`` = position error [m], ``angular`` x, y, z = the Euler-angle
                                    errors φ, θ, ψ [rad] of R = Rz(φ) Ry(θ) Rx(ψ), wrapped to (-π, π]
                                    (not a rotation vector)
    ``/<follower>/velocity_error``  geometry_msgs/TwistStamped: Ẋ_e = Ẋ_l - Ẋ (4.23); ``linear`` =
                                    velocity error [m/s], ``angular`` = Euler-rate errors φ̇, θ̇, ψ̇
                                    [rad/s] (not an angular velocity ω = B(Θ) Θ̇)

    NaN marks what was not evaluated: X_e, Ẋ_e, F and F_e are all NaN when the law was not run (joint
    hold: no synchronized leader pose yet, Euler singularity, non-finite output; mode 'fault'); F
    and F_e are NaN when F is unknown (stale wrench). F_d is always the finite value used.

    ``/diagnostics``  diagnostic_msgs/DiagnosticArray, one ``DiagnosticStatus`` per message: ``name`` =
    ``<follower namespace>/<node name>`` ('/follower/follower_controller'), ``hardware_id`` = the
    follower namespace ('follower'), ``level`` ERROR in mode fault, WARN in mode safe or with any
    flag, else OK; ``message`` = the mode and the step's flags ('safe: leader_stale'); ``values`` =
    KeyValue pairs (keys and formats: :mod:`hybrid_follower.status`): ``step``, ``mode`` (hybrid,
    override, position, fault, safe), ``flags`` (the step's flags by name, ', '-separated),
    ``dropped``, ``dropped_<reason>`` for each reason of ``hybrid_common.validation.DROP_REASONS``,
    ``<flag>_steps`` for each flag of ``hybrid_follower.safety.FLAGS`` (``saturated_steps`` = steps
    with a clipped torque), ``leader_age_s`` and ``wrench_age_s`` (t_k minus the stamp of the newest
    sample of that input; ``nan`` before the first). Published when mode, flags or a counter differ
    from the last report published, at least once a second (the newest report with the current
    counters), at every own-state watchdog report (realtime: mode fault, flag ``state_stale``, about
    the last computed step) and once on shutdown, so a bag holds the final counters. The header
    stamp is t_k of the step reported.

Synchronisation (lockstep; :mod:`hybrid_follower.input_sync`)
    Inputs are buffered by step index k (stamps are exact, :mod:`hybrid_common.stamps`). Step k is
    computed once the node holds the leader state t_k (+ the leader acceleration t_k in measured
    mode), the follower state t_k and the wrench t_k; steps are computed once each, in increasing
    order, with the same functions in the same order as ``HeadlessSimulation.run`` (observer, F_d(t_k),
    controller, saturate), so the commands are bit-identical to the headless loop. A message that is
    malformed (wrong length, non-finite, unknown joint names, wrong frame, off-grid stamp), older
    than the last computed step, too far in the future or pushed out of a full buffer is dropped and
    counted per reason (``dropped_<reason>``).

Watchdogs (see the README table)
    An input is *stale* when it is older than ``<input>_stale_periods`` control periods:
    realtime: measured on the monotonic clock since the newest sample arrived; lockstep: measured in
    steps, i.e. follower states newer than the input's newest stamp by more than that many steps
    have arrived (only possible if something else advances the follower plant: in lockstep a
    missing input otherwise stalls the step, and the coordinator's ``step_timeout_s`` fails the run
    naming the plant whose command is missing). So watchdogs never fire in a healthy lockstep run,
    which stays bit-identical to headless. A step whose inputs are stale is computed with the
    fallbacks of :mod:`hybrid_follower.safety` (leader: hold; wrench: force axes in position hold);
    in lockstep the pending older steps are abandoned (``unsynchronised``) and the newest follower
    state is answered. Own state stale (realtime): no command (the plant's command watchdog
    applies), a diagnostics report with mode fault and flag ``state_stale`` every
    ``state_stale_periods``. Recovery is automatic when fresh data returns.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from arm_sim.model import ArmModel
from arm_sim.robot_config import graph_joint_names
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import JointStateWriter, wrench_vector
from hybrid_common.graph import (
    CONTROLLER,
    CONTROLLER_LOOP_TIMING,
    JOINT_COMMAND,
    JOINT_STATE_FULL,
    JOINT_STATES,
    TARGET_WRENCH,
    WRENCH,
    TopicSpec,
)
from hybrid_common.inputs import CountsDrops, DropCounter
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import require
from hybrid_common.stamps import stamp_to_ns, step_stamp, step_time
from hybrid_common.validation import MessageError, joint_vectors, target_force
from hybrid_common.validation import wrench as valid_wrench
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from hybrid_follower.follower_parameters import (
    GAIN_NAMES,
    FollowerParameters,
    config_from_parameters,
    declare_control_parameters,
    declare_follower_parameters,
    on_set_parameters,
    safety_update,
)
from hybrid_follower.follower_setup import FollowerSetup, load_follower_setup
from hybrid_follower.hybrid import HybridController, LeaderObserver
from hybrid_follower.input_sync import InputSynchroniser, StepInputs
from hybrid_follower.safety import FLAG, SafeController, flag_names
from hybrid_follower.status_publisher import StatusPublisher

__all__ = ['FollowerNode', 'main']


class FollowerNode(CountsDrops, FlushesLoopTiming, Node):
    """Pairs leader state, follower state and wrench by stamp and publishes the hybrid torque."""

    def __init__(self, scenario: FollowerSetup | None = None, node_name: str = 'follower_controller', **kwargs) -> None:
        """``scenario``: an already-loaded follower setup (tests, embedding); otherwise from ``scenario_file``.

        ``kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``, ``parameter_overrides``).
        """
        super().__init__(node_name, **kwargs)
        params = declare_follower_parameters(self)
        if scenario is None:
            require(bool(params.scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_follower_setup(params.scenario_file)
        declare_control_parameters(self, scenario.follower.control)
        self._build(scenario, params)
        self._connect(params)
        self.get_logger().info(
            f'follower controller ready ({scenario.follower.control.controller}, leader q̈ '
            f'{params.leader_acceleration}, {params.clock_mode})'
        )

    def _build(self, scenario: FollowerSetup, params: FollowerParameters) -> None:
        """The law with its safety layer and the input synchroniser."""
        self.scenario = scenario
        self.period = scenario.control_period
        self.limits = scenario.robot.torque_limits
        self.sensor_frame = scenario.sensor_frame
        self.force_reference = scenario.follower.force_reference
        self.world_frame = params.world_frame
        self.follower_names = graph_joint_names(
            scenario.robot, params.follower_joint_prefix, params.follower_namespace.strip('/')
        )
        self.leader_names = graph_joint_names(
            scenario.leader_robot, params.leader_joint_prefix, params.leader_namespace.strip('/')
        )
        self.measured_acceleration = params.measured_acceleration
        self.realtime = params.realtime
        config = scenario.follower.control
        self.model = ArmModel(scenario.robot)
        leader_model = self.model if scenario.leader_robot is scenario.robot else ArmModel(scenario.leader_robot)
        self.observer = LeaderObserver(leader_model, scenario.leader_transform, config.min_cos_theta)
        self.safety = params.safety
        self.safe = SafeController(
            self.model,
            config_from_parameters(self, config),
            self.observer,
            self.limits,
            self.safety,
            period=scenario.control_period,
        )
        self.add_on_set_parameters_callback(on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._drops = DropCounter(self.get_logger())
        self._sync = InputSynchroniser(self.period, self.realtime, self.measured_acceleration, self.safety, self._drops)
        self.force_override: np.ndarray | None = None
        self.last_flags = 0

    def _subscribe(self, spec: TopicSpec, namespace: str, callback, clock_mode: str) -> Subscription:
        return self.create_subscription(
            spec.msg_type, spec.in_namespace(namespace), callback, spec.reader_profile(CONTROLLER, clock_mode)
        )

    def _connect(self, params: FollowerParameters) -> None:
        """Subscriptions and publishers, from the graph specification."""
        fns, lns, mode = params.follower_namespace, params.leader_namespace, params.clock_mode
        self._subs = [
            self._subscribe(JOINT_STATES, lns, self._on_leader_state, mode),
            self._subscribe(JOINT_STATES, fns, self._on_follower_state, mode),
            self._subscribe(WRENCH, fns, self._on_wrench, mode),
            self._subscribe(TARGET_WRENCH, fns, self._on_target, mode),
        ]
        if self.measured_acceleration:
            self._subs.append(self._subscribe(JOINT_STATE_FULL, lns, self._on_leader_full, mode))
        self._status = StatusPublisher(
            self, fns, self.world_frame, self.period, lambda: (self._drops.by_reason, self.safe.flag_steps)
        )
        self._command = JointStateWriter(self.follower_names)  # reused message (rclpy serializes on publish)
        self._timing = (
            LoopTimingPublisher(
                self, CONTROLLER_FIELDS, CONTROLLER_LOOP_TIMING, CONTROLLER_LOOP_TIMING.in_namespace(fns)
            )
            if self.realtime
            else None
        )
        self._watchdog = None
        if self.realtime:  # lockstep is event-driven by stamps: no wall-clock timer may touch the law
            self._watchdog = self.create_timer(self.safety.state_stale_periods * self.period, self._on_watchdog)
        # Created last: the lockstep clock takes a matched command publisher as 'controller is up'.
        self._command_pub = self.create_publisher(
            JOINT_COMMAND.msg_type, JOINT_COMMAND.in_namespace(fns), JOINT_COMMAND.profile
        )

    def destroy_node(self) -> None:
        self._status.flush()  # the final counters reach the recorder
        super().destroy_node()

    # --- state (read by tests) ---------------------------------------------------------------
    @property
    def saturated(self) -> int:
        return self.safe.saturated

    @property
    def faults(self) -> int:
        return self.safe.faults

    @property
    def controller(self) -> HybridController:
        return self.safe.controller

    @property
    def last_k(self) -> int:
        """The last follower step computed (-1 before the first)."""
        return self._sync.last_k

    @property
    def state_stale(self) -> bool:
        """Realtime: the own state is overdue (no command until the next one)."""
        return self._sync.state_stale

    # --- parameters -----------------------------------------------------------------------------
    def _after_set_parameters(self, params: list[Parameter]) -> None:
        update = safety_update(params)
        if update:
            self.safety = replace(self.safety, **update)
            self.safe.params = self.safety
            self.get_logger().info('safety updated: ' + ', '.join(f'{k}={v}' for k, v in update.items()))
        if not any(p.name == 'selection_force' or p.name in GAIN_NAMES for p in params):
            return
        self.safe.set_config(config_from_parameters(self, self.safe.config))
        self.get_logger().info(
            'controller updated: ' + ', '.join(f'{p.name}={list(p.value)}' for p in params if p.name not in update)
        )

    # --- inputs ---------------------------------------------------------------------------------
    def _on_leader_state(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        try:
            k = self._sync.step_of(stamp_to_ns(msg.header.stamp), 'leader joint_states')
            q, qd = joint_vectors(
                msg.name, {'position': msg.position, 'velocity': msg.velocity}, self.leader_names, 'leader joint_states'
            ).values()
            self._sync.add_leader_state(k, q, qd, now)
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._try_compute()

    def _on_leader_full(self, msg: JointTrajectory) -> None:
        now = time.monotonic_ns()
        try:
            k = self._sync.step_of(stamp_to_ns(msg.header.stamp), 'leader joint_state_full')
            if len(msg.points) != 1:
                raise MessageError(
                    'empty' if not msg.points else 'length',
                    f'leader joint_state_full: expected exactly one point, got {len(msg.points)}',
                )
            acc = joint_vectors(
                msg.joint_names,
                {'accelerations': msg.points[0].accelerations},
                self.leader_names,
                'leader joint_state_full',
            )['accelerations']
            self._sync.add_leader_acceleration(k, acc, now)
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._try_compute()

    def _on_follower_state(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        try:
            k = self._sync.step_of(stamp_to_ns(msg.header.stamp), 'follower joint_states')
            q, qd = joint_vectors(
                msg.name,
                {'position': msg.position, 'velocity': msg.velocity},
                self.follower_names,
                'follower joint_states',
            ).values()
            recovered = self._sync.add_follower_state(k, q, qd, now)
        except MessageError as exc:
            self._drops.exc(exc)
            return
        if recovered:
            self.get_logger().info(f'follower state fresh again at step {k}')
        self._try_compute()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        now = time.monotonic_ns()
        try:
            k = self._sync.step_of(stamp_to_ns(msg.header.stamp), 'wrench')
            w = valid_wrench(wrench_vector(msg.wrench), msg.header.frame_id, self.sensor_frame)
            self._sync.add_wrench(k, w, now)
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._try_compute()

    def _on_target(self, msg: WrenchStamped) -> None:
        try:
            force = target_force(wrench_vector(msg.wrench), msg.header.frame_id, ('', self.world_frame))
        except MessageError as exc:
            self._drops.exc(exc)
            return
        if force is None:
            self.force_override = None
            self.get_logger().info('target_wrench cleared: F_d from the scenario again')
        else:
            self.force_override = force
            self.get_logger().info(f'target_wrench: F_d force part = {force.tolist()} N (world)')

    # --- watchdog (realtime) --------------------------------------------------------------------
    def _on_watchdog(self) -> None:
        was_stale = self._sync.state_stale
        if not self._sync.check_own_state(time.monotonic_ns()):
            return
        if not was_stale:
            self.get_logger().warning(
                f'follower state stale: none since step {self._sync.newest_step("state")}; no command (the plant holds)'
            )
        self.safe.flag_steps['state_stale'] += 1
        self._status.own_state_stale()

    # --- control --------------------------------------------------------------------------------
    def _try_compute(self) -> None:
        now = time.monotonic_ns()
        while True:
            start_ns = time.monotonic_ns()
            step = self._sync.next_step(now)
            if step is None:
                return
            self._compute(step, start_ns)

    def _compute(self, step: StepInputs, start_ns: int) -> None:
        k = step.k
        t = step_time(k, self.period)
        f_d = self.force_reference.wrench(t)
        if self.force_override is not None:
            f_d[:3] = self.force_override
        out = self.safe.step(step.q, step.qd, step.leader, step.wrench, f_d, override=self.force_override is not None)
        if out.torque is not None:
            self._command_pub.publish(self._command.fill(step_stamp(k, self.period), effort=out.torque))
            if self._timing is not None:
                self._timing.answered(k, start_ns)
        else:
            self.get_logger().error(
                f'step {k}: no finite command ({flag_names(out.flags)}); none published', throttle_duration_sec=1.0
            )
        if out.flags & ~FLAG['saturated'] and out.flags != self.last_flags:
            self.get_logger().warning(
                f'step {k}: {", ".join(flag_names(out.flags))} (mode {out.mode})', throttle_duration_sec=1.0
            )
        self.last_flags = out.flags
        self._status.step(k, out, self._sync.age('leader', k), self._sync.age('wrench', k))


def main(args: list[str] | None = None) -> int:
    return run_node(FollowerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
