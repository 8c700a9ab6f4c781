"""The MuJoCo model of a URDF arm, its wall and its wrist sensor, for :class:`arm_sim.mujoco_plant.MujocoPlant`.

Why :class:`mujoco.MjSpec` and not a generated MJCF string: MuJoCo's own URDF importer reads the same file
pinocchio reads (inertias, joint origins and axes), so no URDF -> MJCF translation of ours can differ from
MuJoCo's reading of it; the few additions (tool body, sites, sensors, wall, options) are edits of the parsed
spec, by name, compiled once.

What the build does, and why:

* ``<visual>``, ``<collision>`` and ``<mimic>`` are removed before the import: only the tool sphere and the wall
  collide, no mesh is read, and a mimic joint is an independent joint (pinocchio's default reading).
* static links stay bodies (``compiler.fusestatic`` off), so every URDF link (``tool0``, ``panda_hand_tcp``) exists by
  name; a joint name stands for its child link (pinocchio's joint frame is that link's frame).
* a locked joint is deleted and its child body moved to the joint's value (as pinocchio's ``buildReducedModel``).
* joint damping, friction loss and armature are zeroed (``keep_joint_dynamics`` keeps the URDF's ``<dynamics>``): the
  builtin plant has none and pinocchio ignores them, so the two models hold the same rigid-body dynamics.
* joint ranges come only from :attr:`MujocoArmSpec.limits` (MuJoCo's soft limit constraint, ``limited``); no limits:
  every joint unlimited, as the builtin plant without limits.
* ``base_frame`` (optional): the robot is re-placed so that this static frame is MuJoCo's world frame.
* the tool: a massless body welded at the sensor frame holds the site :data:`SENSOR_SITE` (sensor origin and axes,
  MuJoCo ``force`` and ``torque`` sensors) and, at the tool point, the site :data:`TOOL_SITE` and a sphere of
  ``tool_radius`` centred on it. Being massless, the sensor reads the contact alone (no tool inertia or weight).
* the wall ``n·x = offset``: a MuJoCo plane (a half-space) with its +z along -n through ``(offset + tool_radius) n``:
  the sphere touches it exactly when the tool point reaches ``n·x = offset``, and the contact distance is then
  ``-(n·p - offset)``, minus the builtin plant's penetration δ. ``WallConfig.model`` and its repulsive and
  spring-damper parameters are the builtin plant's; MuJoCo uses its own soft contact (``solref``, ``solimp``,
  ``friction`` of :class:`MujocoConfig`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from hybrid_common.config import ConfigError, as_float

from arm_sim.contact import WallConfig
from arm_sim.limits import JointLimits
from arm_sim.mujoco_config import CONES, INTEGRATORS, MujocoConfig

UNBOUNDED_RANGE = 1e10
"""A one-sided joint limit: MuJoCo ranges need both ends, the missing one is put this far away [rad or m]."""
TOOL_BODY = 'hybrid_tool'
"""The massless body welded at the sensor frame that carries the sensor site and the tool sphere."""
SENSOR_SITE = 'hybrid_ft_sensor'
"""Site at the sensor frame's origin and axes; the ``force`` and ``torque`` sensors are attached to it."""
TOOL_SITE = 'hybrid_tool_point'
"""Site at the tool frame (the end-effector point touching the wall)."""
TOOL_GEOM = 'hybrid_tool_sphere'
"""The sphere of ``tool_radius`` centred on the tool point: one of the two geoms that collide."""
WALL_GEOM = 'hybrid_wall'
"""The wall's plane geom (world body): the other geom that collides."""
FORCE_SENSOR, TORQUE_SENSOR = 'hybrid_ft_force', 'hybrid_ft_torque'
"""MuJoCo's ``force`` and ``torque`` sensors at :data:`SENSOR_SITE` (site frame; torque about the site)."""


