"""Follower node: the hybrid force/motion synchronization controller (``HybridController``) on the graph.

    python -m hybrid_follower.follower_node --ros-args -p scenario_file:=circle_step

Parameters
    read-only, validated at start-up (a bad value names the parameter; the node refuses to start):
    ``scenario_file`` (string)       scenario name or path (robot, gains, S_f, F_d(t), sensor frame, ...)
    ``follower_namespace`` (string)  default 'follower'
    ``leader_namespace`` (string)    default 'leader'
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
    changeable at run time (validated on set; an invalid set is rejected as a whole, with a reason):
    ``selection_force`` (int[6])     diagonal of S_f, each 0 or 1 (S_p = I - S_f); default: scenario.
                                     No effect in pure position mode (``controller: position``).
    ``K_pp``, ``K_pd``, ``K_fp``, ``K_fd`` (double[6], integers accepted)  gains (4.31, 4.32), each > 0;
                                     default: scenario

Topics (absolute, from the namespace parameters)
    sub ``/<leader>/joint_states``      sensor_msgs/JointState: q_l, q̇_l
    sub ``/<leader>/joint_state_full``  trajectory_msgs/JointTrajectory: q̈_l (measured mode only)
    sub ``/<follower>/joint_states``    sensor_msgs/JointState: q, q̇
    sub ``/<follower>/wrench``          geometry_msgs/WrenchStamped: wrist sensor reading (wrench on the
                                        sensor, sensor frame; ``frame_id`` must be the scenario's sensor
                                        frame); converted to the world frame by the controller
    sub ``/<follower>/target_wrench``   geometry_msgs/WrenchStamped, world frame: while set, its force part
                                        replaces the force part of F_d(t) (the moment part stays F_d's);
                                        a message whose force is all NaN clears the override
    pub ``/<follower>/joint_command``   sensor_msgs/JointState: ``effort`` = τ (clipped to the robot's torque
                                        limits), ``header.stamp`` = t_k of the follower state it answers
    pub ``/<follower>/status``          std_msgs/Float64MultiArray, one per computed step, layout
                                        :data:`STATUS_LAYOUT` (34 values):

        [0]      stamp of the step [s] (k T)
        [1:7]    X_e   = X_l - X (pose error, angles wrapped)          (4.21)
        [7:13]   Ẋ_e   = Ẋ_l - Ẋ                                       (4.23)
        [13:19]  F_e   = F_d - F                                        (4.22)
        [19:25]  F     measured wrench applied to the environment, world frame
        [25:31]  F_d   desired wrench used (world frame)
        [31]     mode: 0 hybrid (F_d from the scenario), 1 hybrid with target_wrench override,
                 2 pure position mode, 3 fault (Euler singularity: no command; [1:31] are NaN)
        [32]     dropped messages so far (malformed, off-grid, stale or never synchronised)
        [33]     saturated steps so far (a joint torque was clipped)

Synchronisation (lockstep)
    Inputs are buffered by step index k (stamps are exact, :mod:`arm_sim.ros_common`). Step k is
    computed once the node holds the leader state t_k (+ the leader acceleration t_k in measured
    mode), the follower state t_k and the wrench t_k; steps are computed once each, in increasing
    order, with the same functions in the same order as ``HeadlessSimulation.run`` (observer, F_d(t_k),
    controller, saturate), so the commands are bit-identical to the headless loop. A message that is
    malformed (not 6 finite values, wrong frame, off-grid stamp), older than the last computed step or
    pushed out of a full buffer is dropped and counted.
"""

from __future__ import annotations

import array
import math
from dataclasses import replace

import numpy as np
from arm_sim.euler import EulerSingularityError
from arm_sim.model import ArmModel
from arm_sim.robot_config import N_JOINTS
from arm_sim.ros_common import (
    COMMAND_QOS,
    SENSOR_QOS,
    STATE_QOS,
    STATUS_QOS,
    TARGET_QOS,
    MessageError,
    ParameterError,
    as_vector,
    declare,
    float_array,
    joint_state,
    latest_only,
    require,
    run_node,
    step_index,
    step_stamp,
    step_time,
    wrench_vector,
)
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from hybrid_follower.headless import saturate
from hybrid_follower.hybrid import HybridController, HybridGains, LeaderObserver
from hybrid_follower.scenario import Scenario, load_scenario

