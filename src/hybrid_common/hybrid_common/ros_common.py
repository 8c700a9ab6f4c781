"""What every node of the graph shares: named QoS profiles, exact stamps, message <-> numpy, main().

QoS (defined once here; every publisher and subscription of the graph uses one of these names)
--------------------------------------------------------------------------------------------
The lockstep loop (DESIGN section 8) only makes progress when every message of a step arrives, and
the graph must reproduce the headless loop bit for bit, so the data path may not lose a sample:

``STATE_QOS``, ``COMMAND_QOS``, ``SENSOR_QOS``
    reliable, keep-last 10, **transient-local**. Reliable because a lost state, wrench or command
    would stall lockstep (nothing is ever re-sent). Depth ``HISTORY_DEPTH`` (1000 samples = 10 s of
    sim time) because a reliable KEEP_LAST *writer* only re-sends what is still in its history: the
    loop's own readers are at most one step behind, but the recorder is outside the loop and may
    lag by hundreds of steps on a busy machine; with depth 10 it silently lost samples. Realtime
    controllers read with depth 1 (:func:`latest_only`), so they never work through a backlog.
    Transient-local because discovery between two processes is pairwise: the coordinator seeing
    every node matched *to itself* does not prove that
    e.g. the follower controller is already matched to the leader plant when state t_0 goes out; with
    transient-local the late-matched reader still receives it from the writer's history (samples a
    node already processed are ignored by stamp). A transient-local reader is incompatible with a
    volatile writer, so a foreign publisher on these topics must also be transient-local.
    ``SENSOR_QOS`` is deliberately *not* rclpy's ``qos_profile_sensor_data`` (best effort): the
    simulated wrist sensor is part of the deterministic loop.
``CLOCK_QOS``
    the coordinator's writer: reliable, transient-local, history ``HISTORY_DEPTH``. The coordinator
    publishes t_0 once the /clock subscriptions are matched *as it sees them*; discovery is
    asymmetric, so a reader (seen on a loaded machine: the recorder) can still miss the first
    samples - transient-local history lets the recorder, which reads transient-local, still get
    them. A transient-local writer is compatible with volatile and best-effort readers too,
    including rclpy's own ``/clock`` subscription of nodes run with ``use_sim_time``. The plants read
    volatile (``CLOCK_READER_QOS``) so that any clock source matches them; a plant that missed a
    clock sample gets it again from the coordinator's re-announcement (it repeats the current
    step's clock when nothing has moved for 0.2 s; a repeated stamp is idempotent).
``STATUS_QOS``
    reliable, transient-local, writer history ``HISTORY_DEPTH``: the status is part of a run's
    record (the bag analysis reads F_d from it). With depth 10 a recorder that lagged on a busy
    machine lost some (seen: 194 of 200 steps); volatile, a recorder that the status writer matched
    a few steps late lost the first ones (seen: steps 0-24). A transient-local writer still
    matches volatile readers (``ros2 topic echo``).
``TARGET_QOS``
    reliable, keep-last 10, volatile: operator input, compatible with any peer.

Time
----
Stamps are integer nanoseconds on the control grid, ``t_k = k * period_ns`` with
``period_ns = round(period * 1e9)``, so a stamp names its step exactly (:func:`step_index`) and two
nodes never disagree by a rounding error. Numerical code uses ``k * period`` (a float), exactly as
the headless loop does, never the stamp converted back to seconds.
"""

from __future__ import annotations

import array
import gc
import math
import os
import signal
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hybrid_common import validation
from hybrid_common.loop_timing import PUBLISH_EVERY_S, RT_PRIORITY_ENV, LoopTimingLog, layout_label
from hybrid_common.validation import DROP_REASONS, MessageError, StepReference, new_counts, step_of

__all__ = ['DROP_REASONS', 'MessageError']  # re-exported: the nodes import them from here

HISTORY_DEPTH = 1000
"""Writer history of the data topics (see the module docstring)."""

STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``joint_states`` and ``joint_state_full`` (see the module docstring for the reasons)."""

COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``joint_command``: same guarantees as the state; the coordinator listens here too."""

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``wrench`` of the simulated wrist sensor: part of the deterministic loop, so reliable."""

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``/clock``: reliable, transient-local writer history (see the module docstring)."""

CLOCK_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
"""How the plants read /clock: volatile, so any clock source matches (``ros2 bag play --clock``)."""

STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Health and analysis topics (``/follower/status``, ``*_loop_timing``)."""

TARGET_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""Operator input (``/follower/target_wrench``): volatile so any publisher is compatible."""

CLOCK_TOPIC = '/clock'


def latest_only(profile: QoSProfile) -> QoSProfile:
    """``profile`` with history depth 1, for subscriptions in realtime mode.

    In realtime a controller must act on the newest state, never work through a backlog of stale
    ones (a queue of 10 would add up to 100 ms of delay after a hiccup). Depth does not affect QoS
    compatibility, so these readers still match the graph's writers.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=profile.reliability,
                      durability=profile.durability)


class ParameterError(ValueError):
    """A node parameter is invalid at start-up; the message starts with the parameter's name."""


# --- time ------------------------------------------------------------------------------------

def period_ns(period: float) -> int:
    """The control period in integer nanoseconds (``round(period * 1e9)``, must be >= 1)."""
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ValueError(f'period: expected a positive number of seconds, got {period!r}')
    ns = round(period * 1e9)
    if ns < 1:
        raise ValueError(f'period: {period} s is shorter than 1 ns')
    return ns


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds (:class:`MessageError` ``stamp_off_grid`` if malformed)."""
    return validation.stamp_ns(stamp.sec, stamp.nanosec)


def step_stamp(k: int, period: float) -> Time:
    """The stamp of control step ``k``: exactly ``k * period_ns`` nanoseconds."""
    return stamp_from_ns(k * period_ns(period))


def step_index(stamp: Time, period: float) -> int:
    """The control step a stamp names. Raises :class:`MessageError` if it is not on the grid."""
    return validation.step_of(stamp_to_ns(stamp), period_ns(period))


def step_time(k: int, period: float) -> float:
    """t_k as the numerical code uses it: ``k * period``, the same float the headless loop uses."""
    return k * period


# --- messages <-> numpy ------------------------------------------------------------------------

def float_array(values: np.ndarray | Sequence[float]) -> array.array:
    """A float64 ``array.array`` for a ``float64[]`` message field (one memory copy, bit-exact)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).tobytes())


