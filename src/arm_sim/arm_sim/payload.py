"""A tool on the wrist F/T sensor (``sensor.tool``): its weight on the arm and on the sensor's reading.

The tool is a point mass m at c, its centre of mass in the sensor frame [m]. Two effects are modelled:

* on the plant: :func:`payload_model` is the arm whose sensor-carrying link's inertia includes the point
  mass (the pinocchio model's inertia of that joint edited after construction), so M(q), C q̇ and g(q)
  carry the tool. The follower *controller's* model stays the arm without the tool.
* on the sensor: :func:`tool_gravity_wrench`, the tool's static weight as the sensor reads it, in the
  sensor frame about its origin, with the sign convention of :mod:`arm_sim.contact` (the wrench the
  environment exerts on the sensor, w_s = -[R^T f; R^T m] for F applied by the flange): the weight
  m g pulls on the sensor, so w_tool = [R_s^T m g; c x R_s^T m g] (g the gravity vector, world).

The tool's inertial forces (m times its acceleration, and the rotational inertia of a real tool) are
*not* in the reading: the sensor reads only the static weight. The plant's dynamics do include the point
mass's inertia (it is part of the link), so the reading is exact at rest and in slow motion only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys

from arm_sim.model import ArmModel


@dataclass(frozen=True)
class ToolConfig:
    """``sensor.tool``: the tool's mass [kg] and its centre of mass in the sensor frame [m]."""

    mass: float
    center_of_mass: np.ndarray

    def __post_init__(self) -> None:
        if not self.mass >= 0.0:
            raise ConfigError(f'sensor.tool.mass: expected a non-negative number of kg, got {self.mass!r}')
        if np.shape(self.center_of_mass) != (3,) or not np.isfinite(self.center_of_mass).all():
            raise ConfigError(f'sensor.tool.center_of_mass: expected 3 finite numbers, got {self.center_of_mass!r}')

    @classmethod
    def from_dict(cls, data: object, key: str = 'sensor.tool') -> ToolConfig | None:
        """The tool of a ``sensor.tool`` mapping; None (no tool) for None."""
        if data is None:
            return None
        data = as_mapping(data, key)
        check_keys(data, key, {'mass'}, {'center_of_mass', 'note'})
        return cls(
            as_positive(data['mass'], f'{key}.mass', allow_zero=True),
            as_vector(data.get('center_of_mass', [0.0, 0.0, 0.0]), f'{key}.center_of_mass', 3),
        )


def tool_from_source(source: object) -> ToolConfig | None:
    """The ``sensor.tool`` of a scenario file's merged mapping (None when there is none): what a plant
    that does not read the rest of the ``sensor`` section needs."""
    sensor = as_mapping(as_mapping(source, 'scenario').get('sensor', {}), 'sensor')
    return ToolConfig.from_dict(sensor.get('tool'))


def payload_model(model: ArmModel, tool: ToolConfig | None) -> ArmModel:
    """``model``'s arm carrying ``tool`` (a new :class:`ArmModel`); ``model`` itself when there is no tool
    or its mass is zero (so the default is the very same model, bit for bit).

    The point mass is added to the inertia of the joint that carries the sensor frame, at the sensor-frame
    offset ``tool.center_of_mass`` mapped into that joint's frame."""
    if tool is None or tool.mass == 0.0:
        return model
    out = ArmModel(model.config, model.model.name)
    frame = out.model.frames[out.sensor_frame_id]
    joint = frame.parentJoint
    com_in_joint = frame.placement.act(np.asarray(tool.center_of_mass, dtype=float))
    out.model.inertias[joint] = out.model.inertias[joint] + pin.Inertia(tool.mass, com_in_joint, np.zeros((3, 3)))
    return out


def tool_gravity_wrench(tool: ToolConfig | None, gravity: np.ndarray, sensor_rotation: np.ndarray) -> np.ndarray:
    """The tool's static weight as the sensor reads it: [R_s^T m g; c x R_s^T m g] (sensor frame, about its
    origin; zeros without a tool). ``gravity``: the world gravity vector [m/s²]; ``sensor_rotation``: R_s,
    the sensor frame's orientation in the world."""
    if tool is None or tool.mass == 0.0:
        return np.zeros(6)
    force = sensor_rotation.T @ (tool.mass * np.asarray(gravity, dtype=float))
    return np.concatenate([force, np.cross(tool.center_of_mass, force)])
