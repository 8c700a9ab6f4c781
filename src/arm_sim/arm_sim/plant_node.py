"""Plant node: one simulated arm (``ArmPlant``) on the ROS graph.

Run one per arm, in the arm's namespace::

    python -m arm_sim.plant_node --ros-args -r __ns:=/leader -p scenario_file:=circle_step
    python -m arm_sim.plant_node --ros-args -r __ns:=/follower -p scenario_file:=circle_step

Parameters (read-only, validated at start-up; a bad value names the parameter and the node exits 1)
    ``scenario_file`` (string)  scenario name from ``config/scenarios/`` or a path to a scenario file
    ``arm`` (string)            'leader' or 'follower'; '' (default) = the last part of the namespace.
                                The follower has the scenario's wall, the leader none.
    ``joint_name_prefix``       joint names: thesis arm ``<prefix>1..6`` ('' = '<ns>_joint_'), URDF arm
                                ``<prefix><URDF name>`` ('' = '<ns>_'); <ns>: the namespace's last part, else ``arm``
    ``clock_mode`` (string)     'lockstep' (default) or 'realtime'
    ``steps`` (int)             realtime only: exit 0 after this many periods (0, default: run until stopped)
    ``command_timeout_periods`` (int)  realtime only: with no new command for this many periods the
                                plant applies its own hold (default 10; 0 = hold the last torque forever)
    ``interface_profile``       'native' (default: the topics below) or 'ros2_control' (realtime only):
                                joint_states / <ft_broadcaster>/wrench / <effort_controller>/commands as
                                ros2_control's broadcasters and JointGroupEffortController use them
                                (:mod:`arm_sim.ros2_control_io`)
    ``effort_controller``       ros2_control: the effort controller's name (default 'effort_controller')
    ``ft_broadcaster``          ros2_control: the F/T broadcaster's name (default 'force_torque_sensor_broadcaster')
    Unknown parameters are refused (the node names them and exits 1).

Topics (relative, i.e. in the node's namespace; specified in :mod:`hybrid_common.graph`)
    sub ``joint_command``    sensor_msgs/JointState: ``effort`` = joint torque [N m], ``header.stamp`` =
                             the stamp of the state the command answers (t_k)
    pub ``joint_states``     sensor_msgs/JointState: ``position`` q [rad], ``velocity`` q̇ [rad/s],
                             ``effort`` = the torque being applied at that instant (the command of the
                             previous step; at t_0 the initial gravity/Coriolis hold torque),
                             ``header.stamp`` = the simulated time of the state
    pub ``ft_sensor_raw``    follower on the MuJoCo plant (``plant.engine: mujoco``) only:
                             geometry_msgs/WrenchStamped, the plant's own F/T sensor reading
                             (``MujocoPlant.sensor_wrench``: the wrench on the sensor, sensor frame,
                             unconditioned), ``header.frame_id`` = the scenario's ``sensor.frame_id``,
                             ``header.stamp`` = the state's; published with every state (lockstep and
                             realtime). The wall sensor node conditions it into ``wrench``.
    pub ``joint_state_full`` trajectory_msgs/JointTrajectory: the same state plus the measured joint
                             acceleration, for consumers that need q̈ (the follower controller reads
                             the leader's): ``header.stamp`` = state time, ``joint_names``, exactly one
                             point with ``positions`` q, ``velocities`` q̇, ``accelerations`` q̈ =
                             ``ArmPlant.measured_acceleration()`` (q̈ at this state under the torque
                             being applied, as an accelerometer would read it), ``effort`` = the applied
                             torque, ``time_from_start`` = 0
    sub ``/clock``           rosgraph_msgs/Clock (lockstep only)
    pub ``plant_loop_timing`` realtime only: std_msgs/Float64MultiArray, per tick the step, the time
                             since the previous tick, the lateness behind the ideal schedule and the
                             state -> command latency (:mod:`hybrid_common.loop_timing`), about once a second

Lockstep protocol (deterministic; the coordinator is :mod:`arm_sim.clock_node`)
    The plant holds its state at step k (t_k = k T, stamps are exact integer nanoseconds).
    1. On ``/clock`` >= t_k it publishes its state t_k (once).
    2. On a ``joint_command`` stamped t_k it integrates one period with that torque held
       (``ArmPlant.step``), now holds state k+1 and does *not* publish it yet.
    3. The coordinator advances ``/clock`` to t_{k+1} once every plant's command stamped t_k has
       arrived. The plant receives that command and that clock on different subscriptions, so their
       order is not guaranteed: if ``/clock`` t_{k+1} arrives before the command t_k, the plant
       remembers the clock and publishes state t_{k+1} as soon as it has stepped (rule 1 again).
    A command whose stamp is not the current step (reason ``stamp_backwards`` / ``stamp_future``), or
    that is malformed (not 6 finite efforts, joint names that are not a permutation of this arm's;
    reordered names are reordered), is dropped and counted per reason (``dropped``,
    ``dropped_by_reason``, reasons of ``hybrid_common.validation``; warnings throttled per reason); it
    never moves the plant.
    The sequence of torques a plant integrates is therefore exactly the commanded sequence, whatever
    the message interleaving, which is what makes the graph bit-identical to the headless loop.

Realtime (``clock_mode: realtime``)
    A wall-clock timer at 1/T, started by the first ``/clock`` message: the coordinator
    (``clock_mode: realtime``) publishes t_0 once the whole graph is matched, so every plant starts at the
    same instant (no blind sleep). The first tick publishes state t_0; every later tick
    integrates the period [t_k, t_k+1] with the commands applied *as they arrived* (zero-order
    hold): the previous torque until the wall-clock instant the command for step k arrived, that
    command from then on (before any command: the initial hold torque). The plant therefore sees
    the real state -> command latency, not a whole extra period. Each of the two parts gets as many
    RK4 sub-steps as keep every sub-step within T / ``plant.substeps`` (the lockstep step length).
    Stamps are still k T from the plant's start. Commands older than the latest applied one, or
    stamped in the future, are dropped and counted.
    Missed ticks (a stalled process or machine; docs/stalls.md): the next tick integrates the missed
    periods at once, each under what the plant would have applied live with no command arriving: up to
    ``command_timeout_periods`` missed, exactly as live (the newest command, then the watchdog's hold);
    more (a real stall), the newest command for at most ``CATCH_UP_COMMAND_PERIODS`` (2) periods after its
    step, then the own hold below; the stamps stay on the wall-clock grid t_k = t_start + k T (the
    controllers see a step jump).
    Counted in ``stalls``, ``skipped_periods``, ``longest_stall_periods``.
    Command watchdog: if no new command has arrived for ``command_timeout_periods`` periods (the
    controller died, stalled or its inputs went stale), the plant stops holding the last torque and applies
    its own safe hold, ``arm_sim.hold.joint_hold_torque``: gravity/Coriolis compensation plus a
    mass-scaled joint spring-damper to the configuration where the hold began (a brake), counted in
    ``held_periods``. The next command ends it; a command for a step more than ``command_timeout_periods``
    behind the plant's (it answers a state the watchdog gave up on, e.g. queued through a stall) does not:
    it is dropped (``stamp_backwards``). Lockstep never needs either (the plant waits).
    pub ``/diagnostics`` (realtime only; :mod:`hybrid_common.node_status`): ``step``, ``holding``,
    ``stalls``, ``skipped_periods``, ``longest_stall_periods``, ``held_periods``, ``dropped``,
    ``dropped_<reason>``; name ``/<arm>/plant``, hardware_id ``<arm>/plant``, WARN while holding.

Configuration: :func:`arm_sim.world.load_world` (robot, wall, plant, clock, initial states); this
package depends on no controller package.

Length: over 400 lines, most of it this documentation of the node's topics and of both clock modes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import WrenchStamped
from hybrid_common.config import ConfigError, as_mapping
from hybrid_common.conversions import JointStateWriter, float_array, joint_state_vectors, set_wrench
from hybrid_common.graph import (
    ARM_KINDS,
    CLOCK,
    CLOCK_MODES,
    FT_SENSOR_RAW,
    JOINT_COMMAND,
    JOINT_STATE_FULL,
    JOINT_STATES,
    PLANT,
    PLANT_LOOP_TIMING,
    GraphOptions,
)
from hybrid_common.inputs import CountsDrops, DropCounter
from hybrid_common.loop_timing import PLANT_FIELDS
from hybrid_common.loop_timing_publisher import FlushesLoopTiming, LoopTimingPublisher
from hybrid_common.node_runner import run_node
from hybrid_common.node_status import NodeStatus
from hybrid_common.parameters import declare, reject_unknown_parameters, require
from hybrid_common.ros2_control import DEFAULT_EFFORT_CONTROLLER, DEFAULT_FT_BROADCASTER, INTERFACE_PROFILES
from hybrid_common.stamps import step_index, step_stamp
from hybrid_common.validation import SENSOR_FRAME_ID, MessageError
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from arm_sim.hold import joint_hold_torque
from arm_sim.model import ArmModel
from arm_sim.payload import payload_model
from arm_sim.plant import make_plant
from arm_sim.robot_config import graph_joint_names
from arm_sim.ros2_control_io import Ros2ControlPlantIO
from arm_sim.world import WorldSpec, initial_states, load_world

CATCH_UP_COMMAND_PERIODS = 2
"""In a catch-up after a stall, the newest command is held for periods at most this old, then the plant's own
hold applies (docs/stalls.md). A command answers one state: live, the next state gives the controller the
chance to correct it; in a catch-up no state goes out, and 10 periods open-loop under a computed-torque
command made for one state diverged (every node stopped for 2 s, the thesis arm has no torque limits)."""


class PlantNode(CountsDrops, FlushesLoopTiming, Ros2ControlPlantIO, Node):
    """Integrates one arm; lockstep on ``/clock`` or free-running on a wall-clock timer."""

    _status: NodeStatus | None = None  # realtime: the counters on /diagnostics

    def __init__(self, scenario: WorldSpec | None = None, node_name: str = 'plant', **kwargs) -> None:
        """``scenario``: an already-loaded scenario (tests, embedding); otherwise from ``scenario_file``.
        The F/T frame of ``ft_sensor_raw`` is then ``scenario.sensor.frame_id`` if it has one (a full
        scenario), else :data:`~hybrid_common.validation.SENSOR_FRAME_ID`.

        ``kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``, ``parameter_overrides``).
        """
        super().__init__(node_name, **kwargs)
        scenario_file, arm, prefix, clock_mode = self._declare_parameters()
        if scenario is None:
            require(bool(scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            scenario, source = load_world(scenario_file)
            self.sensor_frame = sensor_frame_id(source)
        else:
            self.sensor_frame = getattr(getattr(scenario, 'sensor', None), 'frame_id', SENSOR_FRAME_ID)
        self.arm = arm
        self.clock_mode = clock_mode
        self.period = scenario.control_period
        names_of = self.get_namespace().strip('/').rsplit('/', 1)[-1] or arm  # as the sensor and controllers
        self.joint_names = graph_joint_names(
            scenario.leader_robot if arm == 'leader' else scenario.robot, prefix, names_of
        )
        self._build_plant(scenario)
        self._connect()
        self.get_logger().info(f'{arm} plant ready ({clock_mode}, T = {self.period} s, joints {self.joint_names[0]}..)')

    def _declare_parameters(self) -> tuple[str, str, str, str]:
        """Declare and validate the parameters; (scenario_file, arm, joint_name_prefix, clock_mode)."""
        scenario_file = declare(self, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
        arm = declare(self, 'arm', '', "'leader' or 'follower' ('' = last part of the namespace)")
        prefix = declare(
            self,
            'joint_name_prefix',
            '',
            "Joint names: <prefix>1..6 for the thesis arm ('' = '<ns>_joint_'), <prefix><URDF name> ('' = '<ns>_'); "
            '<ns> = the last part of the namespace, else the arm',
        )
        clock_mode = declare(self, 'clock_mode', 'lockstep', "'lockstep' (advance on /clock + command) or 'realtime'")
        self.realtime_steps = declare(
            self, 'steps', 0, 'realtime: stop after this many periods (0 = run until stopped)'
        )
        self.command_timeout = declare(
            self,
            'command_timeout_periods',
            10,
            'realtime: own hold after this many periods without a new command (0 = never)',
        )
        require(
            isinstance(self.realtime_steps, int) and self.realtime_steps >= 0,
            'steps',
            f'expected an integer >= 0, got {self.realtime_steps!r}',
        )
        require(
            isinstance(self.command_timeout, int) and self.command_timeout >= 0,
            'command_timeout_periods',
            f'expected an integer >= 0, got {self.command_timeout!r}',
        )
        arm = arm or self.get_namespace().rstrip('/').rsplit('/', 1)[-1]
        require(
            arm in ARM_KINDS,
            'arm',
            f'expected one of {list(ARM_KINDS)}, got {arm!r} (set it, or run in namespace /leader or /follower)',
        )
        require(clock_mode in CLOCK_MODES, 'clock_mode', f'expected one of {list(CLOCK_MODES)}, got {clock_mode!r}')
        self.interface_profile = declare(
            self, 'interface_profile', 'native', "'native' (this project's topics) or 'ros2_control' (realtime only)"
        )
        self.effort_controller = declare(
            self, 'effort_controller', DEFAULT_EFFORT_CONTROLLER, 'ros2_control: JointGroupEffortController name'
        )
        self.ft_broadcaster = declare(
            self, 'ft_broadcaster', DEFAULT_FT_BROADCASTER, 'ros2_control: force_torque_sensor_broadcaster name'
        )
        require(
            self.interface_profile in INTERFACE_PROFILES,
            'interface_profile',
            f'expected one of {list(INTERFACE_PROFILES)}, got {self.interface_profile!r}',
        )
        require(
            self.interface_profile == 'native' or clock_mode == 'realtime',
            'interface_profile',
            "'ros2_control' needs clock_mode 'realtime' (ros2_control has no lockstep)",
        )
        reject_unknown_parameters(self)
        return scenario_file, arm, prefix, clock_mode

    def _build_plant(self, scenario: WorldSpec) -> None:
        """The arm (the follower's with the scenario's wall and ``sensor.tool``) in its initial state, and the step
        bookkeeping."""
        follower_model = ArmModel(scenario.robot)
        leader_model = follower_model if scenario.leader_robot is scenario.robot else ArmModel(scenario.leader_robot)
        # the follower plant carries sensor.tool, as the headless loop's (the initial states are the arm's without it)
        model = leader_model if self.arm == 'leader' else payload_model(follower_model, scenario.tool)
        self.model = model
        self.plant_substeps = scenario.plant.substeps
        self._hold_data = model.new_data()
        init = initial_states(follower_model, scenario, leader_model)
        if self.arm == 'leader':
            self.plant = make_plant(model, init.leader_q, init.leader_qd, None, scenario.plant)
        else:
            self.plant = make_plant(model, init.follower_q, None, scenario.wall, scenario.plant)
        # The MuJoCo follower plant reads its own F/T sensor; the builtin one leaves it to the wall sensor node.
        options = GraphOptions(self.clock_mode, plant_engine=scenario.plant.engine)
        self.publishes_sensor = self.arm in FT_SENSOR_RAW.arms and FT_SENSOR_RAW.when.holds(options)
        self.finished = False
        self.k = 0  # the step whose state the plant holds
        self._drops = DropCounter(self.get_logger())
        self.held_periods = 0  # realtime: periods under the plant's own hold (command watchdog)
        self.skipped_periods = 0  # realtime: periods integrated without a tick (the timer was stalled)
        self.stalls = 0  # realtime: ticks that came a period or more late (each a catch-up)
        self.longest_stall_periods = 0  # realtime: the most periods one catch-up integrated
        self._hold_reference: np.ndarray | None = None
        self._published_k = -1
        self._clock_k = -1  # latest step announced on /clock
        self._latest_command: np.ndarray | None = None  # realtime zero-order hold
        self._latest_command_k = -1
        self._pending_offset: float | None = None  # realtime: arrival of the new command after state t_k [s]
        self._published_at = 0.0
        self._start_ns = 0  # realtime: wake-up of the first tick = the ideal instant of step 0
        self._period_ns = round(self.period * 1e9)
        self._timing_row: tuple[float, ...] | None = None  # (k, wake, period, lateness) awaiting its latency

    def _connect(self) -> None:
        """Publishers and subscriptions, from the graph specification (:mod:`hybrid_common.graph`), or those of
        the ros2_control profile (:mod:`arm_sim.ros2_control_io`)."""
        if self.interface_profile == 'ros2_control':
            self._connect_ros2_control(self.effort_controller, self.ft_broadcaster)
            self._clock_sub = self.create_subscription(
                CLOCK.msg_type, CLOCK.name, self._on_clock, CLOCK.reader_profile(PLANT, self.clock_mode)
            )
            self._timer: Timer | None = None
            self._timing = LoopTimingPublisher(self, PLANT_FIELDS, PLANT_LOOP_TIMING)
            self._status = NodeStatus(self, PLANT, self._status_values)
            return
        self._state_msg = JointStateWriter(self.joint_names)  # reused messages (rclpy serializes on publish)
        self._full_msg = JointTrajectory()
        self._full_msg.joint_names = self.joint_names
        self._full_msg.points = [JointTrajectoryPoint(time_from_start=Duration())]
        self._state_pub = self.create_publisher(JOINT_STATES.msg_type, JOINT_STATES.name, JOINT_STATES.profile)
        self._full_pub = self.create_publisher(
            JOINT_STATE_FULL.msg_type, JOINT_STATE_FULL.name, JOINT_STATE_FULL.profile
        )
        self._sensor_msg = WrenchStamped()
        self._sensor_msg.header.frame_id = self.sensor_frame
        self._sensor_pub = (
            self.create_publisher(FT_SENSOR_RAW.msg_type, FT_SENSOR_RAW.name, FT_SENSOR_RAW.profile)
            if self.publishes_sensor
            else None
        )
        self._command_sub = self.create_subscription(
            JOINT_COMMAND.msg_type,
            JOINT_COMMAND.name,
            self._on_command,
            JOINT_COMMAND.reader_profile(PLANT, self.clock_mode),
        )
        self._clock_sub = self.create_subscription(
            CLOCK.msg_type, CLOCK.name, self._on_clock, CLOCK.reader_profile(PLANT, self.clock_mode)
        )
        self._timer = None
        self._timing = (
            LoopTimingPublisher(self, PLANT_FIELDS, PLANT_LOOP_TIMING) if self.clock_mode == 'realtime' else None
        )
        # realtime: the stall and watchdog counters on /diagnostics (lockstep never stalls: the plant waits)
        self._status = NodeStatus(self, PLANT, self._status_values) if self.clock_mode == 'realtime' else None

    # --- lockstep -------------------------------------------------------------------------------
    def _on_clock(self, msg: Clock) -> None:
        if self.clock_mode == 'realtime':
            # The coordinator's t_0 (sent once the whole graph is matched) starts every plant's timer
            # at the same instant, so leader and follower stamps refer to the same wall time.
            if self._timer is None:
                self._timer = self.create_timer(self.period, self._on_tick)
                self._on_tick()
            return
        try:
            k = step_index(msg.clock, self.period)
        except MessageError as exc:
            self._drops(exc.reason, f'/clock: {exc}')
            return
        self._clock_k = max(self._clock_k, k)
        self._publish_if_due()

    def _publish_if_due(self) -> None:
        if self._clock_k >= self.k > self._published_k:
            self._publish_state()

    def _on_command(self, msg: JointState) -> None:
        arrived = time.monotonic()  # realtime: the torque applies from here (before validation costs)
        try:
            k = step_index(msg.header.stamp, self.period)
            (tau,) = joint_state_vectors(msg, self.joint_names, ('effort',), 'joint_command')
        except MessageError as exc:
            self._drops(exc.reason, f'joint_command: {exc}')
            return
        if self.clock_mode == 'realtime':
            if k < self._latest_command_k or k > self.k:
                self._drops(
                    'stamp_backwards' if k < self._latest_command_k else 'stamp_future',
                    f'joint_command for step {k} out of order (latest {self._latest_command_k}, now {self.k})',
                )
                return
            if self.command_timeout and self.k - k > self.command_timeout:
                # late: it answers a state the watchdog has given up on (a stall upstream, or of this
                # process with the command queued): the hold stays, as it would have live
                self._drops(
                    'stamp_backwards',
                    f'joint_command for step {k} is stale: {self.k - k} periods old at step {self.k} '
                    f'(command_timeout_periods {self.command_timeout})',
                )
                return
            self._accept_realtime_command(tau, k, arrived)
            return
        if k != self.k or self._published_k != self.k:
            self._drops(
                'stamp_backwards' if k < self.k else 'stamp_future',
                f'joint_command for step {k}, but the plant is at step {self.k}'
                + ('' if self._published_k == self.k else ' (state not published yet)'),
            )
            return
        self.plant.step(tau, self.period)
        self.k += 1
        self._publish_if_due()

    # --- realtime -------------------------------------------------------------------------------
    def _accept_realtime_command(self, tau: np.ndarray, k: int, arrived: float) -> None:
        """A valid command for step ``k`` (<= the current step) that arrived at ``arrived`` (monotonic)."""
        if self._latest_command_k < k == self.k:
            self._pending_offset = arrived - self._published_at
        self._latest_command, self._latest_command_k = tau, k
        if self._hold_reference is not None:
            self._hold_reference = None
            self.get_logger().info(f'command for step {k} arrived: own hold ended')
            self._report()

    def _on_tick(self) -> None:
        wake_ns = time.monotonic_ns()
        offset = None
        if self._published_k >= 0:
            offset = self._pending_offset
            self._run_period(offset)
            self._pending_offset = None
            self.k += 1
            due = (wake_ns - self._start_ns) // self._period_ns  # the grid step this tick belongs to
            if self.k < due:
                self._catch_up(due - self.k)
        else:
            self._start_ns = wake_ns
        self._publish_state()
        assert self._timing is not None and self._timer is not None  # realtime: both exist
        log = self._timing.log
        if self._timing_row is not None:  # the previous state's row: its command latency is now known
            log.add(*self._timing_row, math.nan if offset is None else offset)
        self._timing_row = (
            float(self.k),
            wake_ns * 1e-9,
            log.period_since_last(wake_ns),
            (wake_ns - self._start_ns - self.k * self._period_ns) * 1e-9,
        )
        if self.realtime_steps and self.k >= self.realtime_steps:
            self._timer.cancel()
            self.finished = True
            self.get_logger().info(f'realtime run done after {self.k} periods')
            self._report()

    def _run_period(self, offset: float | None, timeout: int | None = None) -> None:
        """Period [t_k, t_k+1] under the commands as they arrived (``offset``: when the command for step k
        came after state k was published, None if none did), or under the own hold once the newest
        command is more than ``timeout`` periods old (default ``command_timeout_periods``)."""
        held = self.plant.tau
        new = self._latest_command
        timeout = self.command_timeout if timeout is None else timeout
        if self.command_timeout and self.k - self._latest_command_k > timeout:
            self._own_hold()
        elif new is None:
            self.plant.step(held, self.period)
        elif offset is None:
            self.plant.step(new, self.period)  # no command for this step: keep holding the latest
        else:
            before = min(max(offset, 0.0), self.period)
            if before > 0.0:
                self.plant.step(held, before, self._substeps_for(before))
            if before < self.period:
                self.plant.step(new, self.period - before, self._substeps_for(self.period - before))

    def _catch_up(self, missed: int) -> None:
        """The timer missed ``missed`` ticks (this process or the machine stalled): the arm did not stop
        meanwhile, so each missed period is integrated now, under what the plant would have applied live
        with no command arriving. Up to ``command_timeout_periods`` missed periods (a scheduling hiccup)
        exactly as live: the newest command while within the watchdog's timeout, then the own hold. A longer
        stall: the newest command while at most :data:`CATCH_UP_COMMAND_PERIODS` old, then the own hold (no
        state went out for these periods, so no command can come for them; the watchdog's grace is for a
        late controller). The stamps stay on the wall-clock grid (t_k = k T after the start); the controllers
        see a step jump. Counted in ``stalls``, ``skipped_periods``, ``longest_stall_periods``."""
        self.stalls += 1
        self.longest_stall_periods = max(self.longest_stall_periods, missed)
        held_before = self.held_periods
        # a short stall (a scheduling hiccup under load) runs as live; a long one holds the command briefly
        grace = self.command_timeout
        if missed > self.command_timeout:
            grace = min(self.command_timeout, CATCH_UP_COMMAND_PERIODS)
        for _ in range(missed):
            self._run_period(None, grace)
            self.k += 1
        self.skipped_periods += missed
        held = self.held_periods - held_before
        self.get_logger().warning(
            f'stall: {missed} periods missed before step {self.k}, integrated late '
            f'({missed - held} under the newest command, {held} under the own hold)',
            throttle_duration_sec=1.0,
        )
        self._report()

    # --- output ---------------------------------------------------------------------------------
    def _report(self) -> None:
        if self._status is not None:
            self._status.update()

    def _status_values(self) -> tuple[bool, str, list[tuple[str, str]]]:
        """(degraded, message, counters) for /diagnostics (:mod:`hybrid_common.node_status`)."""
        holding = self._hold_reference is not None
        message = (
            f'own hold: no command since step {self._latest_command_k}'
            if holding
            else f'{self.stalls} stalls, {self.skipped_periods} periods integrated late'
        )
        values = [
            ('step', str(self.k)),
            ('holding', str(holding).lower()),
            ('stalls', str(self.stalls)),
            ('skipped_periods', str(self.skipped_periods)),
            ('longest_stall_periods', str(self.longest_stall_periods)),
            ('held_periods', str(self.held_periods)),
            ('dropped', str(self._drops.total)),
        ]
        values += [(f'dropped_{r}', str(n)) for r, n in self._drops.by_reason.items()]
        return holding, message, values

    def destroy_node(self) -> None:
        if self._status is not None:
            self._status.flush()  # the final counters reach the recorder
        super().destroy_node()

    def _publish_state(self) -> None:
        if self.interface_profile == 'ros2_control':
            self._publish_ros2_control_state()
            return
        # joint_states first: it starts the sensor -> controller chain (on the MuJoCo plant the raw
        # F/T reading right after it does), and the state -> command latency (realtime) is counted from here.
        p = self.plant
        stamp = step_stamp(self.k, self.period)
        self._state_pub.publish(self._state_msg.fill(stamp, p.q, p.qd, p.tau))
        self._published_k = self.k
        self._published_at = time.monotonic()
        if self._sensor_pub is not None:
            raw = self._sensor_msg  # reused (rclpy serializes on publish)
            raw.header.stamp = stamp
            set_wrench(raw.wrench, p.sensor_wrench())  # type: ignore[attr-defined]  # the MuJoCo plant's
            self._sensor_pub.publish(raw)
        full, point = self._full_msg, self._full_msg.points[0]
        full.header.stamp = stamp
        point.positions = float_array(p.q)
        point.velocities = float_array(p.qd)
        point.accelerations = float_array(p.measured_acceleration())
        point.effort = float_array(p.tau)
        self._full_pub.publish(full)

    def _substeps_for(self, duration: float) -> int:
        """RK4 sub-steps for part of a period: no sub-step longer than the configured T / substeps."""
        return max(1, math.ceil(duration / self.period * self.plant_substeps - 1e-9))

    def _own_hold(self) -> None:
        """Command watchdog (realtime): one period under the plant's own joint hold."""
        p = self.plant
        if self._hold_reference is None:
            self._hold_reference = p.q.copy()
            self.get_logger().warning(
                f'no command since step {self._latest_command_k} ({self.command_timeout} '
                "periods): applying the plant's own hold until a command arrives"
            )
            self._report()
        p.step(joint_hold_torque(self.model, self._hold_data, p.q, p.qd, self._hold_reference), self.period)
        self.held_periods += 1


def sensor_frame_id(source: Mapping[str, Any]) -> str:
    """The scenario's ``sensor.frame_id`` (default :data:`~hybrid_common.validation.SENSOR_FRAME_ID`).

    The rest of the ``sensor`` section is the wall sensor's (``wall_sensor.sensor.SensorConfig``, which
    this package does not import); the frame is checked the same way here."""
    sensor = as_mapping(source.get('sensor', {}), 'sensor')
    frame = sensor.get('frame_id', SENSOR_FRAME_ID)
    if not isinstance(frame, str) or not frame:
        raise ConfigError(f'sensor.frame_id: expected a non-empty string, got {frame!r}')
    return frame


def main(args: list[str] | None = None) -> int:
    return run_node(PlantNode, args, done=lambda node: isinstance(node, PlantNode) and node.finished)


if __name__ == '__main__':
    raise SystemExit(main())