@dataclass(frozen=True)
class MujocoArmSpec:
    """What the MuJoCo plant needs to know about an arm (independent of :mod:`arm_sim.model`).

    ``joint_names`` is the order of q (pinocchio's, after locking); MuJoCo's qpos order is mapped to it.
    ``key`` is the dotted config key of the robot, used in error messages (``robot.tool_frame: ...``).
    """

    urdf_text: str
    joint_names: tuple[str, ...]
    tool_frame: str
    sensor_frame: str
    locked_joints: dict[str, float] = field(default_factory=dict)
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    limits: JointLimits | None = None
    base_frame: str | None = None  # a static URDF frame that becomes MuJoCo's world frame (None: the URDF root)
    key: str = 'robot'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'joint_names', tuple(self.joint_names))
        object.__setattr__(self, 'gravity', np.asarray(self.gravity, dtype=float))
        if self.gravity.shape != (3,) or not np.isfinite(self.gravity).all():
            raise ConfigError(f'{self.key}.gravity: expected 3 finite numbers, got {self.gravity.tolist()}')
        if len(set(self.joint_names)) != len(self.joint_names) or not self.joint_names:
            raise ConfigError(f'{self.key}.joint_names: expected distinct joint names, got {list(self.joint_names)}')
        if self.limits is not None and self.limits.n_joints != len(self.joint_names):
            raise ConfigError(
                f'{self.key}.limits: {self.limits.n_joints} joints, but joint_names has {len(self.joint_names)}'
            )
        for name, value in self.locked_joints.items():
            as_float(value, f'{self.key}.locked_joints.{name}')


@dataclass(frozen=True)
class MujocoArmModel:
    """A compiled model and where the plant finds its parts (indices in MuJoCo's arrays, in q's order)."""

    model: mujoco.MjModel
    qpos_index: np.ndarray  # qpos address of joint_names[i]
    dof_index: np.ndarray  # qvel/qfrc address of joint_names[i]
    tool_site: int
    sensor_site: int
    tool_body: int
    tool_geom: int
    wall_geom: int  # -1 without a wall
    force_adr: int  # sensordata address of the 3 force components
    torque_adr: int


def _strip_urdf(arm: MujocoArmSpec) -> tuple[str, dict[str, str], set[str]]:
    """URDF text without visuals, collisions and mimics; (text, joint name -> child link, movable joint names)."""
    key = arm.key
    try:
        root = ET.fromstring(arm.urdf_text)
    except ET.ParseError as exc:
        raise ConfigError(f'{key}.urdf: not valid XML ({exc})') from None
    if root.tag != 'robot':
        raise ConfigError(f'{key}.urdf: expected a <robot> URDF document, got <{root.tag}>')
    for link in root.iter('link'):
        for tag in ('visual', 'collision'):
            for element in link.findall(tag):
                link.remove(element)
    child_of: dict[str, str] = {}
    movable: set[str] = set()
    for joint in root.iter('joint'):
        child = joint.find('child')
        if child is None or 'name' not in joint.attrib:  # a transmission's <joint> reference, not a joint
            continue
        child_of[joint.attrib['name']] = child.attrib.get('link', '')
        for mimic in joint.findall('mimic'):
            joint.remove(mimic)
        kind = joint.attrib.get('type', '')
        if kind in ('floating', 'planar'):
            raise ConfigError(f'{key}.urdf: joint {joint.attrib["name"]!r} is {kind}; only 1-DOF joints are supported')
        if kind in ('revolute', 'continuous', 'prismatic'):
            movable.add(joint.attrib['name'])
    for element in list(root):
        if element.tag in ('transmission', 'gazebo'):
            root.remove(element)
    return ET.tostring(root, encoding='unicode'), child_of, movable


def _check_joints(arm: MujocoArmSpec, movable: set[str]) -> None:
    key = arm.key
    for name in arm.locked_joints:
        if name not in movable:
            raise ConfigError(
                f'{key}.locked_joints.{name}: no movable joint {name!r} in the URDF (joints: {sorted(movable)})'
            )
    for name in arm.joint_names:
        if name not in movable:
            raise ConfigError(f'{key}.joint_names: no movable joint {name!r} in the URDF (joints: {sorted(movable)})')
        if name in arm.locked_joints:
            raise ConfigError(f'{key}.locked_joints.{name}: joint {name!r} is both controlled and locked')
    free = sorted(movable - set(arm.joint_names) - set(arm.locked_joints))
    if free:
        raise ConfigError(f'{key}.locked_joints: joint {free[0]!r} is neither controlled (joint_names) nor locked')


