"""The coordinator: the single ``/clock`` publisher of a graph run (DESIGN section 8).

    python -m arm_sim.clock_node --ros-args -p period:=0.01 -p steps:=2000 \\
        -p plants:="['leader', 'follower']" -p recorder:=true

Parameters (read-only, validated at start-up; unknown ones or a wrong type are refused, naming the key)
    ``period`` (double, s)               control period T (must equal the scenario's)
    ``steps`` (int >= 1)                 control steps to run (t_0 .. t_{steps-1} are answered)
    ``plants`` (string[])                namespaces of the plants ('leader', '/follower', ...)
    ``leader`` (string)                  which of them is the leader (default 'leader'); the others are followers
    ``leader_acceleration`` (string)     the follower controllers' q̈_l source, 'measured' (default) or
                                         'estimated' (whether they read ``/<leader>/joint_state_full``)
    ``recorder`` (bool)                  a recorder is part of the graph (default false): wait for it too
    ``plant_engine`` (string)            the plants' engine, 'builtin' (default) or 'mujoco' (the MuJoCo
                                         follower plants publish ``ft_sensor_raw``, which the wrist sensors
                                         read instead of ``joint_states``): which readers to wait for
    ``clock_mode`` (string)              'lockstep' (default) or 'realtime' (see below)
    ``start_barrier`` (bool)             wait until every node of the graph has passed the start barrier
                                         (:mod:`hybrid_common.start_barrier`; default false; the graph runner
                                         sets it, the nodes then get the graph from ``HYBRID_GRAPH``)
    ``startup_timeout_s`` (double)       fail if the graph is not ready within this wall time (0 = never)
    ``step_timeout_s`` (double)          lockstep: fail if one step does not complete within this wall time
                                         (0 = never)

Start-up (both modes): a wall-clock timer polls, without blind sleeps, until ``/clock`` has as many
matched subscriptions as the graph specification (:mod:`hybrid_common.graph`) lists readers (every
plant, and the recorder), every topic of the loop's data path (states, accelerations, raw F/T readings
of a MuJoCo plant, wrenches, commands) has as many subscriptions as it lists readers (as this node's
graph view counts them), every ``<plant>/joint_states`` has a publisher (the plant is up), every
``<plant>/joint_command`` subscription of this node is matched to a publisher (the plant's controller is
up) and, with ``start_barrier``, every node of the graph has passed the start barrier (each writer and
reader matched from its own side: the only proof that the first sample reaches every reader, the
per-step topics being volatile). Then it publishes ``/clock`` = t_0.

Lockstep protocol (see also :mod:`arm_sim.plant_node`)
    Step k: the plants publish their state t_k, the controllers answer with commands stamped t_k;
    this node subscribes to every ``<plant>/joint_command`` and, once each plant's command stamped
    t_k has arrived, publishes ``/clock`` = t_{k+1}. (A plant that sees the clock before the command
    publishes its next state as soon as it has stepped.) Commands for any other step are ignored
    here; the plants drop and count them. After ``steps`` steps it publishes the final clock
    t_steps, logs 'lockstep done' and sets ``done``; run as a process it then exits 0.
    Failure: if start-up or a step exceeds its timeout it logs which plant's command (or which
    start-up condition) is missing and at which step, sets ``failed`` and ``done`` and exits 1.

Realtime (``clock_mode: realtime``)
    t_0 is the common start signal of the plants' wall-clock timers; from then on ``/clock`` is
    published **continuously at the control rate**, t_k = k T at the wall-clock instant start + k T
    (the schedule the plants stamp their states on; a late tick publishes the newest t_k, skipped
    ones are not sent), so ``ros2 topic echo /clock`` and a node run with ``use_sim_time`` see time
    advance. After ``steps`` periods it publishes t_steps, logs 'realtime clock done' and sets ``done``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from hybrid_common.graph import (
    ACCELERATION_SOURCES,
    CLOCK,
    CLOCK_MODES,
    COORDINATOR,
    JOINT_COMMAND,
    JOINT_STATES,
    PLANT_ENGINES,
    GraphOptions,
    expected_readers,
    graph_topics,
)
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import declare, reject_unknown_parameters, require
from hybrid_common.stamps import period_ns, step_index, step_stamp
from hybrid_common.start_barrier import START_BARRIER_TOPIC, GraphDescription
from hybrid_common.validation import MessageError
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

POLL_PERIOD_S = 0.02  # start-up polling and watchdog, wall clock
REANNOUNCE_AFTER_S = 0.2  # repeat the current clock when no step has completed for this long


class LockstepClock(Node):
    """Publishes /clock: lockstep, t_{k+1} when every plant's command for step k has arrived; realtime,
    t_0 as the start signal and then t_k on the wall-clock schedule."""

    def __init__(self, node_name: str = COORDINATOR, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        leader, options = self._declare_parameters()
        followers = tuple(p.strip('/') for p in self.plants if p != leader)
        topics = graph_topics(leader, followers, options)
        self.expected_clock_subscribers = len(topics[CLOCK.name].readers)
        self.expected_subscribers = expected_readers(topics)  # the loop's data topics: readers per topic
        graph = GraphDescription(leader.strip('/'), followers, options)
        self.barrier_nodes = graph.barrier_nodes() if self.start_barrier else []

        self.k = -1  # the step announced on /clock; -1 before t_0
        self.done = False
        self.failed: str | None = None
        self.exit_status = 0
        self.wall_time_s: float | None = None
        self._answered: set[str] = set()
        self._created = time.monotonic()
        self._started = self._created  # t_0 published (set then)
        self._start_ns = 0  # monotonic ns of t_0 (realtime: the origin of the schedule)
        self._last_progress = self._created
        self._last_announce = self._created

        self._clock_pub = self.create_publisher(CLOCK.msg_type, CLOCK.name, CLOCK.profile)
        self._command_subs = {
            ns: self.create_subscription(
                JOINT_COMMAND.msg_type,
                JOINT_COMMAND.in_namespace(ns),
                self._command_callback(ns),
                JOINT_COMMAND.reader_profile(COORDINATOR),
            )
            for ns in self.plants
        }
        self._timer = self.create_timer(POLL_PERIOD_S, self._on_poll)
        self._schedule: Timer | None = None  # realtime: /clock at the control rate
        self._period_ns = period_ns(self.period)
        self.get_logger().info(
            f'{self.clock_mode} clock: {self.steps} steps of {self.period} s for {self.plants}; '
            f'waiting for {self.expected_clock_subscribers} /clock subscribers'
            + (f' and {len(self.barrier_nodes)} nodes at the start barrier' if self.barrier_nodes else '')
        )

    def _declare_parameters(self) -> tuple[str, GraphOptions]:
        """Declare and validate the parameters; (the leader's namespace, the graph's options)."""
        self.period = declare(self, 'period', 0.01, 'Control period T [s]; must equal the scenario control_period_s')
        self.steps = declare(self, 'steps', 1, 'Number of control steps to run (t_0 .. t_{steps-1})')
        plants = declare(self, 'plants', ['leader', 'follower'], 'Namespaces of the plants to keep in lockstep')
        leader = declare(self, 'leader', 'leader', 'Which plant namespace is the leader (the others are followers)')
        acceleration = declare(
            self,
            'leader_acceleration',
            'measured',
            "The follower controllers' leader acceleration source: 'measured' or 'estimated'",
        )
        recorder = declare(self, 'recorder', False, 'A recorder is part of the graph: wait for its subscriptions too')
        engine = declare(
            self, 'plant_engine', 'builtin', "The plants' engine, 'builtin' or 'mujoco' (which readers to wait for)"
        )
        self.startup_timeout = declare(self, 'startup_timeout_s', 60.0, 'Fail if the graph is not ready in this time')
        self.step_timeout = declare(self, 'step_timeout_s', 10.0, 'Fail if one step takes longer than this (wall)')
        self.clock_mode = declare(
            self,
            'clock_mode',
            'lockstep',
            "'lockstep' (advance on every command) or 'realtime' (t_0 starts the plants, then /clock at the rate)",
        )
        self.start_barrier = declare(
            self, 'start_barrier', False, 'Wait until every node of the graph has passed the start barrier'
        )
        reject_unknown_parameters(self)
        require(isinstance(self.period, float), 'period', f'expected a double, got {self.period!r}')
        try:
            period_ns(self.period)
        except ValueError as exc:
            require(False, 'period', str(exc))
        require(self.steps >= 1, 'steps', f'expected an integer >= 1, got {self.steps}')
        require(
            len(plants) >= 1 and all(isinstance(p, str) and p.strip('/') for p in plants),
            'plants',
            f'expected a non-empty list of namespaces, got {list(plants)!r}',
        )
        self.plants = ['/' + p.strip('/') for p in plants]
        require(len(set(self.plants)) == len(self.plants), 'plants', f'duplicate namespace in {self.plants}')
        leader = '/' + leader.strip('/')
        require(leader in self.plants, 'leader', f'expected one of the plants {self.plants}, got {leader!r}')
        require(
            acceleration in ACCELERATION_SOURCES,
            'leader_acceleration',
            f'expected one of {list(ACCELERATION_SOURCES)}, got {acceleration!r}',
        )
        require(engine in PLANT_ENGINES, 'plant_engine', f'expected one of {list(PLANT_ENGINES)}, got {engine!r}')
        require(self.startup_timeout >= 0, 'startup_timeout_s', f'expected >= 0, got {self.startup_timeout}')
        require(self.step_timeout >= 0, 'step_timeout_s', f'expected >= 0, got {self.step_timeout}')
        require(
            self.clock_mode in CLOCK_MODES,
            'clock_mode',
            f'expected one of {list(CLOCK_MODES)}, got {self.clock_mode!r}',
        )
        return leader, GraphOptions(self.clock_mode, acceleration, recorder, engine)

    def missing(self) -> list[str]:
        """Start-up conditions not yet met (empty when the graph is ready)."""
        out = []
        for topic, count in self.expected_subscribers.items():
            n = self.count_subscribers(topic)
            if n < count:
                out.append(f'{topic} has {n} of {count} subscribers')
        n = self._clock_pub.get_subscription_count()
        if n < self.expected_clock_subscribers:
            out.append(f'{CLOCK.name} has {n} of {self.expected_clock_subscribers} subscribers')
        for ns, sub in self._command_subs.items():
            if self.count_publishers(JOINT_STATES.in_namespace(ns)) < 1:
                out.append(f'no publisher on {ns}/joint_states (plant {ns} not up)')
            if sub.get_publisher_count() < 1:
                out.append(f'no publisher on {ns}/joint_command (controller of {ns} not up)')
        if self.barrier_nodes:
            passed = {
                f'{i.node_namespace.rstrip("/")}/{i.node_name}'.strip('/')
                for i in self.get_subscriptions_info_by_topic(START_BARRIER_TOPIC)
            }
            waiting = [n for n in self.barrier_nodes if n not in passed]
            if waiting:
                out.append(f'nodes not past the start barrier (see their logs): {waiting}')
        return out

    def _on_poll(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if self.k < 0:
            missing = self.missing()
            if not missing:
                self._start()
            elif self.startup_timeout and now - self._created > self.startup_timeout:
                self._fail(f'graph not ready after {self.startup_timeout} s: ' + '; '.join(missing))
            return
        if self.clock_mode == 'realtime':
            return  # the schedule timer publishes
        if now - self._last_progress > REANNOUNCE_AFTER_S and now - self._last_announce > REANNOUNCE_AFTER_S:
            # Discovery is asymmetric: a plant can be matched as this writer sees it and still miss
            # the sample. Repeating the current step's clock is idempotent for every reader.
            self._last_announce = now
            self._clock_pub.publish(Clock(clock=step_stamp(self.k, self.period)))
        if self.step_timeout and now - self._last_progress > self.step_timeout:
            waiting = [ns for ns in self.plants if ns not in self._answered]
            self._fail(
                f'step {self.k} (t = {self.k * self.period:.3f} s) not completed after {self.step_timeout} s: '
                f'no command stamped t_{self.k} from {waiting}'
            )

    def _start(self) -> None:
        """Everything is matched: t_0 (and, realtime, the schedule of the following clocks)."""
        self._started = self._last_progress = time.monotonic()
        self._start_ns = time.monotonic_ns()
        self.get_logger().info('graph ready: publishing t_0')
        self._publish_clock(0)
        if self.clock_mode == 'realtime':
            self._schedule = self.create_timer(self.period, self._on_schedule)

    def _on_schedule(self) -> None:
        """Realtime: /clock t_k for the newest k of the wall-clock schedule (start + k T); done after ``steps``."""
        if self.done:
            return
        k = min((time.monotonic_ns() - self._start_ns) // self._period_ns, self.steps)
        if k > self.k:
            self._publish_clock(k)
        if self.k >= self.steps:
            assert self._schedule is not None
            self._schedule.cancel()
            self.done = True
            self.wall_time_s = time.monotonic() - self._started
            self.get_logger().info(f'realtime clock done: {self.steps} periods in {self.wall_time_s:.3f} s wall')

    def _command_callback(self, ns: str) -> Callable[[JointState], None]:
        return lambda msg: self._on_command(ns, msg)

    def _on_command(self, ns: str, msg: JointState) -> None:
        if self.done or self.k < 0 or self.clock_mode == 'realtime':
            return
        try:
            k = step_index(msg.header.stamp, self.period)
        except MessageError:
            return  # the plant drops and counts it
        if k != self.k:
            return
        self._answered.add(ns)
        if len(self._answered) == len(self.plants):
            self._answered.clear()
            self._last_progress = time.monotonic()
            self._publish_clock(self.k + 1)
            if self.k >= self.steps:
                self.done = True
                self.wall_time_s = time.monotonic() - self._started
                self.get_logger().info(
                    f'lockstep done: {self.steps} steps ({self.steps * self.period:.3f} s sim) in '
                    f'{self.wall_time_s:.3f} s wall'
                )

    def _publish_clock(self, k: int) -> None:
        self.k = k
        self._clock_pub.publish(Clock(clock=step_stamp(k, self.period)))

    def _fail(self, reason: str) -> None:
        self.failed = reason
        self.exit_status = 1
        self.done = True
        self.get_logger().error(f'lockstep failed: {reason}')

    def destroy_node(self) -> None:
        if self.done and not self.failed:
            self._clock_pub.wait_for_all_acked(Duration(seconds=1.0))  # let the final clock reach the plants
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(LockstepClock, args, done=lambda node: isinstance(node, LockstepClock) and node.done)


if __name__ == '__main__':
    raise SystemExit(main())
