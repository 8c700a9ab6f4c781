"""The browser view: both arms, the wall, the force and the leader's path in pinocchio's meshcat visualizer.

Why meshcat (``meshcat`` 0.3.2 from PyPI, driven by ``pinocchio.visualize.MeshcatVisualizer``) and not the
Foxglove SDK's WebSocket server: meshcat serves its own three.js page, so any browser on this machine
shows the arm at ``http://127.0.0.1:7000/static/`` with nothing else installed and no network (the page
and its scripts come from the wheel); the Foxglove server needs the Foxglove app (desktop, or the web app
loaded from foxglove.dev), and for ROS users Foxglove and RViz already get ``/markers``
(:mod:`hybrid_bringup.markers_node`). pinocchio's visualizer places every geometry by the arm's own model,
the one the plants and controllers use. The server, bound to 127.0.0.1 only, is
:mod:`hybrid_bringup.meshcat_server`; this module draws into it (no rclpy here).

Geometry. The thesis arm has no meshes: each link is a capsule from its joint's origin to the next
joint's origin (to the flange for link 6), the base a disc (:func:`dh_arm_geometry`).
A URDF arm shows its URDF's meshes (``package://`` resolved through :func:`arm_sim.robot_data.package_dirs`),
reduced and re-rooted at the base frame as :mod:`arm_sim.urdf_robot` does with the model
(:func:`urdf_arm_geometry`), in the arm's colour. By default the *collision* meshes: STL files of
0.1-0.3 MB per arm (UR5, Panda) that a browser shows within a second, where the visual COLLADA meshes
(6-11 MB per arm) took over 20 s to parse in a software-rendered headless Chromium (``meshes='visual'``
selects them).

``scripts/run_all.py --view`` starts the server with the run and has the markers node draw into it;
``scripts/view_screenshot.py`` draws a headless run's last state and takes a picture of the page.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
from arm_sim.model import ArmModel
from arm_sim.robot_data import package_dirs
from arm_sim.urdf_robot import UrdfRobotConfig

from hybrid_bringup.scene import (
    FOLLOWER_COLOR,
    FORCE_COLOR,
    LEADER_COLOR,
    PATH_COLOR,
    WALL_COLOR,
    Scene,
    SceneFrame,
)

CAPSULE_RADIUS = 0.045
"""Radius of the thesis arm's link capsules [m] (their rounded ends show the joints)."""
BASE_SIZE = (0.12, 0.04)
"""Radius and height of the thesis arm's base disc [m]."""
ARROW_SHAFT_RADIUS, ARROW_HEAD_RADIUS, ARROW_HEAD_LENGTH = 0.012, 0.03, 0.06
"""The force arrow's shaft and head [m]."""
MIN_SEGMENT_M = 1e-9
"""A link segment shorter than this has no capsule (O_4 = O_5 of the thesis arm)."""


def _color_int(rgba: tuple[float, ...]) -> int:
    r, g, b = (int(round(255 * c)) for c in rgba[:3])
    return (r << 16) + (g << 8) + b


def _along(direction: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """A rotation taking ``axis`` onto ``direction`` (both non-zero)."""
    a, d = axis / np.linalg.norm(axis), direction / np.linalg.norm(direction)
    return pin.Quaternion.FromTwoVectors(a, d).toRotationMatrix()


def dh_arm_geometry(model: ArmModel, rgba: tuple[float, ...]) -> pin.GeometryModel:
    """Capsules between successive joint origins (to the flange for the last link; none for a zero-length
    link) and a base disc: six objects for the thesis arm, so that the view sends few transforms per frame."""
    m = model.model
    geometry = pin.GeometryModel()
    color = np.array(rgba, dtype=float)

    def add(name: str, joint: int, placement: pin.SE3, shape: Any) -> None:
        obj = pin.GeometryObject(name, joint, m.getFrameId(m.names[joint]), placement, shape)
        obj.meshColor = color
        geometry.addGeometryObject(obj)

    add('base', 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.5 * BASE_SIZE[1]])), coal.Cylinder(*BASE_SIZE))
    flange = m.frames[model.flange_frame_id]
    for joint in range(1, m.njoints):
        end = m.jointPlacements[joint + 1].translation if joint + 1 < m.njoints else flange.placement.translation
        length = float(np.linalg.norm(end))
        if length > MIN_SEGMENT_M:
            placement = pin.SE3(_along(end, np.array([0.0, 0.0, 1.0])), 0.5 * end)
            add(f'link_{joint}', joint, placement, coal.Capsule(CAPSULE_RADIUS, length))
    return geometry


MESH_KINDS: dict[str, pin.GeometryType] = {'collision': pin.GeometryType.COLLISION, 'visual': pin.GeometryType.VISUAL}
"""Which of a URDF's meshes the view shows (see the module docstring)."""


