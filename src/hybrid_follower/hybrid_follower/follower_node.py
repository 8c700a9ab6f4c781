"""Follower node: the hybrid force/motion synchronization controller (or a comparison law) on the graph.

    python -m hybrid_follower.follower_node --ros-args -p scenario_file:=circle_step

Lifecycle (:mod:`hybrid_common.lifecycle`)
    A managed node, as ros2_control's controllers are: ``ros2 lifecycle set /follower/controller
    configure | activate | deactivate | cleanup | shutdown`` (``controller``: its name in a graph run,
    ``hybrid_bringup.graph_runner``; started by hand it is ``follower_controller`` unless remapped).
    Configure loads the scenario, builds the law with its safety layer and creates the topics below;
    active commands the plant; inactive commands nothing: in realtime the plant's command watchdog holds
    the arm and the inputs are ignored (activation starts from the newest state); in lockstep the inputs
    are still buffered, so the graph waits (until the coordinator's ``step_timeout_s``) and activation
    resumes at the pending step. Cleanup removes the topics and forgets the law's state, the override
    and the tare. ``autostart`` (default true) configures and activates on start-up, so a plain start
    runs at once.

Services (``std_srvs/srv/Trigger``; :mod:`hybrid_follower.follower_services`)
    ``~/clear_target`` (clear the target_wrench override), ``~/tare_sensor`` (the newest wrench reading
    becomes the offset subtracted from later ones; when that is right: :mod:`hybrid_follower.operator_inputs`),
    ``~/reset_integrators`` (the laws' integrators, compliant references and Euler continuity).

Parameters (:mod:`hybrid_follower.follower_parameters`; every one with its descriptor: ``docs/parameters.md``)
    ``autostart`` (bool)             configure and activate on start-up (default true)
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
    ``sensor_delay_steps`` (integer) the wrench's transport delay n, 0..50 steps; -1 (default) = the
                                     scenario's ``sensor.delay_steps``. Must equal the wall sensor node's
                                     ``delay_steps`` (a graph run leaves both at -1): the reading stamped
                                     t_{k-n} is step k's, steps 0..n-1 get a zero wrench (as the headless
                                     sensor's delay line). With a mismatch the pairing is wrong: a larger
                                     sensor delay stalls lockstep (the coordinator's ``step_timeout_s``)
                                     and leaves realtime's wrench stale; a smaller one makes the law see
                                     older readings than the sensor sends.
    watchdogs and guards (:mod:`hybrid_follower.safety`; numbers, integers accepted for doubles):
    ``leader_stale_periods`` (3), ``wrench_stale_periods`` (3), ``state_stale_periods`` (3),
    ``max_lead_periods`` (10), ``min_singular_value`` (1e-3), ``euler_guard_cos`` (0.02),
    ``force_release_ratio`` (0.8), ``hold_stiffness`` (100 /s²), ``hold_damping`` (20 /s); each bounded
    one carries its IntegerRange / FloatingPointRange
    changeable at run time (validated on set; an invalid set is rejected as a whole, with a reason):
    ``selection_force`` (int[6])     diagonal of S_f, each 0 or 1 (S_p = I - S_f); default: scenario
                                     (set at configure). No effect in pure position mode (``controller: position``).
    ``K_pp``, ``K_pd``, ``K_fp``, ``K_fd`` (double[6], integers accepted and stored as doubles)  gains
                                     (4.31, 4.32), each > 0; default: scenario (set at configure)
    ``max_contact_force`` (double, N) back off above this measured |F| (default 100)
    ``target_timeout_s`` (double, s) a target_wrench override expires this long after its last message
                                     (default 1; 0 = never)

Topics (:mod:`hybrid_common.graph`; absolute, from the namespace parameters)
    sub ``/<leader>/joint_states``      sensor_msgs/JointState: q_l, q̇_l
    sub ``/<leader>/joint_state_full``  trajectory_msgs/JointTrajectory: q̈_l (measured mode only)
    sub ``/<follower>/joint_states``    sensor_msgs/JointState: q, q̇
    sub ``/<follower>/wrench``          geometry_msgs/WrenchStamped: wrist sensor reading (wrench on the
                                        sensor, sensor frame; ``frame_id`` must be the scenario's sensor
                                        frame); converted to the world frame by the controller
    sub ``/<follower>/target_wrench``   geometry_msgs/WrenchStamped, world frame: while set, its force part
                                        replaces the force part of F_d(t) (the moment part stays F_d's)
                                        until ``target_timeout_s`` after its last message; a message whose
                                        force is all NaN clears the override, as ``~/clear_target`` does
                                        (its stamp is not checked: an operator tool may send 0); a
                                        rejected one (frame, non-finite) shows on ``/diagnostics``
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
    ``<follower namespace>/<node name>`` ('/follower/controller' in a graph run), ``hardware_id`` = the
    follower namespace ('follower'), ``level`` ERROR in mode fault, WARN in mode safe or with any
    flag, else OK; ``message`` = the mode and the step's flags ('safe: leader_stale'); ``values`` =
    KeyValue pairs (keys and formats: :mod:`hybrid_follower.status`): ``step``, ``mode`` (hybrid,
    override, position, fault, safe), ``flags`` (the step's flags by name, ', '-separated),
    ``dropped``, ``dropped_<reason>`` for each reason of ``hybrid_common.validation.DROP_REASONS``,
    ``<flag>_steps`` for each flag of ``hybrid_follower.safety.FLAGS`` (``saturated_steps`` = steps
    with a clipped torque), ``leader_age_s`` and ``wrench_age_s`` (t_k minus the stamp of the newest
    sample of that input, the wrench's including the sensor delay n T; ``nan`` before the first),
    ``last_drop_reason``, ``last_drop_topic`` and ``last_drop_detail`` (the newest dropped message: why, from
    where, what was wrong). Published when mode, flags or a counter differ from the last report published, at
    least once a second (the newest report with the current counters; before the first step only once a message
    was dropped), at every own-state watchdog report (realtime: mode fault, flag ``state_stale``, about the last
    computed step) and once on shutdown, so a bag holds the final counters. The header stamp is t_k of the step
    reported. Counters count from configure.

Synchronisation (lockstep; :mod:`hybrid_follower.input_sync`)
    Inputs are buffered by step index k (stamps are exact, :mod:`hybrid_common.stamps`). Step k is computed once
    the node holds the leader state t_k (+ the leader acceleration t_k in measured mode), the follower state t_k
    and the wrench t_k (with a sensor delay of n steps: the wrench stamped t_{k-n}, zeros for k < n); steps are
    computed once each, in increasing order, with the same functions in the same order as
    ``HeadlessSimulation.run`` (observer, F_d(t_k), the wrench's age t_k - its stamp to a law with
    ``observe_wrench_age``, controller, saturate), so the commands are bit-identical to the headless loop. A
    message that is malformed (wrong length, non-finite, unknown joint names, wrong frame, off-grid stamp),
    older than the last computed step, too far in the future or pushed out of a full buffer is dropped and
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

Code: the interface profile (subscriptions, command publisher) is :mod:`hybrid_follower.follower_topics`,
the services :mod:`hybrid_follower.follower_services`; this node holds the lifecycle, the inputs'
hand-over to the synchroniser and the control step. Length: over 400 lines, of which about 140 are this
description of the node's ROS interface, kept with the node on purpose.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
from arm_sim.model import ArmModel
from arm_sim.robot_config import graph_joint_names, robot_joint_names
from hybrid_common.graph import CONTROLLER_LOOP_TIMING
from hybrid_common.inputs import CountsDrops, DropCounter
from hybrid_common.lifecycle import ManagedNode
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import require
from hybrid_common.stamps import step_time
from hybrid_common.validation import MessageError
from rclpy.parameter import Parameter
from wall_sensor.sensor_node import SCENARIO_DELAY

from hybrid_follower.follower_parameters import (
    CONTROL_NAMES,
    TARGET_TIMEOUT,
    config_from_parameters,
    declare_follower_parameters,
    on_set_parameters,
    resolve_control_parameters,
    safety_update,
)
from hybrid_follower.follower_services import FollowerServices
from hybrid_follower.follower_setup import FollowerSetup, load_follower_setup
from hybrid_follower.follower_topics import FollowerTopics
from hybrid_follower.hybrid import HybridController, LeaderObserver
from hybrid_follower.input_sync import InputSynchroniser, StallGaps, StepInputs
from hybrid_follower.operator_inputs import SensorTare, TargetOverride
from hybrid_follower.ros2_control_topics import Ros2ControlTopics
from hybrid_follower.safety import FLAG, MODE_HYBRID, MODE_POSITION, SafeController, flag_names
from hybrid_follower.status_publisher import StatusPublisher

__all__ = ['FollowerNode', 'main']


class FollowerNode(CountsDrops, FlushesLoopTiming, ManagedNode):
    """Pairs leader state, follower state and wrench by stamp and publishes the hybrid torque (a managed node)."""

    def __init__(self, scenario: FollowerSetup | None = None, node_name: str = 'follower_controller', **kwargs) -> None:
        """``scenario``: an already-loaded follower setup (tests, embedding); otherwise ``scenario_file`` at configure.

        ``kwargs`` go to :class:`rclpy.lifecycle.LifecycleNode` (``context``, ``namespace``, ``parameter_overrides``).
        """
        super().__init__(node_name, **kwargs)
        self.params, target_timeout = declare_follower_parameters(self)
        self.safety = self.params.safety
        self.world_frame = self.params.world_frame
        self.realtime = self.params.realtime
        self.measured_acceleration = self.params.measured_acceleration
        self._given_scenario = scenario
        self.scenario: FollowerSetup | None = None
        self.safe: SafeController | None = None
        self._gaps: StallGaps | None = None  # configured: when a stall ends, to resynchronize
        self._sync: InputSynchroniser | None = None
        self._topics: FollowerTopics | Ros2ControlTopics | None = None
        self._status: StatusPublisher | None = None
        self._watchdog: Any = None
        self._drops = DropCounter(self.get_logger())
        self.target = TargetOverride(target_timeout)  # the target_wrench override (~/clear_target)
        self.tare = SensorTare()  # the wrist sensor's tare (~/tare_sensor)
        self.last_flags = 0
        self.add_on_set_parameters_callback(on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._trigger_services = FollowerServices(self)
        self.start()

    # --- lifecycle ------------------------------------------------------------------------------
    def configure(self) -> None:
        """Load the scenario, build the law with its safety layer and the synchroniser, create the topics."""
        scenario = self._given_scenario
        if scenario is None:
            require(bool(self.params.scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_follower_setup(self.params.scenario_file)
        resolve_control_parameters(self, scenario.follower.control)
        self._build(scenario)
        self._connect()
        self.get_logger().info(
            f'follower controller configured ({scenario.follower.control.controller}, leader q̈ '
            f'{self.params.leader_acceleration}, {self.params.clock_mode})'
        )

    def activate(self) -> None:
        """Realtime: start from the newest inputs; lockstep: compute the pending step, if its inputs are here."""
        if self.realtime:
            self._sync = self._new_synchroniser()
        else:
            self._try_compute()

    def cleanup(self) -> None:
        """Remove the topics, forget the law, the override and the tare (a partly configured node too)."""
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
            self._watchdog = None
        if self._status is not None:
            self._status.flush()
            self._status.destroy()
            self._status = None
        if self._timing is not None:
            self._timing.flush()
            self._timing.destroy()
            self._timing = None
        if self._topics is not None:
            self._topics.close()
            self._topics = None
        self.safe = self._sync = self.scenario = None
        self.target.clear()
        self.tare.clear()

    def _build(self, scenario: FollowerSetup) -> None:
        """The law with its safety layer and the input synchroniser."""
        params = self.params
        self.scenario = scenario
        self.period = scenario.control_period
        self.limits = scenario.robot.torque_limits
        self.sensor_frame = scenario.sensor_frame
        self.force_reference = scenario.follower.force_reference
        delay = params.sensor_delay_steps
        self.sensor_delay_steps = scenario.sensor_delay_steps if delay == SCENARIO_DELAY else delay
        self.follower_names = graph_joint_names(
            scenario.robot, params.follower_joint_prefix, params.follower_namespace.strip('/')
        )
        self.leader_names = graph_joint_names(
            scenario.leader_robot, params.leader_joint_prefix, params.leader_namespace.strip('/')
        )
        config = scenario.follower.control
        self.model = ArmModel(scenario.robot)
        leader_model = self.model if scenario.leader_robot is scenario.robot else ArmModel(scenario.leader_robot)
        self.observer = LeaderObserver(leader_model, scenario.leader_transform, config.min_cos_theta)
        self.safe = SafeController(
            self.model,
            config_from_parameters(self, config),
            self.observer,
            self.limits,
            self.safety,
            period=scenario.control_period,
        )
        self._drops = DropCounter(self.get_logger())
        self._sync = self._new_synchroniser()
        self.last_flags = 0
        self._gaps = StallGaps(self.safety.resync_after_periods)

    def _new_synchroniser(self) -> InputSynchroniser:
        return InputSynchroniser(
            self.period,
            self.realtime,
            self.measured_acceleration,
            self.safety,
            self._drops,
            wrench_delay_steps=self.sensor_delay_steps,
        )

    def _connect(self) -> None:
        """The interface profile's topics, the status and (realtime) the loop timing and the watchdog."""
        fns = self.params.follower_namespace
        safe = self.safe
        assert safe is not None
        idle = MODE_POSITION if safe.config.controller == 'position' else MODE_HYBRID
        self._status = StatusPublisher(
            self,
            fns,
            self.world_frame,
            self.period,
            lambda: (self._drops.by_reason, safe.flag_steps),
            last_drop=lambda: self._drops.last,
            idle_mode=idle,
        )
        if self.realtime:
            self._timing = LoopTimingPublisher(
                self, CONTROLLER_FIELDS, CONTROLLER_LOOP_TIMING, CONTROLLER_LOOP_TIMING.in_namespace(fns)
            )
            # lockstep is event-driven by stamps: no wall-clock timer may touch the law
            self._watchdog = self.create_timer(self.safety.state_stale_periods * self.period, self._on_watchdog)
        if self.params.interface_profile == 'ros2_control':
            assert self.scenario is not None  # configured
            robots = (self.scenario.robot, self.scenario.leader_robot)
            self._topics = Ros2ControlTopics(
                self,
                self,
                (fns, self.params.leader_namespace),
                (robot_joint_names(robots[0]), robot_joint_names(robots[1])),  # the URDF names, as the broadcaster
                (self.sensor_frame, ('', self.world_frame)),
                self.period,
                self.params.effort_controller,
                self.params.ft_broadcaster,
            )
        else:
            self._topics = FollowerTopics(
                self,
                self,
                (fns, self.params.leader_namespace),
                (self.follower_names, self.leader_names),
                (self.sensor_frame, ('', self.world_frame)),
                self.params.clock_mode,
                self.measured_acceleration,
                self.period,
            )
        self._topics.open()  # the command publisher last: the lockstep clock takes it as 'controller is up'

    def destroy_node(self) -> None:
        if self._status is not None:
            self._status.flush()  # the final counters reach the recorder
        super().destroy_node()

    # --- state (read by tests) ---------------------------------------------------------------
    @property
    def saturated(self) -> int:
        return self.safe.saturated if self.safe is not None else 0

    @property
    def faults(self) -> int:
        return self.safe.faults if self.safe is not None else 0

    @property
    def controller(self) -> HybridController:
        assert self.safe is not None, 'not configured'
        return self.safe.controller

    @property
    def last_k(self) -> int:
        """The last follower step computed (-1 before the first)."""
        return self._sync.last_k if self._sync is not None else -1

    @property
    def state_stale(self) -> bool:
        """Realtime: the own state is overdue (no command until the next one)."""
        return self._sync is not None and self._sync.state_stale

    @property
    def force_override(self) -> np.ndarray | None:
        """The target_wrench override of F_d's force part [N, world], None when none is set."""
        return self.target.force

    @property
    def tare_offset(self) -> np.ndarray | None:
        """The wrist sensor's tare offset (sensor frame), None when not tared."""
        return self.tare.offset

    # --- parameters -----------------------------------------------------------------------------
    def _after_set_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == TARGET_TIMEOUT:
                self.target.timeout_s = float(p.value)
                self.get_logger().info(f'{TARGET_TIMEOUT} = {p.value}')
        update = safety_update(params)
        if update:
            self.safety = replace(self.safety, **update)
            if self.safe is not None:
                self.safe.params = self.safety
            self.get_logger().info('safety updated: ' + ', '.join(f'{k}={v}' for k, v in update.items()))
        if self.safe is None or not any(p.name in CONTROL_NAMES for p in params):
            return
        self.safe.set_config(config_from_parameters(self, self.safe.config))
        self.get_logger().info(
            'controller updated: ' + ', '.join(f'{p.name}={list(p.value)}' for p in params if p.name in CONTROL_NAMES)
        )

    # --- inputs (from the interface profile, FollowerTopics) -------------------------------------
    def _ignored(self) -> bool:
        """Realtime and inactive: inputs are ignored (activation starts from the newest ones)."""
        return self.realtime and not self.active

    def accept_leader_state(self, k: int, q: np.ndarray, qd: np.ndarray, now_ns: int) -> None:
        if self._ignored():
            return
        assert self._sync is not None  # configured: the profile's subscriptions exist
        self._sync.add_leader_state(k, q, qd, now_ns)
        self._try_compute()

    def accept_leader_acceleration(self, k: int, qdd: np.ndarray, now_ns: int) -> None:
        if self._ignored():
            return
        assert self._sync is not None
        self._sync.add_leader_acceleration(k, qdd, now_ns)
        self._try_compute()

    def accept_follower_state(self, k: int, q: np.ndarray, qd: np.ndarray, now_ns: int) -> None:
        if self._ignored():
            return
        assert self._sync is not None
        if self._sync.add_follower_state(k, q, qd, now_ns):
            self.get_logger().info(f'follower state fresh again at step {k}')
        self._try_compute()

    def accept_wrench(self, k: int, wrench: np.ndarray, now_ns: int) -> None:
        if self._ignored():
            return
        assert self._sync is not None
        self._sync.add_wrench(k, self.tare.apply(wrench), now_ns)
        self._try_compute()

    def accept_target(self, force: np.ndarray | None) -> None:
        if force is None:
            self.target.clear()
            self.get_logger().info('target_wrench cleared: F_d from the scenario again')
        else:
            self.target.set(force, time.monotonic())
            text = f'target_wrench: F_d force part = {force.tolist()} N (world)'
            self.get_logger().info(text, throttle_duration_sec=1.0)

    def reject(self, exc: MessageError, topic: str) -> None:
        self._drops.exc(exc, topic)

    # --- watchdog (realtime) --------------------------------------------------------------------
    def _on_watchdog(self) -> None:
        if not self.active or self._sync is None or self._status is None or self.safe is None:
            return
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
        if not self.active:
            return
        sync = self._sync
        assert sync is not None
        now = time.monotonic_ns()
        while True:
            start_ns = time.monotonic_ns()
            step = sync.next_step(now)
            if step is None:
                return
            self._compute(step, start_ns)

    def _resynchronize_after_a_gap(self, step: StepInputs) -> None:
        """A stall (:class:`~hybrid_follower.input_sync.StallGaps`: a jump in the steps computed or in the leader
        data paired with them) starts the safety layer's resynchronization."""
        assert self.safe is not None and self._gaps is not None  # configured
        gap = self._gaps.observe(step.k, step.leader_k)
        if gap is not None:
            self.safe.resynchronize()
            self.get_logger().warning(
                f'{gap.what} {gap.before} -> {gap.now} at step {gap.k}: resynchronizing with the leader over '
                f'{self.safety.resync_time_s} s'
            )

    def _compute(self, step: StepInputs, start_ns: int) -> None:
        safe, topics, status, sync = self.safe, self._topics, self._status, self._sync
        assert safe is not None and topics is not None and status is not None and sync is not None
        k = step.k
        self._resynchronize_after_a_gap(step)
        t = step_time(k, self.period)
        f_d = self.force_reference.wrench(t)
        target = self.target
        if target.force is not None and target.expire(start_ns * 1e-9):
            self.get_logger().info(f'target_wrench expired (none for {target.timeout_s} s): F_d from the scenario')
        override = target.force
        if override is not None:
            f_d[:3] = override
        out = safe.step(
            step.q,
            step.qd,
            step.leader,
            step.wrench,
            f_d,
            override=override is not None,
            wrench_age_s=step.wrench_age_s,
        )
        if out.torque is not None:
            topics.publish_command(k, self.period, out.torque)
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
        status.step(k, out, sync.age('leader', k), sync.age('wrench', k))


def main(args: list[str] | None = None) -> int:
    return run_node(FollowerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
