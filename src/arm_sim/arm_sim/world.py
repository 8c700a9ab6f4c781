"""What the simulated world reads from a scenario file, without any controller configuration.

``arm_sim`` (the plants), ``wall_sensor`` and ``hybrid_leader`` depend only on this module, never
on ``hybrid_follower``: the package graph stays acyclic (DESIGN section 2). ``hybrid_follower``'s
:mod:`~hybrid_bringup.scenario` builds the full, fully validated :class:`Scenario` on top of it.

Scenario files: ``config/scenarios/*.yaml`` (or any path). ``extends: FILE`` (relative to the file)
deep-merges the named base first; ``robot_file`` is resolved relative to the file that names it.
The folder is found by :func:`hybrid_common.resources.config_dir` (installed share data, the source
tree, or ``HYBRID_CONFIG_DIR``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys, deep_merge, load_yaml
from hybrid_common.resources import scenario_dir

from arm_sim.contact import WallConfig
from arm_sim.euler import euler_zyx, rotation_zyx
from arm_sim.ik import UnreachablePoseError, solve_ik
from arm_sim.model import ArmModel
from arm_sim.payload import ToolConfig, tool_from_source
from arm_sim.plant import PlantConfig
from arm_sim.robot_config import RobotDescription, load_robot_file
from arm_sim.task_space import RigidTransform, damped_solve, task_state
from arm_sim.trajectory import Circle, ConstantPose, Line, trajectory_from_dict

WORLD_REQUIRED = ('duration_s', 'control_period_s', 'robot_file', 'initial_pose', 'initial_guess', 'leader', 'wall')
"""Top-level keys of a scenario file that the simulated world needs (the full scenario adds ``follower``)."""
LEADER_STARTS = ('on_trajectory', 'follower_initial_pose')
MIN_PERIOD_S, MAX_PERIOD_S = 1e-4, 1.0  # control periods the integrators and nodes are meant for
MAX_DURATION_S = 1e5  # about a day of simulated time: beyond it step counts stop being sensible


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A name from ``config/scenarios/`` or the path of a scenario file."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        if not path.is_file():
            raise ConfigError(f'scenario file {path} does not exist')
        return path
    candidate = scenario_dir() / f'{name_or_path}.yaml'
    if not candidate.is_file():
        raise ConfigError(
            f'unknown scenario {str(name_or_path)!r}: choose one of {scenario_names()} or give a file path'
        )
    return candidate


def scenario_names() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob('*.yaml') if not p.stem.startswith('_'))


def _file_path(base: Path, name: Any, key: str) -> Path:
    """``base / name`` resolved; a name that is not a usable path is a ConfigError naming ``key``."""
    if not isinstance(name, str) or not name or '\x00' in name:
        raise ConfigError(f'{key}: expected a file path, got {name!r}')
    try:
        return (base / name).resolve()
    except (OSError, ValueError) as exc:
        raise ConfigError(f'{key}: not a usable path {name!r} ({exc})') from None


def _load_merged(path: Path, depth: int = 0) -> dict[str, Any]:
    if depth > 8:
        raise ConfigError(f'{path}: extends chain too deep (a cycle?)')
    data = load_yaml(path)
    if 'robot_file' in data:  # relative to the file that names it
        data['robot_file'] = str(_file_path(path.parent, data['robot_file'], f'{path.name}: robot_file'))
    leader = data.get('leader')
    if isinstance(leader, dict) and 'robot_file' in leader:
        leader['robot_file'] = str(_file_path(path.parent, leader['robot_file'], f'{path.name}: leader.robot_file'))
    base = data.pop('extends', None)
    if base is None:
        return data
    return deep_merge(_load_merged(_file_path(path.parent, base, f'{path.name}: extends'), depth + 1), data)


def load_scenario_source(name_or_path: str | Path) -> tuple[dict[str, Any], Path]:
    """The merged mapping of a scenario file and the file's path."""
    path = resolve_scenario_path(name_or_path)
    return _load_merged(path), path


def transform_from_dict(data: object, key: str) -> RigidTransform:
    data = as_mapping(data, key)
    check_keys(data, key, set(), {'translation', 'rpy'})
    t = as_vector(data.get('translation', [0.0, 0.0, 0.0]), f'{key}.translation', 3)
    rpy = as_vector(data.get('rpy', [0.0, 0.0, 0.0]), f'{key}.rpy', 3)  # [roll(x), pitch(y), yaw(z)]
    return RigidTransform(rotation_zyx(np.array([rpy[2], rpy[1], rpy[0]])), np.array(t))


@dataclass(frozen=True)
class LeaderStart:
    """Where the leader arm starts: on its desired trajectory or at the follower's X(0)."""

    trajectory: ConstantPose | Circle | Line
    initial_guess: np.ndarray
    start_on_trajectory: bool
    transform: RigidTransform  # leader base -> follower world
    robot_file: Path | None = None  # the leader's own robot file (leader.robot_file); None: the follower's

    @classmethod
    def from_dict(cls, data: object, key: str = 'leader') -> LeaderStart:
        data = as_mapping(data, key)
        start = data.get('start', 'on_trajectory')
        if start not in LEADER_STARTS:
            raise ConfigError(f'{key}.start: expected one of {list(LEADER_STARTS)}, got {start!r}')
        for required in ('trajectory', 'initial_guess'):
            if required not in data:
                raise ConfigError(f'{key}.{required}: missing required key')
        robot_file = data.get('robot_file')
        return cls(
            trajectory_from_dict(data['trajectory'], f'{key}.trajectory'),
            as_vector(data['initial_guess'], f'{key}.initial_guess', None),
            start == 'on_trajectory',
            transform_from_dict(data.get('transform', {}), f'{key}.transform'),
            None if robot_file is None else _file_path(scenario_dir(), robot_file, f'{key}.robot_file'),
        )