def joint_state(stamp: Time, names: Sequence[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None) -> JointState:
    """A new JointState (a node that publishes every step reuses one: :class:`JointStateWriter`)."""
    return JointStateWriter(names).fill(stamp, position, velocity, effort)


class JointStateWriter:
    """One reused JointState for a publisher that sends the same joint names every step.

    rclpy serializes a message inside ``publish()``, so the object can be refilled for the next
    step; building a new JointState (header, name list) costs more than the controller's own math.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.msg = JointState()
        self.msg.name = list(names)

    def fill(self, stamp: Time, position: np.ndarray | None = None, velocity: np.ndarray | None = None,
             effort: np.ndarray | None = None) -> JointState:
        msg = self.msg
        msg.header.stamp = stamp
        msg.position = float_array(position) if position is not None else array.array('d')
        msg.velocity = float_array(velocity) if velocity is not None else array.array('d')
        msg.effort = float_array(effort) if effort is not None else array.array('d')
        return msg


def check_names(msg: JointState, names: Sequence[str]) -> None:
    """Joint names, when given, must be ours in our order (an empty list means 'in order')."""
    if len(msg.name) and list(msg.name) != list(names):
        raise MessageError('names', f'joint names {list(msg.name)} differ from the expected {list(names)}')


def joint_state_vectors(msg: JointState, names: Sequence[str], fields: Sequence[str],
                        what: str = 'joint_states') -> list[np.ndarray]:
    """The requested fields of a JointState, validated and reordered by joint name (see ``validation``)."""
    out = validation.joint_vectors(msg.name, {f: getattr(msg, f) for f in fields}, names, what)
    return [out[f] for f in fields]


def wrench_vector(wrench: Any) -> np.ndarray:
    """geometry_msgs/Wrench -> [fx, fy, fz, mx, my, mz]."""
    f, m = wrench.force, wrench.torque
    return np.array([f.x, f.y, f.z, m.x, m.y, m.z], dtype=np.float64)


def set_wrench(wrench: Any, values: np.ndarray) -> None:
    """[fx, fy, fz, mx, my, mz] -> geometry_msgs/Wrench (in place)."""
    v = [float(x) for x in values]
    wrench.force.x, wrench.force.y, wrench.force.z = v[0], v[1], v[2]
    wrench.torque.x, wrench.torque.y, wrench.torque.z = v[3], v[4], v[5]


# --- dropped messages ---------------------------------------------------------------------------

class CountsDrops:
    """Mixin for nodes holding a :class:`DropCounter` in ``self._drops``: ``dropped``, ``dropped_by_reason``."""

    _drops: DropCounter

    @property
    def dropped(self) -> int:
        return self._drops.total

    @property
    def dropped_by_reason(self) -> dict[str, int]:
        return dict(self._drops.by_reason)


def declare_graph_node(node: Node, default_namespace: str, joint_count: int) -> tuple[str, str, list[str]]:
    """The parameters every state-driven node shares: ``scenario_file``, ``clock_mode`` and
    ``joint_name_prefix``; validated (unknown parameters refused). Returns (scenario_file,
    clock_mode, the expected joint names)."""
    scenario_file = declare(node, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
    clock_mode = declare(node, 'clock_mode', 'lockstep',
                         "'lockstep' or 'realtime' (realtime: act on the newest input only)")
    prefix = declare(node, 'joint_name_prefix', '', "Expected joint names <prefix>1..6 ('' = '<ns>_joint_')")
    require(clock_mode in ('lockstep', 'realtime'), 'clock_mode',
            f"expected 'lockstep' or 'realtime', got {clock_mode!r}")
    reject_unknown_parameters(node)
    ns = node.get_namespace().strip('/').rsplit('/', 1)[-1] or default_namespace
    return scenario_file, clock_mode, [f'{prefix or ns + "_joint_"}{i}' for i in range(1, joint_count + 1)]


class DropCounter:
    """Counts dropped messages per reason (:data:`DROP_REASONS`) and logs them, throttled per reason.

    ``total`` and ``by_reason`` are what the nodes expose (``node.dropped``, ``node.dropped_by_reason``).
    The first drop of each reason is logged at once, later ones at most every ``throttle_s`` seconds,
    with the running count of that reason.
    """

    def __init__(self, logger: Any, throttle_s: float = 1.0) -> None:
        self.logger = logger
        self.throttle_s = throttle_s
        self.total = 0
        self.by_reason = new_counts()
        self._logged: dict[str, float] = {}

    def __call__(self, reason: str, detail: str) -> None:
        if reason not in self.by_reason:
            raise ValueError(f'unknown drop reason {reason!r}')
        self.total += 1
        self.by_reason[reason] += 1
        now = time.monotonic()
        last = self._logged.get(reason)
        if last is None or now - last >= self.throttle_s:
            self._logged[reason] = now
            self.logger.warning(f'dropped [{reason}] ({self.by_reason[reason]} for this reason, '
                                f'{self.total} in all): {detail}')

    def exc(self, exc: MessageError) -> None:
        self(exc.reason, str(exc))


# --- parameters --------------------------------------------------------------------------------

MAX_LEAD_PERIODS = 10
"""A state stamped further ahead than this of the newest accepted step is 'stamp_future'."""


class StateInput:
    """The joint states of one arm for a node that answers each exactly once, in stamp order (the
    leader controller, the wrist sensor): :meth:`accept` gives the step and (q, q̇) of a state, or
    None after counting why it was dropped (not newer than the last one, more than
    :data:`MAX_LEAD_PERIODS` ahead, malformed; see :mod:`hybrid_common.validation`)."""

    def __init__(self, period_ns: int, realtime: bool, joint_names: Sequence[str], drops: DropCounter) -> None:
        self.period_ns = period_ns
        self.joint_names = joint_names
        self.last_k = -1
        self._reference = StepReference(period_ns, realtime)
        self._drops = drops

    def accept(self, msg: JointState) -> tuple[int, np.ndarray, np.ndarray] | None:
        try:
            k = step_of(stamp_to_ns(msg.header.stamp), self.period_ns, 'joint_states', last=self.last_k,
                        reference=self._reference.current(time.monotonic_ns()), max_lead=MAX_LEAD_PERIODS)
            q, qd = joint_state_vectors(msg, self.joint_names, ('position', 'velocity'))
        except MessageError as exc:
            self._drops.exc(exc)
            return None
        self._reference.observe(k, time.monotonic_ns())
        self.last_k = k
        return k, q, qd


def declare(node: Node, name: str, default: Any, description: str, read_only: bool = True,
            dynamic_typing: bool = False) -> Any:
    """Declare one parameter with a description and return its value (override or default).

    ``dynamic_typing``: accept any type (e.g. an integer for a double) and leave the check to the
    node's own validation, which names the expected form.
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic_typing)
    return node.declare_parameter(name, default, descriptor).value


