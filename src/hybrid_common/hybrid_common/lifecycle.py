"""Controllers as managed (lifecycle) nodes, the way ros2_control runs its controllers.

A :class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode``, so it has the standard lifecycle
services (``~/change_state``, ``~/get_state``, ``~/get_available_transitions``, ...) that
``ros2 lifecycle get|set|list`` use, and publishes ``~/transition_event``. The states and what a
controller does in each:

=================  =====================================================================================
``unconfigured``   parameters declared (``ros2 param`` works); nothing loaded, no topics
``inactive``       configured: scenario loaded, law built, subscriptions and publishers exist;
                   commands nothing (the plant's own hold takes over)
``active``         commands the plant
``finalized``      shut down: the node process ends (:func:`hybrid_common.node_runner.run_node`)
=================  =====================================================================================

A subclass implements :meth:`ManagedNode.configure`, :meth:`~ManagedNode.activate`,
:meth:`~ManagedNode.deactivate` and :meth:`~ManagedNode.cleanup` as plain methods that raise on failure;
the transition callbacks here run them, log a failure with its reason and report it to the caller of
the transition (``FAILURE``: the node stays in, or returns to, the state it came from). ``cleanup`` must
accept a partly configured node (a failed configure is cleaned up with it).

Parameter ``autostart`` (bool, default true, read-only): :meth:`ManagedNode.start` (called by the
subclass at the end of its constructor) configures and activates at once and raises the error that
made a transition fail, so a node started by a script or a test behaves as a plain node: it refuses to
start (:class:`hybrid_common.parameters.ParameterError`, ``ConfigError``) or runs. ``autostart:=false``
leaves the node unconfigured until ``ros2 lifecycle set <node> configure`` (then ``activate``).
"""

from __future__ import annotations

from collections.abc import Callable

from lifecycle_msgs.msg import State
from lifecycle_msgs.srv import ChangeState
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from hybrid_common.parameters import declare

STATE_LABELS = {
    State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
    State.PRIMARY_STATE_INACTIVE: 'inactive',
    State.PRIMARY_STATE_ACTIVE: 'active',
    State.PRIMARY_STATE_FINALIZED: 'finalized',
}
"""The primary lifecycle states by id (``lifecycle_msgs/msg/State``), as ``ros2 lifecycle get`` labels them."""


class TransitionError(RuntimeError):
    """A lifecycle transition of a node started with ``autostart`` failed for another reason than an exception
    (the exception itself is re-raised when there is one)."""


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions run :meth:`configure` / :meth:`activate` / :meth:`deactivate` /
    :meth:`cleanup` (see the module docstring)."""

    def __init__(self, node_name: str, **kwargs) -> None:
        """``kwargs`` go to :class:`rclpy.lifecycle.LifecycleNode` (``context``, ``namespace``, ...)."""
        super().__init__(node_name, **kwargs)
        self.active = False  # the node commands its plant (read per step)
        self.configured = False
        self.finalized = False
        self.transition_error: BaseException | None = None  # what made the last transition fail
        self.autostart = declare(
            self,
            'autostart',
            True,
            'Configure and activate on start-up; false: stay unconfigured until `ros2 lifecycle set <node> configure`',
        )
        self._guard_change_state()

    def _guard_change_state(self) -> None:
        """``~/change_state`` with a transition that does not exist from the current state answers
        ``success`` false. (rclpy 7.1 raises RCLError out of the service callback instead, which ends the
        node's executor: ros2/rclpy#1209, fixed upstream by ros2/rclpy#1319.)"""
        service = self._service_change_state  # rclpy's change_state service (no public accessor)
        original = service.callback

        def guarded(request: ChangeState.Request, response: ChangeState.Response) -> ChangeState.Response:
            try:
                return original(request, response)
            except rclpy_implementation.RCLError as exc:
                t = request.transition
                self.get_logger().error(
                    f'transition {t.label or t.id} is not possible from state {self.lifecycle_state}: {exc}'
                )
                response.success = False
                return response

        service.callback = guarded

    # --- what a subclass implements -------------------------------------------------------------
    def configure(self) -> None:
        """unconfigured -> inactive: load, build, create the node's topics (raise on failure)."""

    def activate(self) -> None:
        """inactive -> active: start commanding (called with :attr:`active` true and the lifecycle
        publishers enabled, so it may answer an input that waited)."""

    def deactivate(self) -> None:
        """active -> inactive: stop commanding (the plant holds)."""

    def cleanup(self) -> None:
        """inactive (or a failed configure) -> unconfigured: destroy what :meth:`configure` created."""

    # --- start-up ---------------------------------------------------------------------------------
    def start(self) -> None:
        """With ``autostart``: configure and activate now, raising what made a transition fail."""
        if not self.autostart:
            self.get_logger().info('autostart false: unconfigured; waiting for `ros2 lifecycle set ... configure`')
            return
        for trigger, name in ((self.trigger_configure, 'configure'), (self.trigger_activate, 'activate')):
            if trigger() != TransitionCallbackReturn.SUCCESS:
                if self.transition_error is not None:
                    raise self.transition_error
                raise TransitionError(f'{self.get_name()}: transition {name!r} failed')

    @property
    def lifecycle_state(self) -> str:
        """The current state's label ('unconfigured', 'inactive', 'active', 'finalized', or a transition state)."""
        return self._state_machine.current_state[1]

    # --- transition callbacks (rclpy) ---------------------------------------------------------------
    def _run(self, name: str, step: Callable[[], None], on_failure: Callable[[], None] | None = None) -> bool:
        self.transition_error = None
        try:
            step()
        except Exception as exc:  # a failed transition is reported, never raised into the executor
            self.transition_error = exc
            self.get_logger().error(f'{name} failed: {type(exc).__name__}: {exc}')
            if on_failure is not None:
                try:
                    on_failure()
                except Exception as cleanup_exc:
                    self.get_logger().error(f'cleanup after the failed {name}: {cleanup_exc}')
            return False
        return True

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self._run('configure', self.configure, self.cleanup):
            return TransitionCallbackReturn.FAILURE
        self.configured = True
        self.get_logger().info('configured (inactive: commanding nothing)')
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # publishers enabled and the node active first: activate() may answer a state that is waiting
        result = super().on_activate(state)
        if result != TransitionCallbackReturn.SUCCESS:
            return result
        self.active = True
        if not self._run('activate', self.activate):
            self.active = False
            super().on_deactivate(state)
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info('active: commanding')
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        if not self._run('deactivate', self.deactivate):
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info('inactive: commanding nothing (the plant holds)')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self._run('cleanup', self.cleanup):
            return TransitionCallbackReturn.FAILURE
        self.configured = False
        self.get_logger().info('cleaned up (unconfigured)')
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.finalized = True
        self.get_logger().info('shut down (finalized)')
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS  # -> unconfigured

    def _release(self) -> None:
        if self.active:
            self.active = False
            self._run('deactivate', self.deactivate)
        if self.configured:
            self.configured = False
            self._run('cleanup', self.cleanup)
