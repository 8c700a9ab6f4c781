"""Follower node: the hybrid force/motion synchronization controller (or a comparison law) on the graph.

    python -m hybrid_follower.follower_node --ros-args -p scenario_file:=circle_step

Parameters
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

Topics (absolute, from the namespace parameters)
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
    pub ``/<follower>/status``          std_msgs/Float64MultiArray, one per computed step (plus one per
                                        ``state_stale`` watchdog period in realtime), layout
                                        :data:`STATUS_LAYOUT` (54 values):

        [0]      stamp of the step [s] (k T)
        [1:7]    X_e   = X_l - X (pose error, angles wrapped)          (4.21)
        [7:13]   Ẋ_e   = Ẋ_l - Ẋ                                       (4.23)
        [13:19]  F_e   = F_d - F                                        (4.22)
        [19:25]  F     measured wrench applied to the environment, world frame
        [25:31]  F_d   desired wrench used (world frame; after hold / force limit)
                 [1:25] are NaN where the law was not evaluated (joint hold) or F is unknown (stale wrench)
        [31]     mode: 0 hybrid (F_d from the scenario), 1 hybrid with target_wrench override,
                 2 pure position mode, 3 fault (no command published), 4 safe (a watchdog or guard
                 replaced or modified the law's command; see [43])
        [32]     dropped messages so far (all reasons)
        [33]     saturated steps so far (a joint torque was clipped)
        [34:43]  dropped messages so far per reason, in ``hybrid_common.validation.DROP_REASONS`` order:
                 length, empty, non_finite, names, stamp_off_grid, stamp_backwards, stamp_future,
                 frame, unsynchronised
        [43]     flags of this step, bit i = ``safety.FLAGS[i]``: 1 leader_stale, 2 wrench_stale,
                 4 state_stale, 8 kinematic_singularity, 16 euler_singularity, 32 force_limit,
                 64 non_finite, 128 saturated
        [44:52]  steps so far with each flag, same order ([51] = [33])
        [52]     leader age [s]: t_k minus the stamp of the newest leader sample (NaN before the first)
        [53]     wrench age [s]: likewise for the wrench

Synchronisation (lockstep)
    Inputs are buffered by step index k (stamps are exact, :mod:`hybrid_common.stamps`). Step k is
    computed once the node holds the leader state t_k (+ the leader acceleration t_k in measured
    mode), the follower state t_k and the wrench t_k; steps are computed once each, in increasing
    order, with the same functions in the same order as ``HeadlessSimulation.run`` (observer, F_d(t_k),
    controller, saturate), so the commands are bit-identical to the headless loop. A message that is
    malformed (wrong length, non-finite, unknown joint names, wrong frame, off-grid stamp), older
    than the last computed step, too far in the future or pushed out of a full buffer is dropped and
    counted per reason (status [34:43]).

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
    applies), a status with mode 3 and flag ``state_stale`` every ``state_stale_periods``.
    Recovery is automatic when fresh data returns.
"""

from __future__ import annotations

import array
import math
import time
from dataclasses import replace

import numpy as np
from arm_sim.model import ArmModel
from arm_sim.robot_config import N_JOINTS
from geometry_msgs.msg import WrenchStamped
from hybrid_common.conversions import JointStateWriter, float_array, wrench_vector
from hybrid_common.inputs import CountsDrops, DropCounter
from hybrid_common.loop_timing import CONTROLLER_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import ParameterError, declare, reject_unknown_parameters, require
from hybrid_common.qos import COMMAND_QOS, SENSOR_QOS, STATE_QOS, STATUS_QOS, TARGET_QOS, latest_only
from hybrid_common.stamps import period_ns, stamp_to_ns, step_stamp, step_time
from hybrid_common.validation import MessageError, StepReference, joint_vectors, step_of, target_force
from hybrid_common.validation import wrench as valid_wrench
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from hybrid_follower.follower_setup import FollowerSetup, load_follower_setup
from hybrid_follower.hybrid import HybridGains, LeaderObserver
from hybrid_follower.safety import (
    FLAG,
    FLAGS,
    MODE_FAULT,
    MODE_HYBRID,
    MODE_OVERRIDE,
    MODE_POSITION,
    MODE_SAFE,
    STATUS_LAYOUT,
    SafeController,
    SafetyParams,
    check_safety_parameter,
    flag_names,
    safety_params_from,
)

