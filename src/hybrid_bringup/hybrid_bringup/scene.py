"""The 3D scene of a run as pure geometry: what the markers node and the browser view draw.

No rclpy here (DESIGN section 2): :mod:`hybrid_bringup.markers_node` turns a :class:`SceneFrame` into a
``visualization_msgs/MarkerArray`` and :mod:`hybrid_bringup.viewer` into a meshcat scene; this module is
tested without a graph. Everything is in the ``world`` frame, the follower's base frame (DESIGN section 4);
the leader's base is mapped into it by the scenario's ``leader.transform``.

What is drawn
    * each arm's skeleton: its base origin, the origin of every joint (pinocchio's joint frames: DH frames
      0..5 of the thesis arm, the URDF's joint frames of a URDF arm) and the tool point (the flange, or the
      URDF arm's ``tool_frame``), by forward kinematics of the arm's :class:`~arm_sim.model.ArmModel`;
    * the wall: a thin plate whose front face lies on the plane n·x = offset, centred on the projection of
      the follower's initial tool position X(0) onto the plane;
    * the force arrow of each follower: the thesis's F (the force the tool applies *to* the wall, world
      frame) from the tool point, computed from the wrist sensor's reading as the controller does (sensor
      frame -> tool frame -> world, :func:`wall_sensor.sensor.sensor_to_world`), so an arrow pressing on the
      wall points into it;
    * the leader's path: its recent tool positions, one every :attr:`SceneConfig.path_spacing` along the
      way (a leader at rest adds none), at most :attr:`SceneConfig.path_length` of them.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from arm_sim.contact import WallConfig
from arm_sim.model import ArmModel
from arm_sim.task_space import RigidTransform
from arm_sim.world import WorldSpec
from wall_sensor.sensor import sensor_to_world

from hybrid_bringup.scenario import Scenario

WORLD_FRAME = 'world'
"""The frame every marker and every meshcat transform is expressed in: the follower's base frame."""

LEADER_COLOR = (0.15, 0.35, 0.85, 0.6)
"""RGBA of the leader arm (blue, translucent: with the identity leader transform it overlaps the follower)."""
FOLLOWER_COLOR = (0.95, 0.45, 0.05, 1.0)
"""RGBA of the follower arms (orange)."""
WALL_COLOR = (0.6, 0.6, 0.6, 0.45)
"""RGBA of the wall plate (grey, translucent so the arm behind it stays visible)."""
FORCE_COLOR = (0.85, 0.05, 0.05, 1.0)
"""RGBA of the force arrow (red)."""
PATH_COLOR = (0.2, 0.75, 0.95, 1.0)
"""RGBA of the leader's path (light blue)."""

MIN_FORCE_N = 1e-3
"""Below this |F| [N] there is no arrow (no contact); the markers node deletes it."""


@dataclass(frozen=True)
class SceneConfig:
    """Sizes of what is drawn; every value is validated (ValueError naming the field)."""

    wall_size: float = 1.2  # side of the square wall plate [m]
    wall_thickness: float = 0.01  # [m], behind the wall plane
    force_scale: float = 0.02  # arrow length per newton [m/N]: 10 N -> 0.2 m
    max_arrow_length: float = 0.6  # longer arrows (impact spikes) are drawn at this length [m], same direction
    path_length: int = 1000  # leader tool positions kept for the path
    path_spacing: float = 0.005  # a new path point only this far [m] from the last one kept (5 m of path)

    def __post_init__(self) -> None:
        for name in ('wall_size', 'wall_thickness', 'force_scale', 'max_arrow_length', 'path_spacing'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f'{name}: expected a positive number, got {value!r}')
        if isinstance(self.path_length, bool) or not isinstance(self.path_length, int) or self.path_length < 2:
            raise ValueError(f'path_length: expected an integer >= 2, got {self.path_length!r}')


@dataclass(frozen=True)
class WallPlate:
    """A box: centre, orientation (columns: two in-plane axes and the wall normal) and size along them."""

    center: np.ndarray
    rotation: np.ndarray
    size: np.ndarray

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """The orientation as a unit quaternion [x, y, z, w] (geometry_msgs order)."""
        return pin.Quaternion(self.rotation).coeffs().copy()

    @property
    def homogeneous(self) -> np.ndarray:
        """4x4 pose of the box centre."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.center
        return out


def plane_axes(normal: np.ndarray) -> np.ndarray:
    """A rotation whose third column is ``normal`` (unit) and whose first two span the plane."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(n, u), n])


def wall_plate(wall: WallConfig, near: np.ndarray, config: SceneConfig = SceneConfig()) -> WallPlate:
    """The wall {x : n·x = offset} as a plate centred on the projection of ``near``; its front face is the plane."""
    n = np.asarray(wall.normal, dtype=float)
    foot = np.asarray(near, dtype=float) - (n @ near - wall.offset) * n
    size = np.array([config.wall_size, config.wall_size, config.wall_thickness])
    return WallPlate(foot + 0.5 * config.wall_thickness * n, plane_axes(n), size)