def urdf_arm_geometry(model: ArmModel, rgba: tuple[float, ...], meshes: str = 'collision') -> pin.GeometryModel:
    """The URDF's ``meshes`` (:data:`MESH_KINDS`) on ``model`` (a URDF :class:`ArmModel`), coloured ``rgba``."""
    config = model.config
    if not isinstance(config, UrdfRobotConfig):
        raise TypeError(f'urdf_arm_geometry: {type(config).__name__} is not a URDF robot')
    if meshes not in MESH_KINDS:
        raise ValueError(f'meshes: expected one of {list(MESH_KINDS)}, got {meshes!r}')
    path = str(config.urdf_path)
    full = pin.buildModelFromUrdf(path)
    geometry = pin.buildGeomFromUrdf(full, path, MESH_KINDS[meshes], None, package_dirs())
    reference = pin.neutral(full)
    locked = []
    for name, value in config.locked_joints:
        jid = full.getJointId(name)
        reference[full.joints[jid].idx_q] = value
        locked.append(jid)
    reduced = full
    if locked:
        reduced, geometry = pin.buildReducedModel(full, geometry, locked, reference)
    if list(reduced.names) != list(model.model.names):
        raise ValueError(f'{path}: the reduced URDF joints {list(reduced.names)} differ from the arm model')
    base_from_root = reduced.frames[reduced.getFrameId(config.base_frame)].placement.inverse()
    color = np.array(rgba, dtype=float)
    for i in range(len(geometry.geometryObjects)):
        obj = geometry.geometryObjects[i]
        if obj.parentJoint == 0:  # as arm_sim.urdf_robot re-roots the model's root frames
            obj.placement = base_from_root * obj.placement
        obj.meshColor = color
        obj.overrideMaterial = True  # the arm's colour, also on meshes that carry their own
        geometry.geometryObjects[i] = obj
    return geometry


STL_FACET = np.dtype([('normal', '<f4', 3), ('vertices', '<f4', (3, 3)), ('attribute', '<u2')])
"""One triangle of a binary STL file (after its 80-byte header and uint32 count)."""


def stl_with_normals(contents: bytes) -> bytes:
    """A binary STL with every facet normal recomputed from its vertices (right-hand rule).

    The UR5's collision meshes in example-robot-data carry all-zero normals, which three.js shades black.
    Anything that is not a well-formed binary STL is returned unchanged.
    """
    if len(contents) < 84:
        return contents
    count = int(np.frombuffer(contents, '<u4', 1, 80)[0])
    if len(contents) != 84 + STL_FACET.itemsize * count:
        return contents  # ASCII STL, or not an STL
    facets = np.frombuffer(contents, STL_FACET, count, 84).copy()
    v = facets['vertices'].astype(float)
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    facets['normal'] = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
    return contents[:84] + facets.tobytes()


def arm_geometry(model: ArmModel, rgba: tuple[float, ...], meshes: str = 'collision') -> pin.GeometryModel:
    """What the view draws of an arm: a URDF arm's ``meshes``, or the thesis arm's capsules."""
    if isinstance(model.config, UrdfRobotConfig):
        return urdf_arm_geometry(model, rgba, meshes)
    return dh_arm_geometry(model, rgba)


