"""The node runner: the ros2/demos ``main()`` idiom every node process uses, its executor and signals."""

from __future__ import annotations

import gc
import os
import signal
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hybrid_common.loop_timing import RT_PRIORITY_ENV
from hybrid_common.parameters import ParameterError, one_line
from hybrid_common.start_barrier import join_start_barrier


def set_process_scheduler(policy: int, priority: int) -> None:
    """Every thread of this process (the executor's and the middleware's) to ``policy`` at ``priority``, as
    ``chrt`` would; raises OSError (PermissionError without the privilege)."""
    for tid in os.listdir('/proc/self/task'):
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
        except ProcessLookupError:
            pass  # the thread ended meanwhile


RECORDER_PRIORITY_BELOW = 10
"""With ``HYBRID_RT_PRIORITY`` = N the recorder process runs at SCHED_FIFO N - this (at least 1): above any work
at normal priority, so that a busy machine does not starve it until the writers' histories overwrite what it
has not taken yet (a loaded run's bag had 40 of the 100 force errors of a second; issue 15), and below the
loop's nodes, which preempt it whenever they are runnable."""


def tune_process(logger: Any, below: int = 0) -> None:
    """Once the node is built: freeze the heap for the garbage collector, optionally SCHED_FIFO.

    ``gc.freeze()`` moves every object that exists now (modules, the model, rclpy) out of the
    collector's generations: a full collection of such a process otherwise scans ~40k objects and
    stalls it for ~10 ms, which in realtime shows up as a missed period. With ``HYBRID_RT_PRIORITY``
    = 1..99 in the environment every thread of the process (the executor and the middleware's
    threads) is switched to SCHED_FIFO at that priority (``below`` it, at least 1: the recorder,
    :data:`RECORDER_PRIORITY_BELOW`), as ``chrt -f`` would do; without the privilege it logs a
    warning and runs on at normal priority. Any other value refuses to start.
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
    priority = max(1, priority - below)
    try:
        set_process_scheduler(os.SCHED_FIFO, priority)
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


def finalized(node: Node) -> bool:
    """A managed node has been shut down (``ros2 lifecycle set <node> shutdown``): its process ends."""
    return bool(getattr(node, 'finalized', False))


def run_node(
    factory: Callable[[], Node], args: list[str] | None = None, done: Callable[[Node], bool] | None = None
) -> int:
    """The ros2/demos ``main()`` idiom, shared by every node of the graph; returns the exit status.

    A ROS argument or parameter file rcl cannot parse, a ``ValueError`` while the node is constructed
    (:class:`ParameterError`, ``ConfigError``, an unreachable initial pose) or an rclpy
    ``ParameterException`` (e.g. an override of the wrong type) is logged on one line and gives
    status 1: the node refuses to start. The node then spins until shut down, or until
    ``done(node)`` is true (status ``node.exit_status``), or until a managed node
    (:class:`hybrid_common.lifecycle.ManagedNode`) reaches ``finalized`` (``ros2 lifecycle set <node>
    shutdown``; status 0). A ``PlantDivergedError`` (an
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
        join_start_barrier(node)  # a graph run: no sample before every peer is matched (start_barrier)
        while rclpy.ok() and not stop and not (done is not None and done(node)) and not finalized(node):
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