def require(condition: bool, name: str, message: str) -> None:
    """Start-up validation: raise :class:`ParameterError` naming the parameter."""
    if not condition:
        raise ParameterError(f"parameter '{name}': {message}")


def reject_unknown_parameters(node: Node) -> None:
    """Refuse to start on a parameter override (``-p``, ``--params-file``, ``parameter_overrides``)
    that this node does not declare: a typo must not be silently ignored.

    Call it after every ``declare``. Note that a ``/**`` (wildcard) section of a parameter file
    applies to every node, so it may only hold keys every node that reads the file declares.
    """
    declared = set(node._parameters)  # rclpy keeps declared parameters here (no public accessor)
    overrides = getattr(node, '_parameter_overrides', {})  # likewise for the overrides
    unknown = sorted(set(overrides) - declared)
    if unknown:
        raise ParameterError(f"parameter '{unknown[0]}': unknown to node {node.get_name()!r} "
                             f'(it accepts {sorted(declared - {"use_sim_time"})})')


def one_line(text: object) -> str:
    """An error message on one line (YAML and rcl errors span several)."""
    return ' '.join(str(text).split())


# --- main() ------------------------------------------------------------------------------------

LOOP_TIMING_TOPIC = 'loop_timing'


class LoopTimingPublisher:
    """Publishes a realtime node's :class:`hybrid_common.loop_timing.LoopTimingLog` on ``loop_timing``.

    std_msgs/Float64MultiArray, ``STATUS_QOS``, about once a second and on :meth:`flush`: dim[0] =
    'cycle' (rows), dim[1] = the column names joined by '|' (``hybrid_common.loop_timing``), data row-major.
    """

    def __init__(self, node: Node, fields: tuple[str, ...], topic: str = LOOP_TIMING_TOPIC) -> None:
        self.log = LoopTimingLog(fields)
        self._label = layout_label(fields)
        self._pub = node.create_publisher(Float64MultiArray, topic, STATUS_QOS)
        self._timer = node.create_timer(PUBLISH_EVERY_S, self.publish)

    def answered(self, k: int, start_ns: int) -> None:
        """A controller/sensor cycle: step ``k``'s callback started at ``start_ns`` and has just published."""
        log = self.log
        log.add(float(k), start_ns * 1e-9, log.period_since_last(start_ns), (time.monotonic_ns() - start_ns) * 1e-9)

    def publish(self) -> None:
        rows = self.log.drain()
        if not rows.size:
            return
        n, m = rows.shape
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label='cycle', size=n, stride=n * m),
                          MultiArrayDimension(label=self._label, size=m, stride=m)]
        msg.data = float_array(rows.ravel())
        self._pub.publish(msg)

    def flush(self, timeout_s: float = 1.0) -> None:
        """Publish what is left and wait (bounded) until the subscribers have it (node shutdown)."""
        self._timer.cancel()
        self.publish()
        self._pub.wait_for_all_acked(Duration(seconds=timeout_s))


class FlushesLoopTiming:
    """Mixin for a node with a ``_timing`` (:class:`LoopTimingPublisher`, or None outside realtime):
    the rows not yet published go out, and are waited for, when the node is destroyed. List it
    before ``Node`` in the bases."""

    _timing: LoopTimingPublisher | None = None

    def destroy_node(self) -> None:
        if self._timing is not None:
            self._timing.flush()
        super().destroy_node()


def tune_process(logger: Any) -> None:
    """Once the node is built: freeze the heap for the garbage collector, optionally SCHED_FIFO.

    ``gc.freeze()`` moves every object that exists now (modules, the model, rclpy) out of the
    collector's generations: a full collection of such a process otherwise scans ~40k objects and
    stalls it for ~10 ms, which in realtime shows up as a missed period. With ``HYBRID_RT_PRIORITY``
    = 1..99 in the environment every thread of the process (the executor and the middleware's
    threads) is switched to SCHED_FIFO at that priority, as ``chrt -f`` would do; without the
    privilege it logs a warning and runs on at normal priority. Any other value refuses to start.
    """
    gc.collect()
    gc.freeze()
    value = os.environ.get(RT_PRIORITY_ENV, '').strip()
    if not value or value == '0':
        return
    try:
        priority = int(value)
    except ValueError:
        priority = -1
    if not 1 <= priority <= 99:
        raise ParameterError(f'{RT_PRIORITY_ENV}: expected an integer 0..99 (0 = normal scheduling), got {value!r}')
    try:
        for tid in os.listdir('/proc/self/task'):
            try:
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                pass  # the thread ended meanwhile
    except (PermissionError, AttributeError, OSError) as exc:
        logger.warning(f'{RT_PRIORITY_ENV}={priority}: cannot switch to SCHED_FIFO ({exc}); normal scheduling')
        return
    logger.info(f'SCHED_FIFO priority {priority} on every thread of the process')