STATUS_LAYOUT: tuple[str, ...] = (
    ('stamp_s',)
    + tuple(f'x_e{i}' for i in range(1, 7)) + tuple(f'xd_e{i}' for i in range(1, 7))
    + tuple(f'f_e{i}' for i in range(1, 7)) + tuple(f'f{i}' for i in range(1, 7))
    + tuple(f'f_d{i}' for i in range(1, 7))
    + ('mode', 'dropped', 'saturated')
)
"""Names of the ``/follower/status`` entries, in order (see the module docstring)."""

MODE_HYBRID, MODE_OVERRIDE, MODE_POSITION, MODE_FAULT = 0, 1, 2, 3
GAIN_NAMES = ('K_pp', 'K_pd', 'K_fp', 'K_fd')
ACCELERATION_SOURCES = ('measured', 'estimated')
CLOCK_MODES = ('lockstep', 'realtime')
MAX_PENDING = 100  # buffered steps per input before the oldest is dropped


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


class FollowerNode(Node):
    """Pairs leader state, follower state and wrench by stamp and publishes the hybrid torque."""

    def __init__(self, scenario: Scenario | None = None, node_name: str = 'follower_controller', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        scenario_file = declare(self, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
        fns = declare(self, 'follower_namespace', 'follower', 'Namespace of the follower plant and sensor')
        lns = declare(self, 'leader_namespace', 'leader', 'Namespace of the leader plant')
        acc_source = declare(self, 'leader_acceleration', 'measured',
                             "'measured' (leader joint_state_full) or 'estimated' (finite difference; not "
                             'bit-comparable with headless)')
        clock_mode = declare(self, 'clock_mode', 'lockstep', "'lockstep' (exact stamp pairing) or 'realtime'")
        self.world_frame = declare(self, 'world_frame', 'world', 'frame_id accepted on target_wrench (or empty)')
        require(acc_source in ACCELERATION_SOURCES, 'leader_acceleration',
                f'expected one of {list(ACCELERATION_SOURCES)}, got {acc_source!r}')
        require(clock_mode in CLOCK_MODES, 'clock_mode', f'expected one of {list(CLOCK_MODES)}, got {clock_mode!r}')
        require(bool(fns.strip('/')), 'follower_namespace', 'must not be empty')
        require(bool(lns.strip('/')), 'leader_namespace', 'must not be empty')
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario = load_scenario(scenario_file)
        self.scenario = scenario
        self.period = scenario.control_period
        self.limits = scenario.robot.torque_limits
        self.sensor_frame = scenario.sensor.frame_id
        self.force_reference = scenario.follower.force_reference
        self.measured_acceleration = acc_source == 'measured'
        self.realtime = clock_mode == 'realtime'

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

        self.model = ArmModel(scenario.robot)
        self.observer = LeaderObserver(self.model, scenario.leader.transform, config.min_cos_theta)
        self.controller = HybridController(self.model, self._config_from_parameters(config))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self.dropped = 0
        self.saturated = 0
        self.faults = 0
        self.last_k = -1  # last follower step computed
        self._last_leader_k = -1  # leader step it used (= last_k in lockstep)
        self.force_override: np.ndarray | None = None
        self._leader: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._leader_acc: dict[int, np.ndarray] = {}
        self._follower: dict[int, tuple[np.ndarray, np.ndarray, list[str]]] = {}
        self._wrench: dict[int, np.ndarray] = {}
        self._previous_leader: tuple[int, np.ndarray] | None = None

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
        # Created last: the lockstep clock takes a matched command publisher as 'controller is up'.
        self._command_pub = self.create_publisher(JointState, f'{fns}/joint_command', COMMAND_QOS)
        self.get_logger().info(f'follower controller ready ({config.controller}, leader q̈ {acc_source}, {clock_mode})')

    # --- parameters -----------------------------------------------------------------------------
    @staticmethod
    def _validate(params: list[Parameter]) -> str | None:
        for p in params:
            if p.name == 'selection_force':
                reason = _check_selection(p.value)
            elif p.name in GAIN_NAMES:
                reason = _check_gain(p.name, p.value)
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
        if not any(p.name == 'selection_force' or p.name in GAIN_NAMES for p in params):
            return
        old = self.controller
        self.controller = HybridController(self.model, self._config_from_parameters(old.config))
        # Keep the Euler-angle continuity of the reported pose across the swap (hybrid.py has no API for it).
        self.controller._euler = old._euler
        self.get_logger().info('controller updated: ' + ', '.join(f'{p.name}={list(p.value)}' for p in params))

    # --- inputs ---------------------------------------------------------------------------------
    def _step_of(self, stamp, what: str, leader: bool = False) -> int | None:
        try:
            k = step_index(stamp, self.period)
        except MessageError as exc:
            self._drop(f'{what}: {exc}')
            return None
        last = self._last_leader_k if leader else self.last_k
        if k <= last and not (leader and self.realtime and k == last):
            self._drop(f'{what} for step {k} arrived after step {last} was used')
            return None
        return k

    def _store(self, buffer: dict, k: int, value, what: str) -> None:
        buffer[k] = value
        if len(buffer) > MAX_PENDING:
            oldest = min(buffer)
            del buffer[oldest]
            self._drop(f'{what} for step {oldest} never synchronised (buffer full)')

    def _on_leader_state(self, msg: JointState) -> None:
        k = self._step_of(msg.header.stamp, 'leader state', leader=True)
        if k is None:
            return
        try:
            q = as_vector(msg.position, N_JOINTS, 'leader joint_states.position')
            qd = as_vector(msg.velocity, N_JOINTS, 'leader joint_states.velocity')
        except MessageError as exc:
            self._drop(str(exc))
            return
        self._store(self._leader, k, (q, qd), 'leader state')
        if not self.measured_acceleration:
            prev = self._previous_leader
            if prev is not None and k > prev[0]:
                acc = (qd - prev[1]) / ((k - prev[0]) * self.period)
            else:
                acc = np.zeros(N_JOINTS)
            self._previous_leader = (k, qd)
            self._store(self._leader_acc, k, acc, 'leader acceleration')
        self._try_compute()

    def _on_leader_full(self, msg: JointTrajectory) -> None:
        k = self._step_of(msg.header.stamp, 'leader joint_state_full', leader=True)
        if k is None:
            return
        try:
            if len(msg.points) != 1:
                raise MessageError(f'leader joint_state_full: expected exactly one point, got {len(msg.points)}')
            acc = as_vector(msg.points[0].accelerations, N_JOINTS, 'leader joint_state_full.accelerations')
        except MessageError as exc:
            self._drop(str(exc))
            return
        self._store(self._leader_acc, k, acc, 'leader acceleration')
        self._try_compute()

    def _on_follower_state(self, msg: JointState) -> None:
        k = self._step_of(msg.header.stamp, 'follower state')
        if k is None:
            return
        try:
            q = as_vector(msg.position, N_JOINTS, 'follower joint_states.position')
            qd = as_vector(msg.velocity, N_JOINTS, 'follower joint_states.velocity')
        except MessageError as exc:
            self._drop(str(exc))
            return
        self._store(self._follower, k, (q, qd, list(msg.name)), 'follower state')
        self._try_compute()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        k = self._step_of(msg.header.stamp, 'wrench')
        if k is None:
            return
        if msg.header.frame_id != self.sensor_frame:
            self._drop(f'wrench in frame {msg.header.frame_id!r}, expected the sensor frame {self.sensor_frame!r}')
            return
        w = wrench_vector(msg.wrench)
        if not np.all(np.isfinite(w)):
            self._drop('wrench: non-finite value')
            return
        self._store(self._wrench, k, w, 'wrench')
        self._try_compute()

    def _on_target(self, msg: WrenchStamped) -> None:
        if msg.header.frame_id not in ('', self.world_frame):
            self._drop(f'target_wrench in frame {msg.header.frame_id!r}, expected {self.world_frame!r}')
            return
        force = wrench_vector(msg.wrench)[:3]
        if np.all(np.isnan(force)):
            self.force_override = None
            self.get_logger().info('target_wrench cleared: F_d from the scenario again')
        elif np.all(np.isfinite(force)):
            self.force_override = force
            self.get_logger().info(f'target_wrench: F_d force part = {force.tolist()} N (world)')
        else:
            self._drop('target_wrench: force must be all finite (set) or all NaN (clear)')

    # --- control --------------------------------------------------------------------------------
    def _try_compute(self) -> None:
        while True:
            if self.realtime:
                ready = [k for k in self._follower if k in self._wrench]
                leader = [k for k in self._leader if k in self._leader_acc]
                if not ready or not leader:
                    return
                k, kl = max(ready), max(leader)
            else:
                pending = [k for k in self._follower if k > self.last_k]
                if not pending:
                    return
                k = kl = min(pending)
                if k not in self._wrench or k not in self._leader or k not in self._leader_acc:
                    return
            self._compute(k, kl)

    def _compute(self, k: int, kl: int) -> None:
        q, qd, names = self._follower[k]
        wrench = self._wrench[k]
        ql, qdl = self._leader[kl]
        qddl = self._leader_acc[kl]
        self.last_k, self._last_leader_k = k, kl
        self._purge(k, kl)
        t = step_time(k, self.period)
        f_d = self.force_reference.wrench(t)
        if self.force_override is not None:
            f_d[:3] = self.force_override
        try:
            leader = self.observer.motion(ql, qdl, qddl)
            result = self.controller.compute(q, qd, leader, wrench, f_d, wrench_frame='sensor')
        except EulerSingularityError as exc:
            self.faults += 1
            self.get_logger().error(f'step {k}: {exc}; no command', throttle_duration_sec=1.0)
            nan = np.full(6, np.nan)
            self._publish_status(t, nan, nan, nan, nan, f_d, MODE_FAULT)
            return
        tau, clipped = saturate(result.torque, self.limits)
        self.saturated += clipped
        self._command_pub.publish(joint_state(step_stamp(k, self.period), names, effort=tau))
        if self.controller.config.controller == 'position':
            mode = MODE_POSITION
        else:
            mode = MODE_OVERRIDE if self.force_override is not None else MODE_HYBRID
        self._publish_status(t, result.pose_error, result.velocity_error, result.force_error, result.force, f_d, mode)

    def _purge(self, k: int, kl: int) -> None:
        """Forget the inputs at or before the computed step; unused ones count as dropped.

        Realtime keeps the newest leader sample (it may serve the next follower step too) and does not
        count superseded leader samples: the two plants tick independently, so skipping one is normal.
        """
        for buffer, last in ((self._follower, k), (self._wrench, k)):
            for j in [j for j in buffer if j <= last]:
                if j != last:
                    self._drop(f'follower input for step {j} never synchronised (step {last} computed)')
                del buffer[j]
        for buffer in (self._leader, self._leader_acc):
            for j in [j for j in buffer if j <= kl]:
                if self.realtime:
                    if j < kl:
                        del buffer[j]
                    continue
                if j != kl:
                    self._drop(f'leader input for step {j} never synchronised (step {kl} computed)')
                del buffer[j]

    def _publish_status(self, t: float, x_e, xd_e, f_e, force, f_d, mode: int) -> None:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label='follower_status', size=len(STATUS_LAYOUT),
                                              stride=len(STATUS_LAYOUT))]
        msg.data = float_array(np.concatenate([[t], x_e, xd_e, f_e, force, f_d,
                                               [mode, self.dropped, self.saturated]]))
        self._status_pub.publish(msg)

    def _drop(self, reason: str) -> None:
        self.dropped += 1
        self.get_logger().warning(f'dropped ({self.dropped} so far): {reason}', throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    return run_node(FollowerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