def camera_view(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(orbit target, camera position), world frame: between the base and the wall, seen from the robot's
    side of the wall, obliquely and from above."""
    normal, in_plane = scene.wall.rotation[:, 2], scene.wall.rotation[:, 0]
    front = scene.wall.center - 0.5 * scene.wall.size[2] * normal
    target = 0.7 * front  # nearer the wall than the base: the tool works there
    return target, target - 1.4 * normal + 1.0 * in_plane + np.array([0.0, 0.0, 0.4])


REPLY_TIMEOUT_MS = 2000
"""How long :class:`SceneView` waits for the meshcat server to acknowledge a command before giving up."""


class ViewerLost(RuntimeError):
    """The meshcat server did not answer within :data:`REPLY_TIMEOUT_MS` (it stopped, or is stuck)."""


class SceneView:
    """One :class:`~hybrid_bringup.scene.Scene` drawn in a meshcat server (``zmq_url``); ``meshes``: which
    meshes of a URDF arm (:data:`MESH_KINDS`)."""

    def __init__(self, scene: Scene, zmq_url: str, meshes: str = 'collision') -> None:
        import meshcat
        import meshcat.geometry as g
        from pinocchio.visualize import MeshcatVisualizer

        class Visualizer(MeshcatVisualizer):
            """pinocchio's visualizer, with STL normals recomputed (:func:`stl_with_normals`)."""

            def loadMeshFromFile(self, geometry_object: pin.GeometryObject) -> Any:
                if Path(geometry_object.meshPath).suffix.lower() == '.stl':
                    contents = stl_with_normals(Path(geometry_object.meshPath).read_bytes())
                    return g.StlMeshGeometry.from_stream(io.BytesIO(contents))
                return super().loadMeshFromFile(geometry_object)

        self._g = g
        self.scene = scene
        self.viewer = meshcat.Visualizer(zmq_url=zmq_url)
        self._set_timeouts()
        self.arms: dict[str, Any] = {}
        self._shown: dict[str, np.ndarray] = {}  # the configuration each arm was last drawn in
        self._path_version = -1  # the scene's path_version last drawn
        for ns, skeleton in scene.skeletons.items():
            rgba = LEADER_COLOR if ns == scene.leader else FOLLOWER_COLOR
            visual = Visualizer(skeleton.model.model, None, arm_geometry(skeleton.model, rgba, meshes))
            visual.initViewer(viewer=self.viewer)
            visual.loadViewerModel(rootNodeName=ns)
            base = np.eye(4)
            base[:3, :3], base[:3, 3] = skeleton.base.rotation, skeleton.base.translation
            self.viewer[ns].set_transform(base)
            self.arms[ns] = visual
        wall = scene.wall
        material = g.MeshLambertMaterial(color=_color_int(WALL_COLOR), transparent=True, opacity=WALL_COLOR[3])
        self.viewer['wall'].set_object(g.Box(wall.size.tolist()), material)
        self.viewer['wall'].set_transform(wall.homogeneous)
        red = g.MeshLambertMaterial(color=_color_int(FORCE_COLOR))
        for ns in scene.followers:
            self.viewer[f'{ns}_force/shaft'].set_object(g.Cylinder(1.0, ARROW_SHAFT_RADIUS), red)
            head = g.Cylinder(1.0, radiusTop=0.0, radiusBottom=ARROW_HEAD_RADIUS)  # a cone, its tip along +y
            self.viewer[f'{ns}_force/head'].set_object(head, red)
            self.viewer[f'{ns}_force'].set_property('visible', False)
        self.set_camera(*camera_view(scene))

    def _set_timeouts(self) -> None:
        """A bounded wait for each reply (meshcat's REQ socket would block forever on a dead server)."""
        import zmq

        socket = self.viewer.window.zmq_socket
        socket.setsockopt(zmq.RCVTIMEO, REPLY_TIMEOUT_MS)
        socket.setsockopt(zmq.SNDTIMEO, REPLY_TIMEOUT_MS)
        socket.setsockopt(zmq.LINGER, 0)

    def set_camera(self, target: np.ndarray, position: np.ndarray) -> None:
        """Look at ``target`` from ``position`` (world frame).

        meshcat 0.3.2's camera always orbits the page's origin, so the scene (and meshcat's world axes with it)
        is shifted by -``target`` and the camera placed at ``position - target``; meshcat's floor grid is hidden.
        """
        shift = np.eye(4)
        shift[:3, 3] = -np.asarray(target, dtype=float)
        self.viewer['/meshcat'].set_transform(shift)
        self.viewer['/Axes'].set_transform(shift)
        self.viewer['/Grid'].set_property('visible', False)  # it would float at the target's height
        x, y, z = (float(v) for v in np.asarray(position) - np.asarray(target))
        self.viewer['/Cameras/default/rotated/<object>'].set_property('position', [x, z, -y])  # three.js: y up

    def show(self, positions: dict[str, np.ndarray], frame: SceneFrame) -> None:
        """Place the arms at ``positions`` (namespace -> q) and draw ``frame``'s arrows and leader path.

        Raises :class:`ViewerLost` if the server stops answering.
        """
        import zmq

        try:
            self._show(positions, frame)
        except zmq.ZMQError as exc:
            raise ViewerLost(f'the meshcat server did not answer ({exc})') from None

    def _show(self, positions: dict[str, np.ndarray], frame: SceneFrame) -> None:
        for ns, q in positions.items():  # an arm that has not moved is not sent again
            q = np.asarray(q, dtype=float)
            if ns not in self._shown or not np.array_equal(self._shown[ns], q):
                self.arms[ns].display(q)
                self._shown[ns] = q.copy()
        for ns in self.scene.followers:
            arrow = frame.arrows.get(ns)
            self.viewer[f'{ns}_force'].set_property('visible', arrow is not None)
            if arrow is not None:
                self._place_arrow(ns, *arrow)
        if len(frame.leader_path) >= 2 and self.scene.path_version != self._path_version:
            self._path_version = self.scene.path_version
            g = self._g
            line = g.Line(g.PointsGeometry(frame.leader_path.T), g.LineBasicMaterial(color=_color_int(PATH_COLOR)))
            self.viewer['leader_path'].set_object(line)

    def _place_arrow(self, ns: str, start: np.ndarray, end: np.ndarray) -> None:
        length = float(np.linalg.norm(end - start))
        head = min(ARROW_HEAD_LENGTH, 0.5 * length)
        direction = (end - start) / length
        rotation = _along(direction, np.array([0.0, 1.0, 0.0]))  # meshcat cylinders stand along y
        for part, centre, height in (
            ('shaft', start + 0.5 * (length - head) * direction, length - head),
            ('head', end - 0.5 * head * direction, head),
        ):
            transform = np.eye(4)
            transform[:3, :3] = rotation @ np.diag([1.0, height, 1.0])
            transform[:3, 3] = centre
            self.viewer[f'{ns}_force/{part}'].set_transform(transform)