EXECUTORS = ('single', 'events')


def make_executor(kind: str | None = None) -> Executor:
    """The executor every node process spins: created once (``rclpy.spin_once(node)`` adds and
    removes the node on each call, which costs more than the callbacks here).

    Default: rclpy's C++ ``EventsExecutor`` (``rclpy.experimental``, shipped with Jazzy), which
    runs the lockstep graph about 1.6x faster than ``SingleThreadedExecutor`` with bit-identical
    results (callbacks run one at a time either way). ``HYBRID_EXECUTOR=single`` selects the
    standard executor, should the experimental one misbehave on another install.
    """
    kind = kind or os.environ.get('HYBRID_EXECUTOR', 'events')
    if kind not in EXECUTORS:
        raise ValueError(f'HYBRID_EXECUTOR: expected one of {list(EXECUTORS)}, got {kind!r}')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


class StopRequest:
    """SIGINT/SIGTERM set a flag that the spin loop checks between ``spin_once`` calls.

    rclpy's own handlers (which shut the context down from inside the signal) are not installed:
    with the EventsExecutor that path occasionally left a node waiting past the orchestrator's grace
    period. A flag checked at least every ``spin_once`` timeout (0.1 s) stops every node promptly.
    """

    def __init__(self) -> None:
        self.signal: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._set)

    def _set(self, signum: int, _frame: Any) -> None:
        self.signal = signum

    def __bool__(self) -> bool:
        return self.signal is not None


def init_rclpy(args: list[str] | None) -> StopRequest:
    """``rclpy.init`` without rclpy's signal handlers, and our :class:`StopRequest` instead."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return StopRequest()


def release(executor: Executor | None, node: Node | None) -> None:
    """Detach the node from its executor, shut the executor down, then destroy the node (destroying
    a node the EventsExecutor still holds could block past the orchestrator's grace period)."""
    if executor is not None:
        if node is not None:
            executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()


def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             done: Callable[[Node], bool] | None = None) -> int:
    """The ros2/demos ``main()`` idiom, shared by every node of the graph; returns the exit status.

    A ROS argument or parameter file rcl cannot parse, a ``ValueError`` while the node is constructed
    (:class:`ParameterError`, ``ConfigError``, an unreachable initial pose) or an rclpy
    ``ParameterException`` (e.g. an override of the wrong type) is logged on one line and gives
    status 1: the node refuses to start. The node then spins until shut down, or until
    ``done(node)`` is true (status ``node.exit_status``). A ``PlantDivergedError`` (an
    ``ArithmeticError``) while spinning is logged and gives status 1. Finally the node is destroyed
    and rclpy shut down. Console scripts pass the returned status to ``sys.exit`` (setuptools'
    wrapper does ``sys.exit(main())``).
    """
    logger = rclpy.logging.get_logger(getattr(factory, '__name__', 'node'))
    try:
        stop = init_rclpy(args)
    except Exception as exc:  # rclpy raises RCLError (not exported) for unparsable arguments / files
        logger.fatal(f'refusing to start: cannot parse the ROS arguments: {one_line(exc)}')
        return 1
    node = None
    executor = None
    try:
        try:
            node = factory()
            tune_process(node.get_logger())
        except (ValueError, ParameterException) as exc:
            logger.fatal(f'refusing to start: {one_line(exc)}')
            return 1
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and not stop and not (done is not None and done(node)):
            executor.spin_once(timeout_sec=0.1)
        return int(getattr(node, 'exit_status', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except ArithmeticError as exc:
        logger.fatal(f'{type(exc).__name__}: {exc}')
        return 1
    finally:
        release(executor, node)
        rclpy.try_shutdown()
