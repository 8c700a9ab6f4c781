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
    reliable, keep-last 10, volatile. The coordinator only publishes t_0 after the plants' /clock
    subscriptions are matched (it polls the match count), so no history is needed; volatile keeps the
    publisher compatible with every subscriber, including rclpy's own best-effort ``/clock``
    subscription of nodes run with ``use_sim_time``.
``STATUS_QOS``, ``TARGET_QOS``
    reliable, keep-last 10, volatile: diagnostics and operator input, compatible with any peer.

Time
----
Stamps are integer nanoseconds on the control grid, ``t_k = k * period_ns`` with
``period_ns = round(period * 1e9)``, so a stamp names its step exactly (:func:`step_index`) and two
nodes never disagree by a rounding error. Numerical code uses ``k * period`` (a float), exactly as
the headless loop does, never the stamp converted back to seconds.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from arm_sim.robot_config import N_JOINTS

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

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""``/clock``: reliable, volatile (the coordinator waits for matched subscribers before t_0)."""

STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""Health and analysis topics (``/follower/status``)."""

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


class MessageError(ValueError):
    """An incoming message is malformed (wrong length, non-finite value, off-grid stamp)."""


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
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def step_stamp(k: int, period: float) -> Time:
    """The stamp of control step ``k``: exactly ``k * period_ns`` nanoseconds."""
    return stamp_from_ns(k * period_ns(period))


def step_index(stamp: Time, period: float) -> int:
    """The control step a stamp names. Raises :class:`MessageError` if it is not on the grid."""
    ns, pns = stamp_to_ns(stamp), period_ns(period)
    k, rem = divmod(ns, pns)
    if rem:
        raise MessageError(f'stamp {ns} ns is not a multiple of the control period ({pns} ns)')
    return k


def step_time(k: int, period: float) -> float:
    """t_k as the numerical code uses it: ``k * period``, the same float the headless loop uses."""
    return k * period


# --- messages <-> numpy ------------------------------------------------------------------------

def float_array(values: np.ndarray | Sequence[float]) -> array.array:
    """A float64 ``array.array`` for a ``float64[]`` message field (one memory copy, bit-exact)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).tobytes())


def as_vector(field: Any, length: int = N_JOINTS, what: str = 'vector') -> np.ndarray:
    """A message ``float64[]`` field as a float64 array; :class:`MessageError` unless ``length`` finite values."""
    out = np.array(field, dtype=np.float64)
    if out.shape != (length,):
        raise MessageError(f'{what}: expected {length} values, got {out.size}')
    if not np.all(np.isfinite(out)):
        raise MessageError(f'{what}: non-finite value')
    return out


def joint_state(stamp: Time, names: Sequence[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    if position is not None:
        msg.position = float_array(position)
    if velocity is not None:
        msg.velocity = float_array(velocity)
    if effort is not None:
        msg.effort = float_array(effort)
    return msg


def check_names(msg: JointState, names: Sequence[str]) -> None:
    """Joint names, when given, must be ours in our order (an empty list means 'in order')."""
    if len(msg.name) and list(msg.name) != list(names):
        raise MessageError(f'joint names {list(msg.name)} differ from the expected {list(names)}')


def wrench_vector(wrench: Any) -> np.ndarray:
    """geometry_msgs/Wrench -> [fx, fy, fz, mx, my, mz]."""
    f, m = wrench.force, wrench.torque
    return np.array([f.x, f.y, f.z, m.x, m.y, m.z], dtype=np.float64)


def set_wrench(wrench: Any, values: np.ndarray) -> None:
    """[fx, fy, fz, mx, my, mz] -> geometry_msgs/Wrench (in place)."""
    v = [float(x) for x in values]
    wrench.force.x, wrench.force.y, wrench.force.z = v[0], v[1], v[2]
    wrench.torque.x, wrench.torque.y, wrench.torque.z = v[3], v[4], v[5]


# --- parameters --------------------------------------------------------------------------------

def declare(node: Node, name: str, default: Any, description: str, read_only: bool = True) -> Any:
    """Declare one parameter with a description and return its value (override or default)."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    return node.declare_parameter(name, default, descriptor).value


def require(condition: bool, name: str, message: str) -> None:
    """Start-up validation: raise :class:`ParameterError` naming the parameter."""
    if not condition:
        raise ParameterError(f"parameter '{name}': {message}")


# --- main() ------------------------------------------------------------------------------------

def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             done: Callable[[Node], bool] | None = None) -> int:
    """The ros2/demos ``main()`` idiom, shared by every node of the graph; returns the exit status.

    A ``ValueError`` while the node is constructed (:class:`ParameterError`, ``ConfigError``, an
    unreachable initial pose) or an rclpy ``ParameterException`` (e.g. an override of the wrong
    type) is logged and gives status 1: the node refuses to start. The node then
    spins until shut down, or until ``done(node)`` is true (status ``node.exit_status``). A
    ``PlantDivergedError`` (an ``ArithmeticError``) while spinning is logged and gives status 1.
    Finally the node is destroyed and rclpy shut down. Console scripts pass the returned status to
    ``sys.exit`` (setuptools' wrapper does ``sys.exit(main())``).
    """
    rclpy.init(args=args)
    logger = rclpy.logging.get_logger(getattr(factory, '__name__', 'node'))
    node = None
    try:
        try:
            node = factory()
        except (ValueError, ParameterException) as exc:
            logger.fatal(f'refusing to start: {exc}')
            return 1
        if done is None:
            rclpy.spin(node)
            return 0
        while rclpy.ok() and not done(node):
            rclpy.spin_once(node, timeout_sec=0.1)
        return int(getattr(node, 'exit_status', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except ArithmeticError as exc:
        logger.fatal(f'{type(exc).__name__}: {exc}')
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
