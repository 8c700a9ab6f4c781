"""Scenario files (``config/scenarios/*.yaml``): one run of the thesis's chapter 5, fully specified.

A scenario file holds one top-level mapping. ``extends: FILE`` (relative to the file) deep-merges
the named base first, so each scenario only states what differs from ``_common.yaml``. Every key
is validated; an error names the dotted key and the expected form.

The simulated world's part (robot, wall, plant, clock, initial states) is parsed by
:mod:`arm_sim.world`, which the plant, sensor and leader packages use on their own; this module
adds the leader's gains, the follower's controller and force reference, the sensor, and checks
every key of the file.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.contact import WallConfig
from arm_sim.payload import ToolConfig
from arm_sim.plant import PlantConfig
from arm_sim.robot_config import RobotDescription
from arm_sim.task_space import RigidTransform
from arm_sim.trajectory import Circle, ConstantPose, Line
from arm_sim.world import WORLD_REQUIRED, LeaderStart, WorldSpec, load_scenario_source
from arm_sim.world import resolve_scenario_path as resolve_scenario_path  # re-exported: the scenario API
from arm_sim.world import scenario_names as scenario_names
from hybrid_common.config import (
    ConfigError,
    as_mapping,
    check_keys,
)
from hybrid_follower.follower_setup import FollowerSpec
from hybrid_leader.tracking import TrackingGains
from wall_sensor.sensor import SensorConfig

THESIS_SCENARIOS: tuple[str, ...] = (
    'const_step',
    'const_ramp',
    'const_sine',
    'circle_step',
    'circle_ramp',
    'circle_sine',
    'circle_zero_force',
    'position_exact',
    'position_wall_closer',
    'position_wall_farther',
)
"""The ten simulations of the thesis's chapter 5 (Figures 5.3-5.13), in its order: the named scenarios of
``config/scenarios``."""

_TOP_REQUIRED = {*WORLD_REQUIRED, 'follower'}
_TOP_OPTIONAL = {'name', 'description', 'thesis_figure', 'extends', 'sensor', 'plant', 'note'}


@dataclass(frozen=True)
class LeaderSpec:
    trajectory: ConstantPose | Circle | Line
    gains: TrackingGains
    initial_guess: np.ndarray
    start_on_trajectory: bool  # True: start at X_d(0) with Ẋ_d(0); False: start at the follower's X(0)
    transform: RigidTransform  # leader base -> follower world
    robot_file: Path | None = None  # the leader arm's robot file; None: the follower's


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    thesis_figure: str
    duration: float
    control_period: float
    robot: RobotDescription
    robot_file: Path
    initial_pose: np.ndarray
    initial_guess: np.ndarray
    leader: LeaderSpec
    follower: FollowerSpec
    wall: WallConfig
    sensor: SensorConfig
    plant: PlantConfig
    leader_robot: RobotDescription  # the leader arm (leader.robot_file; default the follower's robot)
    source: dict[str, Any]  # the merged mapping, for recording next to the results

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.control_period))

    @property
    def tool(self) -> ToolConfig | None:
        """``sensor.tool``: the tool the follower plant carries (None: none), as :attr:`WorldSpec.tool`."""
        return self.sensor.tool

    @property
    def leader_start(self) -> LeaderStart:
        """The leader's start, as :func:`arm_sim.world.initial_states` reads it."""
        lead = self.leader
        return LeaderStart(
            lead.trajectory, lead.initial_guess, lead.start_on_trajectory, lead.transform, lead.robot_file
        )

    def with_duration(self, duration: float) -> Scenario:
        if not duration > 0:
            raise ConfigError(f'duration: expected a positive number of seconds, got {duration}')
        source = copy.deepcopy(self.source)
        source['duration_s'] = duration
        return Scenario(**{**self.__dict__, 'duration': float(duration), 'source': source})


def _leader_from_dict(data: object, key: str = 'leader') -> LeaderSpec:
    data = as_mapping(data, key)
    check_keys(data, key, {'trajectory', 'gains', 'initial_guess'}, {'start', 'transform', 'robot_file'})
    start = LeaderStart.from_dict(data, key)
    return LeaderSpec(
        start.trajectory,
        TrackingGains.from_dict(data['gains'], f'{key}.gains'),
        start.initial_guess,
        start.start_on_trajectory,
        start.transform,
        start.robot_file,
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    merged, path = load_scenario_source(name_or_path)
    try:
        return scenario_from_dict(merged, path.stem, base_dir=path.parent)
    except ConfigError as exc:
        raise ConfigError(f'{path.name}: {exc}') from None


def scenario_from_dict(data: object, default_name: str = 'scenario', base_dir: Path | None = None) -> Scenario:
    data = as_mapping(data, 'scenario')
    check_keys(data, 'scenario', _TOP_REQUIRED, _TOP_OPTIONAL)
    leader = _leader_from_dict(data['leader'])  # full key check of the leader section first
    world = WorldSpec.from_source(data, base_dir)
    source = copy.deepcopy(dict(data))
    source['robot_file'] = str(world.robot_file)
    return Scenario(
        name=str(data.get('name', default_name)),
        description=str(data.get('description', '')).strip(),
        thesis_figure=str(data.get('thesis_figure', '')),
        duration=world.duration,
        control_period=world.control_period,
        robot=world.robot,
        robot_file=world.robot_file,
        initial_pose=world.initial_pose,
        initial_guess=world.initial_guess,
        leader=leader,
        follower=FollowerSpec.from_dict(data['follower']),
        wall=world.wall,
        sensor=SensorConfig.from_dict(data.get('sensor', {})),
        plant=world.plant,
        leader_robot=world.leader_robot,
        source=source,
    )