__all__ = ['MODE_FAULT', 'MODE_HYBRID', 'MODE_OVERRIDE', 'MODE_POSITION', 'MODE_SAFE', 'STATUS_LAYOUT',
           'FollowerNode', 'main']

GAIN_NAMES = ('K_pp', 'K_pd', 'K_fp', 'K_fd')
ACCELERATION_SOURCES = ('measured', 'estimated')
CLOCK_MODES = ('lockstep', 'realtime')
MAX_PENDING = 100  # buffered steps per input before the oldest is dropped
RUNTIME_SAFETY = ('max_contact_force',)  # safety parameters changeable at run time
SAFETY_DESCRIPTIONS = {
    'leader_stale_periods': 'Leader data older than this many control periods is stale: hold',
    'wrench_stale_periods': 'Wrench older than this many control periods is stale: force axes fall back',
    'state_stale_periods': 'Realtime: own state older than this many periods is reported (no command)',
    'max_lead_periods': "A stamp more than this many periods ahead of the current step is dropped ('stamp_future')",
    'min_singular_value': 'Kinematic guard: sigma_min(J) below this raises the Jacobian damping to its square',
    'euler_guard_cos': 'Euler guard: |cos theta| below this holds (leader) or joint-holds (follower)',
    'max_contact_force': 'Back off when the measured |F| exceeds this [N]; changeable at run time',
    'force_release_ratio': 'Back-off ends when |F| < ratio * max_contact_force',
    'hold_stiffness': 'Joint hold stiffness k_p [1/s^2] (mass-scaled)',
    'hold_damping': 'Joint hold damping k_d [1/s] (mass-scaled)',
}


def _check_selection(value) -> str | None:
    """None if ``value`` is a valid S_f diagonal, else the reason (naming the parameter)."""
    v = list(value) if isinstance(value, (list, tuple, array.array)) else [value]
    if len(v) != 6 or any(isinstance(x, bool) or x not in (0, 1) for x in v):
        return f"parameter 'selection_force': expected 6 integers each 0 or 1, got {v}"
    return None


def _check_gain(name: str, value) -> str | None:
    """None if ``value`` is a valid gain diagonal, else the reason (naming the parameter)."""
    v = list(value) if isinstance(value, (list, tuple, array.array)) else [value]
    if len(v) != 6 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0
                              for x in v):
        return f"parameter '{name}': expected 6 finite positive numbers, got {v}"
    return None