@dataclass(frozen=True)
class WorldSpec:
    """The robot, the wall, the plant, the clock and the initial states of one scenario."""

    robot: RobotDescription
    robot_file: Path
    duration: float
    control_period: float
    initial_pose: np.ndarray
    initial_guess: np.ndarray
    leader_start: LeaderStart
    wall: WallConfig
    plant: PlantConfig
    leader_robot: RobotDescription  # the leader arm (leader.robot_file; default the follower's robot)
    tool: ToolConfig | None = None  # sensor.tool: the follower plant carries it (arm_sim.payload)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.control_period))

    @classmethod
    def from_source(cls, data: object, base_dir: Path | None = None) -> WorldSpec:
        data = as_mapping(data, 'scenario')
        for required in WORLD_REQUIRED:
            if required not in data:
                raise ConfigError(f'scenario.{required}: missing required key')
        base = scenario_dir() if base_dir is None else Path(base_dir)
        robot_file = _file_path(base, data['robot_file'], 'robot_file')
        duration = as_positive(data['duration_s'], 'duration_s')
        period = as_positive(data['control_period_s'], 'control_period_s')
        if not MIN_PERIOD_S <= period <= MAX_PERIOD_S:
            raise ConfigError(f'control_period_s: expected {MIN_PERIOD_S:g} to {MAX_PERIOD_S:g} s, got {period:g}')
        if duration > MAX_DURATION_S:
            raise ConfigError(f'duration_s: expected at most {MAX_DURATION_S:g} s, got {duration:g}')
        if period > duration:
            raise ConfigError(f'control_period_s: must not exceed duration_s ({period} > {duration})')
        robot = load_robot_file(robot_file)
        leader_start = LeaderStart.from_dict(data['leader'])
        leader_robot = robot if leader_start.robot_file is None else load_robot_file(leader_start.robot_file)
        initial_guess = as_vector(data['initial_guess'], 'initial_guess', robot.n_joints)
        if len(leader_start.initial_guess) != leader_robot.n_joints:
            raise ConfigError(
                f"leader.initial_guess: expected {leader_robot.n_joints} entries (the leader arm's joints), "
                f'got {len(leader_start.initial_guess)}'
            )
        plant = PlantConfig.from_dict(data.get('plant', {}))
        tool = tool_from_source(data)
        if tool is not None and tool.mass > 0 and plant.engine != 'builtin':
            raise ConfigError(f'sensor.tool: not supported with plant.engine {plant.engine} (builtin plant only)')
        return cls(
            robot,
            robot_file,
            duration,
            period,
            as_vector(data['initial_pose'], 'initial_pose', 6),
            initial_guess,
            leader_start,
            WallConfig.from_dict(data['wall']),
            plant,
            leader_robot,
            tool,
        )


def load_world(name_or_path: str | Path) -> tuple[WorldSpec, dict[str, Any]]:
    """The world of a scenario file and the merged mapping (for the sections other packages read)."""
    source, path = load_scenario_source(name_or_path)
    try:
        return WorldSpec.from_source(source, path.parent), source
    except ConfigError as exc:
        raise ConfigError(f'{path.name}: {exc}') from None


@dataclass
class InitialStates:
    leader_q: np.ndarray
    leader_qd: np.ndarray
    follower_q: np.ndarray


def initial_states(model: ArmModel, spec: Any, leader_model: ArmModel | None = None) -> InitialStates:
    """IK for X(0) (follower) and the leader's start (on its trajectory, or at X(0)).

    ``spec`` is a :class:`WorldSpec` or anything with ``initial_pose``, ``initial_guess`` and
    ``leader_start`` (hybrid_follower's Scenario). ``leader_model``: the leader arm's model (default: built
    from ``spec.leader_robot`` when that is not the follower's robot, ``leader.robot_file``). A pose out of reach raises
    :class:`arm_sim.ik.UnreachablePoseError` naming the scenario key.
    """
    if leader_model is None:
        leader_robot = getattr(spec, 'leader_robot', None)
        leader_model = model if leader_robot is None or leader_robot is model.config else ArmModel(leader_robot)
    try:
        follower_q = solve_ik(model, spec.initial_pose, spec.initial_guess)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(f'initial_pose: {exc}') from None
    leader = spec.leader_start
    n_leader = leader_model.n_joints
    rot, trans = leader.transform.rotation, leader.transform.translation
    if not leader.start_on_trajectory:
        if leader_model is model and leader.transform.is_identity:
            return InitialStates(follower_q.copy(), np.zeros(n_leader), follower_q)
        pose, vel = np.asarray(spec.initial_pose, dtype=float), np.zeros(6)
        key = "leader.start (the follower's initial_pose, in the leader base)"
    else:
        pose, vel, _ = leader.trajectory.sample(0.0)
        key = 'leader.trajectory (its pose at t = 0, in the leader base)'
    # The trajectory is given in the follower's world; map it into the leader's base.
    base_pose = np.concatenate([rot.T @ (pose[:3] - trans), euler_zyx(rot.T @ rotation_zyx(pose[3:]))])
    try:
        q = solve_ik(leader_model, base_pose, leader.initial_guess)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(f'{key}: {exc}') from None
    data = leader_model.new_data()
    zero = np.zeros(n_leader)
    state = task_state(leader_model.terms(data, q, zero), zero)
    base_vel = np.concatenate([rot.T @ vel[:3], vel[3:]]) if leader.transform.is_identity else np.zeros(6)
    qd = damped_solve(state.analytical_jacobian, base_vel, 0.0)
    return InitialStates(q, qd, follower_q)
