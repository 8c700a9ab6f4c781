"""Scenario files (``config/scenarios/*.yaml``): one run of the thesis's chapter 5, fully specified.

A scenario file holds one top-level mapping. ``extends: FILE`` (relative to the file) deep-merges
the named base first, so each scenario only states what differs from ``_common.yaml``. Every key
is validated; an error names the dotted key and the expected form.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.config import (
    ConfigError,
    as_mapping,
    as_positive,
    as_vector,
    check_keys,
    deep_merge,
    load_yaml,
)
from arm_sim.contact import WallConfig
from arm_sim.euler import rotation_zyx
from arm_sim.plant import PlantConfig
from arm_sim.robot_config import RobotConfig
from arm_sim.task_space import RigidTransform
from arm_sim.trajectory import Circle, ConstantPose, trajectory_from_dict
from hybrid_leader.tracking import TrackingGains
from wall_sensor.sensor import SensorConfig

from hybrid_follower.controllers import controller_parameters
from hybrid_follower.force_reference import ForceProfile
from hybrid_follower.hybrid import HybridConfig

CONFIG_DIR = Path(__file__).resolve().parents[3] / 'config'
SCENARIO_DIR = CONFIG_DIR / 'scenarios'

_TOP_REQUIRED = {'duration_s', 'control_period_s', 'robot_file', 'initial_pose', 'initial_guess',
                 'leader', 'follower', 'wall'}
_TOP_OPTIONAL = {'name', 'description', 'thesis_figure', 'extends', 'sensor', 'plant', 'note'}


@dataclass(frozen=True)
class LeaderSpec:
    trajectory: ConstantPose | Circle
    gains: TrackingGains
    initial_guess: np.ndarray
    start_on_trajectory: bool  # True: start at X_d(0) with Ẋ_d(0); False: start at the follower's X(0)
    transform: RigidTransform  # leader base -> follower world


@dataclass(frozen=True)
class FollowerSpec:
    control: HybridConfig
    force_reference: ForceProfile


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    thesis_figure: str
    duration: float
    control_period: float
    robot: RobotConfig
    robot_file: Path
    initial_pose: np.ndarray
    initial_guess: np.ndarray
    leader: LeaderSpec
    follower: FollowerSpec
    wall: WallConfig
    sensor: SensorConfig
    plant: PlantConfig
    source: dict[str, Any]  # the merged mapping, for recording next to the results

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.control_period))

    def with_duration(self, duration: float) -> Scenario:
        if not duration > 0:
            raise ConfigError(f'duration: expected a positive number of seconds, got {duration}')
        source = copy.deepcopy(self.source)
        source['duration_s'] = duration
        return Scenario(**{**self.__dict__, 'duration': float(duration), 'source': source})


def _transform_from_dict(data: Any, key: str) -> RigidTransform:
    data = as_mapping(data, key)
    check_keys(data, key, set(), {'translation', 'rpy'})
    t = as_vector(data.get('translation', [0.0, 0.0, 0.0]), f'{key}.translation', 3)
    rpy = as_vector(data.get('rpy', [0.0, 0.0, 0.0]), f'{key}.rpy', 3)  # [roll(x), pitch(y), yaw(z)]
    return RigidTransform(rotation_zyx(np.array([rpy[2], rpy[1], rpy[0]])), np.array(t))


def _leader_from_dict(data: Any, key: str = 'leader') -> LeaderSpec:
    data = as_mapping(data, key)
    check_keys(data, key, {'trajectory', 'gains', 'initial_guess'}, {'start', 'transform'})
    start = data.get('start', 'on_trajectory')
    if start not in ('on_trajectory', 'follower_initial_pose'):
        raise ConfigError(f"{key}.start: expected 'on_trajectory' or 'follower_initial_pose', got {start!r}")
    return LeaderSpec(trajectory_from_dict(data['trajectory'], f'{key}.trajectory'),
                      TrackingGains.from_dict(data['gains'], f'{key}.gains'),
                      as_vector(data['initial_guess'], f'{key}.initial_guess', 6),
                      start == 'on_trajectory',
                      _transform_from_dict(data.get('transform', {}), f'{key}.transform'))


def _follower_from_dict(data: Any, key: str = 'follower') -> FollowerSpec:
    data = as_mapping(data, key)
    check_keys(data, key, {'controller', 'selection_force', 'gains'},
               {'selection_position', 'force_reference', 'jacobian_damping', 'min_cos_theta', 'controller_params'})
    control = HybridConfig.from_dict(data, key)
    controller_parameters(control, key=f'{key}.controller_params')  # comparison laws: gains resolvable?
    if 'force_reference' in data:
        force = ForceProfile.from_dict(data['force_reference'], f'{key}.force_reference')
    elif control.controller == 'position':
        force = ForceProfile.zero()
    else:
        raise ConfigError(f'{key}.force_reference: missing required key (needed by controller {control.controller!r})')
    return FollowerSpec(control, force)


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A name from ``config/scenarios/`` or the path of a scenario file."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        if not path.is_file():
            raise ConfigError(f'scenario file {path} does not exist')
        return path
    candidate = SCENARIO_DIR / f'{name_or_path}.yaml'
    if not candidate.is_file():
        raise ConfigError(f'unknown scenario {str(name_or_path)!r}: choose one of {scenario_names()} '
                          'or give a file path')
    return candidate


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml') if not p.stem.startswith('_'))


def _load_merged(path: Path, depth: int = 0) -> dict[str, Any]:
    if depth > 8:
        raise ConfigError(f'{path}: extends chain too deep (a cycle?)')
    data = load_yaml(path)
    if isinstance(data.get('robot_file'), str):  # relative to the file that names it
        data['robot_file'] = str((path.parent / data['robot_file']).resolve())
    base = data.pop('extends', None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f'{path}: extends: expected a file name, got {base!r}')
    return deep_merge(_load_merged((path.parent / base).resolve(), depth + 1), data)


def load_scenario(name_or_path: str | Path) -> Scenario:
    path = resolve_scenario_path(name_or_path)
    merged = _load_merged(path)
    try:
        return scenario_from_dict(merged, path.stem, base_dir=path.parent)
    except ConfigError as exc:
        raise ConfigError(f'{path.name}: {exc}') from None


def scenario_from_dict(data: dict[str, Any], default_name: str = 'scenario', base_dir: Path = SCENARIO_DIR) -> Scenario:
    data = as_mapping(data, 'scenario')
    check_keys(data, 'scenario', _TOP_REQUIRED, _TOP_OPTIONAL)
    robot_file = (Path(base_dir) / str(data['robot_file'])).resolve()
    robot = RobotConfig.from_file(robot_file)
    duration = as_positive(data['duration_s'], 'duration_s')
    period = as_positive(data['control_period_s'], 'control_period_s')
    if period > duration:
        raise ConfigError(f'control_period_s: must not exceed duration_s ({period} > {duration})')
    source = copy.deepcopy(dict(data))
    source['robot_file'] = str(robot_file)
    return Scenario(
        name=str(data.get('name', default_name)),
        description=str(data.get('description', '')).strip(),
        thesis_figure=str(data.get('thesis_figure', '')),
        duration=duration,
        control_period=period,
        robot=robot,
        robot_file=robot_file,
        initial_pose=as_vector(data['initial_pose'], 'initial_pose', 6),
        initial_guess=as_vector(data['initial_guess'], 'initial_guess', 6),
        leader=_leader_from_dict(data['leader']),
        follower=_follower_from_dict(data['follower']),
        wall=WallConfig.from_dict(data['wall']),
        sensor=SensorConfig.from_dict(data.get('sensor', {})),
        plant=PlantConfig.from_dict(data.get('plant', {})),
        source=source,
    )