class FollowerNode(CountsDrops, FlushesLoopTiming, Node):
    """Pairs leader state, follower state and wrench by stamp and publishes the hybrid torque."""

    def __init__(self, scenario: FollowerSetup | None = None, node_name: str = 'follower_controller', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        scenario_file = declare(self, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
        fns = declare(self, 'follower_namespace', 'follower', 'Namespace of the follower plant and sensor')
        lns = declare(self, 'leader_namespace', 'leader', 'Namespace of the leader plant')
        fprefix = declare(self, 'follower_joint_prefix', '', "Follower joint names <prefix>1..6 ('' = '<ns>_joint_')")
        lprefix = declare(self, 'leader_joint_prefix', '', "Leader joint names <prefix>1..6 ('' = '<ns>_joint_')")
        acc_source = declare(self, 'leader_acceleration', 'measured',
                             "'measured' (leader joint_state_full) or 'estimated' (finite difference; not "
                             'bit-comparable with headless)')
        clock_mode = declare(self, 'clock_mode', 'lockstep', "'lockstep' (exact stamp pairing) or 'realtime'")
        self.world_frame = declare(self, 'world_frame', 'world', 'frame_id accepted on target_wrench (or empty)')
        defaults = SafetyParams()
        safety_values = {}
        for name in SafetyParams.names():
            safety_values[name] = declare(self, name, getattr(defaults, name), SAFETY_DESCRIPTIONS[name],
                                          read_only=name not in RUNTIME_SAFETY, dynamic_typing=True)
        require(acc_source in ACCELERATION_SOURCES, 'leader_acceleration',
                f'expected one of {list(ACCELERATION_SOURCES)}, got {acc_source!r}')
        require(clock_mode in CLOCK_MODES, 'clock_mode', f'expected one of {list(CLOCK_MODES)}, got {clock_mode!r}')
        require(bool(fns.strip('/')), 'follower_namespace', 'must not be empty')
        require(bool(lns.strip('/')), 'leader_namespace', 'must not be empty')
        for name, value in safety_values.items():
            reason = check_safety_parameter(name, value)
            if reason:
                raise ParameterError(reason)
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_follower_setup(scenario_file)
        self.scenario = scenario
        self.period = scenario.control_period
        self._period_ns = period_ns(self.period)
        self.limits = scenario.robot.torque_limits
        self.sensor_frame = scenario.sensor_frame
        self.force_reference = scenario.follower.force_reference
        self.measured_acceleration = acc_source == 'measured'
        self.realtime = clock_mode == 'realtime'
        self.follower_names = [f'{fprefix or fns.strip("/") + "_joint_"}{i}' for i in range(1, N_JOINTS + 1)]
        self.leader_names = [f'{lprefix or lns.strip("/") + "_joint_"}{i}' for i in range(1, N_JOINTS + 1)]

        config = scenario.follower.control
        self.declare_parameter('selection_force', [int(x) for x in config.selection_force], ParameterDescriptor(
            description='Diagonal of S_f (6 x 0|1, 1 = force-controlled axis); changeable at run time'))
        for name in GAIN_NAMES:
            # dynamic_typing: integer lists (K_pp:=[400,400,400,100,100,100]) are accepted as well as doubles.
            self.declare_parameter(name, [float(x) for x in getattr(config.gains, name)], ParameterDescriptor(
                description=f'Gain {name} (6 positive numbers, task axes x y z phi theta psi); changeable at run time',
                dynamic_typing=True))
        reason = self._validate(self.get_parameters(('selection_force',) + GAIN_NAMES))
        if reason:
            raise ParameterError(reason)
        reject_unknown_parameters(self)

        self.model = ArmModel(scenario.robot)
        self.observer = LeaderObserver(self.model, scenario.leader_transform, config.min_cos_theta)
        self.safety = safety_params_from(safety_values)
        self.safe = SafeController(self.model, self._config_from_parameters(config), self.observer, self.limits,
                                   self.safety, period=scenario.control_period)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._drops = DropCounter(self.get_logger())
        self.last_k = -1  # last follower step computed
        self._last_leader_k = -1  # leader step it used (= last_k in lockstep)
        self.force_override: np.ndarray | None = None
        self._leader: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._leader_acc: dict[int, np.ndarray] = {}
        self._follower: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._wrench: dict[int, np.ndarray] = {}
        self._previous_leader: tuple[int, np.ndarray] | None = None
        # newest accepted sample per input: step and monotonic arrival time (watchdogs)
        self._latest: dict[str, tuple[int, float] | None] = {'leader': None, 'wrench': None, 'state': None}
        self._first_state_at: float | None = None
        self._reference = StepReference(self._period_ns, self.realtime)
        self.last_status: np.ndarray | None = None
        self.last_flags = 0
        self.state_stale = False

        fns, lns = '/' + fns.strip('/'), '/' + lns.strip('/')
        state_qos = STATE_QOS if clock_mode == 'lockstep' else latest_only(STATE_QOS)
        sensor_qos = SENSOR_QOS if clock_mode == 'lockstep' else latest_only(SENSOR_QOS)
        self._subs = [
            self.create_subscription(JointState, f'{lns}/joint_states', self._on_leader_state, state_qos),
            self.create_subscription(JointState, f'{fns}/joint_states', self._on_follower_state, state_qos),
            self.create_subscription(WrenchStamped, f'{fns}/wrench', self._on_wrench, sensor_qos),
            self.create_subscription(WrenchStamped, f'{fns}/target_wrench', self._on_target, TARGET_QOS),
        ]
        if self.measured_acceleration:
            self._subs.append(self.create_subscription(
                JointTrajectory, f'{lns}/joint_state_full', self._on_leader_full, state_qos))
        self._status_pub = self.create_publisher(Float64MultiArray, f'{fns}/status', STATUS_QOS)
        self._command = JointStateWriter(self.follower_names)  # reused messages (rclpy serializes on publish)
        self._status_msg = Float64MultiArray()
        self._status_msg.layout.dim = [MultiArrayDimension(label='follower_status', size=len(STATUS_LAYOUT),
                                                           stride=len(STATUS_LAYOUT))]
        self._timing = (LoopTimingPublisher(self, CONTROLLER_FIELDS, f'{fns}/controller_loop_timing')
                        if self.realtime else None)
        self._watchdog = None
        if self.realtime:  # lockstep is event-driven by stamps: no wall-clock timer may touch it
            self._watchdog = self.create_timer(self.safety.state_stale_periods * self.period, self._on_watchdog)
        # Created last: the lockstep clock takes a matched command publisher as 'controller is up'.
        self._command_pub = self.create_publisher(JointState, f'{fns}/joint_command', COMMAND_QOS)
        self.get_logger().info(f'follower controller ready ({config.controller}, leader q̈ {acc_source}, {clock_mode})')

    # --- counters (read by tests and the status) ---------------------------------------------

    @property
    def saturated(self) -> int:
        return self.safe.saturated

    @property
    def faults(self) -> int:
        return self.safe.faults

    @property
    def controller(self):
        return self.safe.controller

    # --- parameters -----------------------------------------------------------------------------
    @staticmethod
    def _validate(params: list[Parameter]) -> str | None:
        for p in params:
            if p.name == 'selection_force':
                reason = _check_selection(p.value)
            elif p.name in GAIN_NAMES:
                reason = _check_gain(p.name, p.value)
            elif p.name in RUNTIME_SAFETY:
                reason = check_safety_parameter(p.name, p.value)
            else:
                continue
            if reason:
                return reason
        return None

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        reason = self._validate(params)
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _config_from_parameters(self, base):
        selection = np.array(self.get_parameter('selection_force').value, dtype=float)
        gains = HybridGains(*(np.array(self.get_parameter(n).value, dtype=float) for n in GAIN_NAMES))
        return replace(base, gains=gains, selection_force=selection)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        if any(p.name in RUNTIME_SAFETY for p in params):
            self.safety = replace(self.safety, **{p.name: float(p.value) for p in params if p.name in RUNTIME_SAFETY})
            self.safe.params = self.safety
            self.get_logger().info('safety updated: ' + ', '.join(f'{p.name}={p.value}' for p in params
                                                                  if p.name in RUNTIME_SAFETY))
        if not any(p.name == 'selection_force' or p.name in GAIN_NAMES for p in params):
            return
        self.safe.set_config(self._config_from_parameters(self.safe.config))
        self.get_logger().info('controller updated: ' + ', '.join(f'{p.name}={list(p.value)}' for p in params
                                                                  if p.name not in RUNTIME_SAFETY))

    # --- inputs ---------------------------------------------------------------------------------
    def _step_of(self, stamp, what: str) -> int:
        """The step an input stamp names (raises MessageError ``stamp_off_grid``)."""
        return step_of(stamp_to_ns(stamp), self._period_ns, what)

    def _check_order(self, k: int, what: str, alive: str, leader: bool = False) -> None:
        """After the content is validated: ``stamp_future`` / ``stamp_backwards``. A sample that is only
        late still proves its input alive (``alive``): the watchdog must not keep an input stale because
        its samples arrive just after the step they belong to was computed without them."""
        step_of(k * self._period_ns, self._period_ns, what, reference=self._reference.current(time.monotonic_ns()),
                max_lead=self.safety.max_lead_periods)
        last = self._last_leader_k if leader else self.last_k
        try:
            step_of(k * self._period_ns, self._period_ns, what, last=last, allow_equal=leader and self.realtime)
        except MessageError:
            self._mark(alive, k)
            raise

    def _accept(self, k: int) -> None:
        self._reference.observe(k, time.monotonic_ns())

    def _store(self, buffer: dict, k: int, value, what: str) -> None:
        buffer[k] = value
        if len(buffer) > MAX_PENDING:
            oldest = min(buffer)
            del buffer[oldest]
            self._drops('unsynchronised', f'{what} for step {oldest} never synchronised (buffer full)')

    def _mark(self, name: str, k: int) -> None:
        latest = self._latest[name]
        if latest is None or k >= latest[0]:
            self._latest[name] = (k, time.monotonic())

    def _leader_complete(self, k: int) -> None:
        if k in self._leader and k in self._leader_acc:
            self._mark('leader', k)

    def _on_leader_state(self, msg: JointState) -> None:
        try:
            k = self._step_of(msg.header.stamp, 'leader joint_states')
            q, qd = joint_vectors(msg.name, {'position': msg.position, 'velocity': msg.velocity},
                                  self.leader_names, 'leader joint_states').values()
            self._check_order(k, 'leader joint_states', 'leader', leader=True)
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._accept(k)
        self._store(self._leader, k, (q, qd), 'leader state')
        if not self.measured_acceleration:
            prev = self._previous_leader
            if prev is not None and k > prev[0]:
                acc = (qd - prev[1]) / ((k - prev[0]) * self.period)
            else:
                acc = np.zeros(N_JOINTS)
            self._previous_leader = (k, qd)
            self._store(self._leader_acc, k, acc, 'leader acceleration')
        self._leader_complete(k)
        self._try_compute()

    def _on_leader_full(self, msg: JointTrajectory) -> None:
        try:
            k = self._step_of(msg.header.stamp, 'leader joint_state_full')
            if len(msg.points) != 1:
                raise MessageError('empty' if not msg.points else 'length',
                                   f'leader joint_state_full: expected exactly one point, got {len(msg.points)}')
            acc = joint_vectors(msg.joint_names, {'accelerations': msg.points[0].accelerations},
                                self.leader_names, 'leader joint_state_full')['accelerations']
            self._check_order(k, 'leader joint_state_full', 'leader', leader=True)
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._accept(k)
        self._store(self._leader_acc, k, acc, 'leader acceleration')
        self._leader_complete(k)
        self._try_compute()

    def _on_follower_state(self, msg: JointState) -> None:
        try:
            k = self._step_of(msg.header.stamp, 'follower joint_states')
            q, qd = joint_vectors(msg.name, {'position': msg.position, 'velocity': msg.velocity},
                                  self.follower_names, 'follower joint_states').values()
            self._check_order(k, 'follower joint_states', 'state')
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._accept(k)
        self._store(self._follower, k, (q, qd), 'follower state')
        self._mark('state', k)
        if self._first_state_at is None:
            self._first_state_at = time.monotonic()
        if self.state_stale:
            self.state_stale = False
            self.get_logger().info(f'follower state fresh again at step {k}')
        self._try_compute()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        try:
            k = self._step_of(msg.header.stamp, 'wrench')
            w = valid_wrench(wrench_vector(msg.wrench), msg.header.frame_id, self.sensor_frame)
            self._check_order(k, 'wrench', 'wrench')
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._accept(k)
        self._store(self._wrench, k, w, 'wrench')
        self._mark('wrench', k)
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

    # --- watchdogs ------------------------------------------------------------------------------
    def _stale(self, name: str, now: float, k_ref: int) -> bool:
        """Is input ``name`` ('leader' | 'wrench') stale for a step at ``k_ref``? (see the module docstring)"""
        periods = self.safety.leader_stale_periods if name == 'leader' else self.safety.wrench_stale_periods
        latest = self._latest[name]
        if self.realtime:
            if latest is None:  # none yet: overdue counting from the first own state
                if self._first_state_at is None:
                    return False
                since = self._first_state_at
            else:
                since = latest[1]
            return now - since > periods * self.period
        return k_ref - (-1 if latest is None else latest[0]) > periods

    def _on_watchdog(self) -> None:
        own = self._latest['state']
        if own is None:
            return
        if time.monotonic() - own[1] > self.safety.state_stale_periods * self.period:
            if not self.state_stale:
                self.get_logger().warning(f'follower state stale: none since step {own[0]}; no command '
                                          '(the plant holds)')
            self.state_stale = True
            self.safe.flag_steps['state_stale'] += 1
            base = self.last_status if self.last_status is not None else np.full(len(STATUS_LAYOUT), np.nan)
            status = base.copy()
            status[STATUS_LAYOUT.index('mode')] = MODE_FAULT
            self._fill_counters(status, FLAG['state_stale'])
            self._status_pub.publish(self._status_message(status))

    # --- control --------------------------------------------------------------------------------
    def _try_compute(self) -> None:
        now = time.monotonic()
        while True:
            pending = sorted(k for k in self._follower if k > self.last_k)
            if not pending:
                return
            if self.realtime:
                paired = [k for k in pending if k in self._wrench]
                if paired:
                    k = paired[-1]
                    wrench = self._wrench[k]
                elif self._stale('wrench', now, pending[-1]):
                    k, wrench = pending[-1], None
                else:
                    return
                complete = [j for j in self._leader if j in self._leader_acc]
                if self._stale('leader', now, k):
                    kl = None
                elif complete:
                    kl = max(complete)
                else:
                    return  # the first leader sample is not here yet (and not overdue)
            else:
                k = pending[0]
                has_leader = k in self._leader and k in self._leader_acc
                has_wrench = k in self._wrench
                if not (has_leader and has_wrench):
                    k_new = pending[-1]
                    if ((not has_leader and not self._stale('leader', now, k_new))
                            or (not has_wrench and not self._stale('wrench', now, k_new))):
                        return  # waiting: the normal lockstep case
                    if k < k_new:  # superseded by newer follower states: answer the newest one
                        self._abandon(k_new)
                        continue
                kl = k if has_leader else None
                wrench = self._wrench.get(k)
            self._compute(k, kl, wrench)

    def _abandon(self, k_new: int) -> None:
        for j in [j for j in self._follower if j < k_new]:
            del self._follower[j]
            self._drops('unsynchronised', f'follower state for step {j} abandoned: its inputs are stale and '
                                          f'step {k_new} is newer')
        self.last_k = k_new - 1
        for buffer in (self._wrench, self._leader, self._leader_acc):
            for j in [j for j in buffer if j < k_new]:
                del buffer[j]
                self._drops('unsynchronised', f'input for step {j} abandoned (step {k_new} is newer)')

    def _compute(self, k: int, kl: int | None, wrench: np.ndarray | None) -> None:
        start_ns = time.monotonic_ns()
        q, qd = self._follower[k]
        leader_state = None
        if kl is not None:
            ql, qdl = self._leader[kl]
            leader_state = (ql, qdl, self._leader_acc[kl])
            self._last_leader_k = kl
        self.last_k = k
        self._purge(k, kl)
        t = step_time(k, self.period)
        f_d = self.force_reference.wrench(t)
        if self.force_override is not None:
            f_d[:3] = self.force_override
        out = self.safe.step(q, qd, leader_state, wrench, f_d, override=self.force_override is not None)
        if out.torque is not None:
            self._command_pub.publish(self._command.fill(step_stamp(k, self.period), effort=out.torque))
            if self._timing is not None:
                self._timing.answered(k, start_ns)
        else:
            self.get_logger().error(f'step {k}: no finite command ({flag_names(out.flags)}); none published',
                                    throttle_duration_sec=1.0)
        if out.flags & ~FLAG['saturated'] and out.flags != self.last_flags:
            self.get_logger().warning(f'step {k}: {", ".join(flag_names(out.flags))} (mode {out.mode})',
                                      throttle_duration_sec=1.0)
        self.last_flags = out.flags
        self._publish_status(k, t, out)

    def _purge(self, k: int, kl: int | None) -> None:
        """Forget the inputs at or before the computed step; unused ones count as dropped.

        Realtime keeps the newest leader sample (it may serve the next follower step too) and does not
        count superseded leader samples: the two plants tick independently, so skipping one is normal.
        """
        for buffer, last in ((self._follower, k), (self._wrench, k)):
            for j in [j for j in buffer if j <= last]:
                if j != last:
                    self._drops('unsynchronised', f'follower input for step {j} never synchronised '
                                                  f'(step {last} computed)')
                del buffer[j]
        if kl is None:
            return
        for buffer in (self._leader, self._leader_acc):
            for j in [j for j in buffer if j <= kl]:
                if self.realtime:
                    if j < kl:
                        del buffer[j]
                    continue
                if j != kl:
                    self._drops('unsynchronised', f'leader input for step {j} never synchronised '
                                                  f'(step {kl} computed)')
                del buffer[j]

    # --- status ---------------------------------------------------------------------------------
    def _age(self, name: str, k: int) -> float:
        latest = self._latest[name]
        return math.nan if latest is None else (k - latest[0]) * self.period

    def _fill_counters(self, status: np.ndarray, flags: int) -> None:
        n = 34
        status[32] = self._drops.total
        status[33] = self.safe.saturated
        reasons = list(self._drops.by_reason.values())
        status[n:n + len(reasons)] = reasons
        n += len(reasons)
        status[n] = flags
        status[n + 1:n + 1 + len(FLAGS)] = [self.safe.flag_steps[f] for f in FLAGS]

    def _publish_status(self, k: int, t: float, out) -> None:
        status = np.empty(len(STATUS_LAYOUT))
        status[0:31] = np.concatenate([[t], out.pose_error, out.velocity_error, out.force_error, out.force,
                                       out.force_desired])
        status[31] = out.mode
        self._fill_counters(status, out.flags)
        status[-2:] = self._age('leader', k), self._age('wrench', k)
        self.last_status = status
        self._status_pub.publish(self._status_message(status))

    def _status_message(self, status: np.ndarray) -> Float64MultiArray:
        msg = self._status_msg
        msg.data = float_array(status)
        return msg


def main(args: list[str] | None = None) -> int:
    return run_node(FollowerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
