"""What the follower controller reads from a scenario file: the arm, the period, its law, F_d(t), the sensor's
frame and transport delay.

The follower node loads its part of a scenario with :func:`load_follower_setup`, parsed by the same
functions as the full scenario of ``hybrid_bringup`` (which builds on this package), so both see the
same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arm_sim.robot_config import RobotDescription
from arm_sim.task_space import RigidTransform
from arm_sim.world import load_world
from hybrid_common.config import ConfigError, as_mapping, check_keys
from wall_sensor.sensor import SensorConfig

from hybrid_follower.controller_params import controller_parameters
from hybrid_follower.force_reference import ForceProfile
from hybrid_follower.hybrid import HybridConfig

FOLLOWER_REQUIRED = frozenset({'controller', 'selection_force', 'gains'})
FOLLOWER_OPTIONAL = frozenset(
    {'selection_position', 'force_reference', 'jacobian_damping', 'min_cos_theta', 'controller_params', 'nullspace'}
)


@dataclass(frozen=True)
class FollowerSpec:
    """The ``follower`` section of a scenario: the control law's configuration and F_d(t)."""

    control: HybridConfig
    force_reference: ForceProfile

    @classmethod
    def from_dict(cls, data: Any, key: str = 'follower') -> FollowerSpec:
        data = as_mapping(data, key)
        check_keys(data, key, set(FOLLOWER_REQUIRED), set(FOLLOWER_OPTIONAL))
        control = HybridConfig.from_dict(data, key)
        controller_parameters(control, key=f'{key}.controller_params')  # comparison laws: gains resolvable?
        if 'force_reference' in data:
            force = ForceProfile.from_dict(data['force_reference'], f'{key}.force_reference')
        elif control.controller == 'position':
            force = ForceProfile.zero()
        else:
            raise ConfigError(
                f'{key}.force_reference: missing required key (needed by controller {control.controller!r})'
            )
        return cls(control, force)


@dataclass(frozen=True)
class FollowerSetup:
    """The follower controller's view of a scenario."""

    robot: RobotDescription
    leader_robot: RobotDescription
    control_period: float
    follower: FollowerSpec
    leader_transform: RigidTransform  # leader base -> follower world
    sensor_frame: str  # frame_id the wrench must carry
    sensor_delay_steps: int = 0  # sensor.delay_steps n: the wrench stamped t_{k-n} is step k's (wall_sensor.sensor)


def load_follower_setup(name_or_path: str | Path) -> FollowerSetup:
    """The follower's part of a scenario file (a name from ``config/scenarios`` or a path)."""
    world, source = load_world(name_or_path)
    try:
        follower = FollowerSpec.from_dict(source.get('follower'))
        sensor = SensorConfig.from_dict(source.get('sensor', {}))
    except ConfigError as exc:
        raise ConfigError(f'{Path(str(name_or_path)).name}: {exc}') from None
    return FollowerSetup(
        world.robot,
        world.leader_robot,
        world.control_period,
        follower,
        world.leader_start.transform,
        sensor.frame_id,
        sensor.delay_steps,
    )