def _lock_joint(spec: mujoco.MjSpec, name: str, value: float) -> None:
    """Delete joint ``name`` and move its child body to the joint's ``value`` (a fixed joint at that value)."""
    joint = spec.joint(name)
    body = joint.parent
    axis = np.asarray(joint.axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    pos, quat = np.asarray(body.pos, dtype=float), np.asarray(body.quat, dtype=float)
    rot = _quat_mat(quat)
    if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
        body.pos = pos + rot @ (axis * value)
    else:  # hinge about an axis through the joint's position in the body frame
        turn = np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn, axis, value)
        anchor = np.asarray(joint.pos, dtype=float)
        body.pos = pos + rot @ (anchor - _quat_mat(turn) @ anchor)
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, quat, turn)
        body.quat = out
    spec.delete(joint)


def _configure_joints(spec: mujoco.MjSpec, arm: MujocoArmSpec, config: MujocoConfig) -> None:
    """Joint ranges from ``arm.limits`` only; damping, friction loss and armature zeroed unless kept."""
    limits = arm.limits
    for joint in spec.joints:
        if not config.keep_joint_dynamics:
            joint.damping = np.zeros(3)  # MuJoCo 4's damping polynomial (linear, quadratic, cubic)
            joint.frictionloss, joint.armature = 0.0, 0.0
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    if limits is None or not limits.has_position:
        return
    for i, name in enumerate(arm.joint_names):
        lower, upper = limits.lower[i], limits.upper[i]
        if math.isinf(lower) and math.isinf(upper):
            continue
        joint = spec.joint(name)
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.range = [max(lower, -UNBOUNDED_RANGE), min(upper, UNBOUNDED_RANGE)]


def _frame_body(name: str, bodies: set[str], child_of: dict[str, str], key: str) -> str:
    """The MuJoCo body of a URDF frame: a link, or a joint's child link."""
    if name in bodies:
        return name
    if name in child_of and child_of[name] in bodies:
        return child_of[name]
    raise ConfigError(f'{key}: unknown frame {name!r} in the URDF (links: {sorted(bodies - {"world"})})')


def _pose(data: mujoco.MjData, body: int) -> tuple[np.ndarray, np.ndarray]:
    return data.xmat[body].reshape(3, 3).copy(), data.xpos[body].copy()


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, quat)
    return flat.reshape(3, 3)


def _mat_quat(rot: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot).reshape(9))
    return quat


def _place_frames(spec: mujoco.MjSpec, arm: MujocoArmSpec, child_of: dict[str, str], config: MujocoConfig) -> None:
    """Re-root at ``base_frame`` and add the tool body, sites and sphere (see the module docstring)."""
    key = arm.key
    model = _compile(spec, key)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    bodies = {model.body(i).name for i in range(model.nbody)}
    tool = model.body(_frame_body(arm.tool_frame, bodies, child_of, f'{key}.tool_frame')).id
    sensor = model.body(_frame_body(arm.sensor_frame, bodies, child_of, f'{key}.sensor_frame')).id
    if model.body_weldid[sensor] == 0:
        raise ConfigError(f'{key}.sensor_frame: frame {arm.sensor_frame!r} does not move with the arm')
    if model.body_weldid[tool] != model.body_weldid[sensor]:
        raise ConfigError(
            f'{key}.tool_frame: frame {arm.tool_frame!r} is not rigidly attached to the sensor frame '
            f'{arm.sensor_frame!r}'
        )
    if arm.base_frame is not None:
        base = model.body(_frame_body(arm.base_frame, bodies, child_of, f'{key}.base_frame')).id
        if model.body_weldid[base] != 0:
            raise ConfigError(f'{key}.base_frame: frame {arm.base_frame!r} moves with a joint; name a static frame')
        rot_b, pos_b = _pose(data, base)
        for body in spec.worldbody.bodies:  # world <- base: x_base = R_b^T (x - p_b)
            body.quat = _mat_quat(rot_b.T @ _quat_mat(np.asarray(body.quat, dtype=float)))
            body.pos = rot_b.T @ (np.asarray(body.pos, dtype=float) - pos_b)
    rot_s, pos_s = _pose(data, sensor)
    rot_t, pos_t = _pose(data, tool)
    holder = spec.body(model.body(sensor).name).add_body(name=TOOL_BODY, mass=0.0, inertia=[0.0, 0.0, 0.0])
    holder.explicitinertial = True
    holder.add_site(name=SENSOR_SITE)
    tool_pos, tool_quat = rot_s.T @ (pos_t - pos_s), _mat_quat(rot_s.T @ rot_t)
    holder.add_site(name=TOOL_SITE, pos=tool_pos, quat=tool_quat)
    sphere = holder.add_geom(name=TOOL_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=tool_pos)
    sphere.size = [config.tool_radius, 0.0, 0.0]
    _contact_params(sphere, config)
    for name, kind in ((FORCE_SENSOR, mujoco.mjtSensor.mjSENS_FORCE), (TORQUE_SENSOR, mujoco.mjtSensor.mjSENS_TORQUE)):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=SENSOR_SITE)


