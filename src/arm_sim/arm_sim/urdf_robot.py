"""A robot given as a URDF (``robot.urdf`` in a robot file): any arm with at least 6 joints.

Robot file (YAML, the same ``robot:`` top-level key as the thesis's DH ``config/robot.yaml``)::

    robot:
      urdf: ur5                      # a path (relative to this file), a short name of arm_sim.robot_data, or
                                     # example-robot-data:REL/PATH
      base_frame: base_link          # frame whose pose is the world frame of the task (X is expressed in it)
      tool_frame: tool0              # end-effector point: X, the contact point, J
      sensor_frame: tool0            # wrist F/T sensor frame (rigidly attached to the tool frame's link)
      locked_joints: {}              # non-arm joints fixed at a value, e.g. Panda fingers {panda_finger_joint1: 0.0}
      rest_posture: [...]            # q_rest of the null-space posture term (redundant arms; default: none,
                                     # the controllers then hold the configuration the arm started in)
      gravity: [0, 0, -9.81]         # in the base frame

The pinocchio model is built once per robot file (``buildModelFromUrdf``, then ``buildReducedModel`` for
the locked joints) and re-rooted at ``base_frame``: every joint and frame attached to the URDF root is
expressed in the base frame, so the base frame *is* pinocchio's universe and no per-step transform is
needed. Joint limits (position, velocity, effort) come from the URDF's ``<limit>`` tags.

Every check runs at load and fails with one line naming the key (unknown frame, a URDF that does not
load, fewer than 6 joints, a locked joint that does not exist, continuous joints).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from hybrid_common.config import ConfigError, as_float, as_mapping, as_vector, check_keys

from arm_sim.limits import JointLimits
from arm_sim.robot_data import resolve_urdf

MIN_ARM_JOINTS = 6
"""The hybrid law controls a 6-D task (position and orientation): an arm needs at least 6 joints."""
URDF_KEYS = {'urdf', 'base_frame', 'tool_frame'}
URDF_OPTIONAL = {'sensor_frame', 'locked_joints', 'rest_posture', 'gravity', 'description', 'name'}


@dataclass(frozen=True)
class UrdfRobotConfig:
    """A URDF arm, validated at load (see the module docstring); ``joint_names`` and ``limits`` come from the URDF."""

    urdf_path: Path
    base_frame: str
    tool_frame: str
    sensor_frame: str
    locked_joints: tuple[tuple[str, float], ...]
    gravity: np.ndarray
    rest_posture: np.ndarray | None
    joint_names: tuple[str, ...]
    limits: JointLimits
    name: str

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def torque_limits(self) -> np.ndarray | None:
        """±effort of the URDF (what :func:`arm_sim.plant.saturate` clips to), None if no joint has one."""
        return self.limits.torque_limits()

    @classmethod
    def from_dict(cls, data: object, base_dir: Path, key: str = 'robot') -> UrdfRobotConfig:
        data = as_mapping(data, key)
        check_keys(data, key, URDF_KEYS, URDF_OPTIONAL)
        path = resolve_urdf(data['urdf'], base_dir, f'{key}.urdf')
        frames = {}
        for name in ('base_frame', 'tool_frame', 'sensor_frame'):
            value = data.get(name, data['tool_frame'] if name == 'sensor_frame' else None)
            if not isinstance(value, str) or not value:
                raise ConfigError(f'{key}.{name}: expected a frame name of the URDF, got {value!r}')
            frames[name] = value
        locked_data = as_mapping(data.get('locked_joints', {}), f'{key}.locked_joints')
        locked = tuple(
            (str(n), as_float(v, f'{key}.locked_joints.{n}')) for n, v in sorted(locked_data.items(), key=str)
        )
        gravity = as_vector(data.get('gravity', [0.0, 0.0, -9.81]), f'{key}.gravity', 3)
        model, _, _ = urdf_model(path, frames['base_frame'], frames['tool_frame'], frames['sensor_frame'], locked, key)
        limits = model_limits(model)
        if 'rest_posture' in data:
            rest = as_vector(data['rest_posture'], f'{key}.rest_posture', model.nq)
            if not limits.contains(rest):
                raise ConfigError(f'{key}.rest_posture: {rest.tolist()} is outside the joint limits of {path.name}')
        else:
            rest = None
        return cls(
            path,
            frames['base_frame'],
            frames['tool_frame'],
            frames['sensor_frame'],
            locked,
            gravity,
            rest,
            tuple(model.names[1:]),
            limits,
            str(data.get('name', model.name)),
        )


def model_limits(model: pin.Model) -> JointLimits:
    """Position, velocity and effort limits of a pinocchio model (a zero or missing bound means none)."""

    def positive_or_inf(values: np.ndarray) -> np.ndarray:
        values = np.array(values, dtype=float)
        values[~(values > 0)] = np.inf
        return values

    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    unbounded = ~(lower < upper)  # pinocchio leaves both 0 (or ±max) for a joint without a <limit>
    lower[unbounded], upper[unbounded] = -np.inf, np.inf
    return JointLimits(lower, upper, positive_or_inf(model.velocityLimit), positive_or_inf(model.effortLimit))


def urdf_model(
    path: Path, base_frame: str, tool_frame: str, sensor_frame: str, locked: tuple[tuple[str, float], ...], key: str
) -> tuple[pin.Model, int, int]:
    """The reduced, re-rooted pinocchio model and the tool and sensor frame ids (a fresh copy each call)."""
    model, tool_id, sensor_id = _cached_model(
        str(path), path.stat().st_mtime_ns, base_frame, tool_frame, sensor_frame, locked, key
    )
    return pin.Model(model), tool_id, sensor_id


@functools.lru_cache(maxsize=16)
def _cached_model(
    path: str, _mtime: int, base_frame: str, tool_frame: str, sensor_frame: str, locked: tuple, key: str
) -> tuple[pin.Model, int, int]:
    try:
        full = pin.buildModelFromUrdf(path)
    except (RuntimeError, ValueError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f'{key}.urdf: {path} does not load as a URDF ({first})') from None
    reference = pin.neutral(full)
    locked_ids = []
    for name, value in locked:
        if not full.existJointName(name):
            raise ConfigError(f'{key}.locked_joints: unknown joint {name!r} (joints: {list(full.names[1:])})')
        jid = full.getJointId(name)
        if full.joints[jid].nq != 1:
            raise ConfigError(f'{key}.locked_joints.{name}: only 1-DOF joints can be locked at a value')
        reference[full.joints[jid].idx_q] = value
        locked_ids.append(jid)
    model = pin.buildReducedModel(full, locked_ids, reference) if locked_ids else full
    for jid in range(1, model.njoints):
        if model.joints[jid].nq != model.joints[jid].nv:
            raise ConfigError(
                f'{key}.urdf: joint {model.names[jid]!r} of {Path(path).name} is continuous (nq != nv); '
                'give it <limit lower upper> in the URDF (a revolute joint)'
            )
    if model.nv < MIN_ARM_JOINTS:
        raise ConfigError(
            f'{key}.urdf: {Path(path).name} has {model.nv} movable joints {list(model.names[1:])} after locking; '
            f'the hybrid law needs at least {MIN_ARM_JOINTS} (a 6-D task)'
        )
    frame_ids = {}
    for name, value in (('base_frame', base_frame), ('tool_frame', tool_frame), ('sensor_frame', sensor_frame)):
        if not model.existFrame(value):
            raise ConfigError(
                f'{key}.{name}: unknown frame {value!r} in {Path(path).name} (frames: {[f.name for f in model.frames]})'
            )
        frame_ids[name] = model.getFrameId(value)
    if model.frames[frame_ids['base_frame']].parentJoint != 0:
        raise ConfigError(f'{key}.base_frame: frame {base_frame!r} moves with a joint; name a frame fixed to the root')
    tool, sensor = model.frames[frame_ids['tool_frame']], model.frames[frame_ids['sensor_frame']]
    if tool.parentJoint == 0:
        raise ConfigError(f'{key}.tool_frame: frame {tool_frame!r} does not move with the arm')
    if sensor.parentJoint != tool.parentJoint:
        raise ConfigError(
            f'{key}.sensor_frame: frame {sensor_frame!r} is not rigidly attached to the tool frame {tool_frame!r} '
            f'(joints {model.names[sensor.parentJoint]!r} and {model.names[tool.parentJoint]!r})'
        )
    _reroot(model, model.frames[frame_ids['base_frame']].placement.inverse())
    return model, frame_ids['tool_frame'], frame_ids['sensor_frame']


def _reroot(model: pin.Model, base_from_root: pin.SE3) -> None:
    """Express everything attached to the URDF root in the base frame (the base frame becomes the universe)."""
    for jid in range(1, model.njoints):
        if model.parents[jid] == 0:
            model.jointPlacements[jid] = base_from_root * model.jointPlacements[jid]
    for fid in range(len(model.frames)):
        frame = model.frames[fid]
        if frame.parentJoint == 0:
            frame.placement = base_from_root * frame.placement
            model.frames[fid] = frame
