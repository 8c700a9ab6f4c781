"""The follower controller's services (``std_srvs/srv/Trigger``, in the node's private namespace).

==========================  ===========================================================================
``~/clear_target``          clear the target_wrench override now (F_d from the scenario again);
                            ``success`` false when none was set
``~/tare_sensor``           the newest wrench reading becomes the offset subtracted from every later one
                            (:mod:`hybrid_follower.operator_inputs` says when that is right); the
                            message gives the offset; ``success`` false before the first reading
``~/reset_integrators``     forget the laws' internal states: the integrators of the comparison laws
                            that have one (Raibert-Craig, Yoshikawa, parallel), the admittance law's
                            compliant reference and the Euler-angle continuity (the thesis law has no
                            integrator: only its continuity is reset)
==========================  ===========================================================================

Each answers ``success`` false with the reason while the node is unconfigured. In a graph run (node
``/follower/controller``) they are ``/follower/controller/clear_target`` and so on:
``ros2 service call /follower/controller/clear_target std_srvs/srv/Trigger``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from std_srvs.srv import Trigger

from hybrid_follower.operator_inputs import SensorTare, TargetOverride
from hybrid_follower.safety import SafeController

SERVICES = ('clear_target', 'tare_sensor', 'reset_integrators')
"""The services' names, relative to the node (``~/<name>``)."""

Result = tuple[bool, str]
"""What a service answers: (success, message)."""


class ServedNode(Protocol):
    """What the services act on (the follower node): its override, its tare and, once configured, its law."""

    target: TargetOverride
    tare: SensorTare
    safe: SafeController | None
    sensor_frame: str

    @property
    def lifecycle_state(self) -> str: ...

    def get_logger(self) -> Any: ...

    def create_service(self, srv_type: Any, srv_name: str, callback: Any) -> Any: ...


class FollowerServices:
    """The follower's Trigger services (see the module docstring)."""

    def __init__(self, node: ServedNode) -> None:
        self._node = node
        actions: dict[str, Callable[[], Result]] = {
            'clear_target': self.clear_target,
            'tare_sensor': self.tare_sensor,
            'reset_integrators': self.reset_integrators,
        }
        self._services = [node.create_service(Trigger, f'~/{name}', self._handler(actions[name])) for name in SERVICES]

    @staticmethod
    def _handler(action: Callable[[], Result]) -> Callable[[Trigger.Request, Trigger.Response], Trigger.Response]:
        def handle(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            response.success, response.message = action()
            return response

        return handle

    def _refused(self) -> Result | None:
        node = self._node
        return None if node.safe is not None else (False, f'not configured (state {node.lifecycle_state})')

    def clear_target(self) -> Result:
        """``~/clear_target``: F_d from the scenario again."""
        refused = self._refused()
        if refused:
            return refused
        if not self._node.target.clear():
            return False, 'no target_wrench override was set'
        self._node.get_logger().info('target_wrench cleared (service): F_d from the scenario again')
        return True, 'target_wrench override cleared: F_d from the scenario'

    def tare_sensor(self) -> Result:
        """``~/tare_sensor``: the newest wrench reading becomes the offset subtracted from later ones."""
        refused = self._refused()
        if refused:
            return refused
        offset = self._node.tare.tare()
        if offset is None:
            return False, 'no wrench reading yet: nothing to tare'
        text = f'tare offset (sensor frame {self._node.sensor_frame}) = {[round(float(x), 6) for x in offset]}'
        self._node.get_logger().info(text)
        return True, text

    def reset_integrators(self) -> Result:
        """``~/reset_integrators``: the laws' integrators, compliant references and Euler continuity."""
        refused = self._refused()
        if refused:
            return refused
        safe = self._node.safe
        assert safe is not None
        safe.reset_law_state()
        self._node.get_logger().info('law state reset (integrators, compliant reference, Euler continuity)')
        return True, f'{safe.config.controller}: integrators, compliant reference and Euler continuity reset'