def _contact_params(geom: Any, config: MujocoConfig) -> None:
    """The same contact parameters on both geoms, so MuJoCo's mixing rules return them unchanged."""
    geom.mass = 0.0  # the tool is massless; the plane is static anyway
    geom.condim = 1 if config.friction == 0 else 3
    geom.friction = [config.friction, 0.0, 0.0]
    geom.solref = list(config.solref)
    geom.solimp = list(config.solimp)


def _add_wall(spec: mujoco.MjSpec, wall: WallConfig, config: MujocoConfig) -> None:
    normal = np.asarray(wall.normal, dtype=float)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, -normal)  # the plane's +z (its free side) faces the robot
    geom = spec.worldbody.add_geom(
        name=WALL_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 1.0],
        pos=(wall.offset + config.tool_radius) * normal,
        quat=quat,
    )
    _contact_params(geom, config)


def _compile(spec: mujoco.MjSpec, key: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        raise ConfigError(f'{key}.urdf: MuJoCo cannot compile the model ({str(exc).strip().splitlines()[0]})') from None


def build_model(arm: MujocoArmSpec, wall: WallConfig | None, config: MujocoConfig) -> MujocoArmModel:
    """Compile the MuJoCo model of ``arm`` (with ``wall`` if given); ConfigError naming the key on bad input."""
    key = arm.key
    text, child_of, movable = _strip_urdf(arm)
    _check_joints(arm, movable)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except ValueError as exc:
        raise ConfigError(f'{key}.urdf: MuJoCo cannot read the URDF ({str(exc).strip().splitlines()[0]})') from None
    spec.compiler.fusestatic = False
    spec.compiler.balanceinertia = False
    for name, value in arm.locked_joints.items():
        _lock_joint(spec, name, float(value))
    _configure_joints(spec, arm, config)
    option = spec.option
    option.timestep = config.timestep
    option.integrator = INTEGRATORS[config.integrator]
    option.cone = CONES[config.cone]
    option.gravity = arm.gravity
    _place_frames(spec, arm, child_of, config)
    if wall is not None:
        _add_wall(spec, wall, config)
    model = _compile(spec, key)
    names = arm.joint_names
    joints = [model.joint(n) for n in names]
    return MujocoArmModel(
        model=model,
        qpos_index=np.array([model.jnt_qposadr[j.id] for j in joints], dtype=int),
        dof_index=np.array([model.jnt_dofadr[j.id] for j in joints], dtype=int),
        tool_site=model.site(TOOL_SITE).id,
        sensor_site=model.site(SENSOR_SITE).id,
        tool_body=model.body(TOOL_BODY).id,
        tool_geom=model.geom(TOOL_GEOM).id,
        wall_geom=model.geom(WALL_GEOM).id if wall is not None else -1,
        force_adr=int(model.sensor_adr[model.sensor(FORCE_SENSOR).id]),
        torque_adr=int(model.sensor_adr[model.sensor(TORQUE_SENSOR).id]),
    )