def force_arrow(
    point: np.ndarray, force: np.ndarray, config: SceneConfig = SceneConfig()
) -> tuple[np.ndarray, np.ndarray] | None:
    """(start, end) of the arrow of ``force`` [N] at ``point``; None below :data:`MIN_FORCE_N`.

    Length ``force_scale`` |F|, at most ``max_arrow_length`` (the direction is kept).
    """
    magnitude = float(np.linalg.norm(force))
    if not np.isfinite(magnitude) or magnitude < MIN_FORCE_N:
        return None
    length = min(config.force_scale * magnitude, config.max_arrow_length)
    start = np.asarray(point, dtype=float)
    return start, start + length * np.asarray(force, dtype=float) / magnitude


class ArmSkeleton:
    """One arm's forward kinematics in the world frame (``base``: the arm's base -> world)."""

    def __init__(self, model: ArmModel, base: RigidTransform | None = None) -> None:
        self.model = model
        self.data = model.new_data()
        self.base = base if base is not None else RigidTransform.identity()

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Base-frame points (rows) in the world frame."""
        return points @ self.base.rotation.T + self.base.translation

    def points(self, q: np.ndarray) -> np.ndarray:
        """(n + 2) x 3: the base origin, the n joint origins, the tool point; world frame."""
        model, data = self.model, self.data
        pin.forwardKinematics(model.model, data, np.asarray(q, dtype=float))
        tool = pin.updateFramePlacement(model.model, data, model.flange_frame_id).translation
        joints = [data.oMi[j].translation for j in range(1, model.model.njoints)]
        return self.to_world(np.vstack([np.zeros(3), *joints, tool]))

    def tool_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the tool frame in the world frame."""
        rotation, position = self.model.flange_pose(self.data, np.asarray(q, dtype=float))
        return self.base.rotation @ rotation, self.base.rotation @ position + self.base.translation

    def tool_force(self, q: np.ndarray, wrench_sensor: np.ndarray) -> np.ndarray:
        """F (world, applied by the tool to the environment) from the sensor's reading (sensor frame)."""
        rotation, _ = self.tool_pose(q)
        wrench_tool = self.model.sensor_wrench_in_tool_frame(np.asarray(wrench_sensor, dtype=float))
        return sensor_to_world(wrench_tool, rotation)[:3]


@dataclass(frozen=True)
class SceneFrame:
    """Everything drawn at one instant (world frame); arms by namespace, arrows only where there is a force."""

    arms: dict[str, np.ndarray]  # namespace -> skeleton points ((n + 2) x 3)
    arrows: dict[str, tuple[np.ndarray, np.ndarray]]  # follower namespace -> (start, end)
    leader_path: np.ndarray  # k x 3, oldest first
    wall: WallPlate


@dataclass
class Scene:
    """The arms of one scenario and the state the scene keeps between frames (the leader's path)."""

    leader: str
    skeletons: dict[str, ArmSkeleton]  # namespace -> skeleton (the leader first)
    wall: WallPlate
    config: SceneConfig = field(default_factory=SceneConfig)
    path: deque[np.ndarray] = field(init=False)
    path_version: int = field(init=False, default=0)  # counts the points added to the path

    def __post_init__(self) -> None:
        if self.leader not in self.skeletons:
            raise ValueError(f'leader {self.leader!r}: not one of the arms {list(self.skeletons)}')
        self.path = deque(maxlen=self.config.path_length)

    @classmethod
    def from_world(
        cls,
        world: WorldSpec | Scenario,
        followers: Sequence[str],
        leader: str = 'leader',
        config: SceneConfig = SceneConfig(),
    ) -> Scene:
        """The scene of a scenario (its world part, or the full scenario): one leader and the given follower
        namespaces (the followers share one model)."""
        if not followers:
            raise ValueError('followers: expected at least one follower namespace')
        model = ArmModel(world.robot)
        leader_model = model if world.leader_robot is world.robot else ArmModel(world.leader_robot)
        skeletons = {leader: ArmSkeleton(leader_model, world.leader_start.transform)}
        for ns in followers:
            if ns == leader or ns in skeletons:
                raise ValueError(f'followers: namespace {ns!r} given twice (or equal to the leader)')
            skeletons[ns] = ArmSkeleton(model)
        return cls(leader, skeletons, wall_plate(world.wall, world.initial_pose[:3], config), config)

    @property
    def followers(self) -> list[str]:
        return [ns for ns in self.skeletons if ns != self.leader]

    def add_leader_state(self, q: np.ndarray) -> np.ndarray:
        """The leader's tool position for ``q``, appended to the path if it is ``path_spacing`` or more
        from the last point kept (the first one always is)."""
        _, position = self.skeletons[self.leader].tool_pose(q)
        if not self.path or np.linalg.norm(position - self.path[-1]) >= self.config.path_spacing:
            self.path.append(position)
            self.path_version += 1
        return position

    def frame(self, positions: Mapping[str, np.ndarray], wrenches: Mapping[str, np.ndarray]) -> SceneFrame:
        """The scene for the given joint positions (namespace -> q; an arm without one is left out) and
        sensor readings (follower namespace -> wrench on the sensor, sensor frame)."""
        arms = {ns: self.skeletons[ns].points(q) for ns, q in positions.items()}
        arrows = {}
        for ns, wrench in wrenches.items():
            if ns in positions and ns != self.leader:
                skeleton = self.skeletons[ns]
                arrow = force_arrow(arms[ns][-1], skeleton.tool_force(positions[ns], wrench), self.config)
                if arrow is not None:
                    arrows[ns] = arrow
        path = np.array(self.path) if self.path else np.zeros((0, 3))
        return SceneFrame(arms, arrows, path, self.wall)
