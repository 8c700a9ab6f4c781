"""Markers node: the arms, the wall, the force and the leader's path as ``visualization_msgs/MarkerArray``.

For RViz (fixed frame ``world``) or Foxglove's 3D panel, beside a running graph::

    python -m hybrid_bringup.markers_node --ros-args -p scenario_file:=circle_step
    python scripts/run_all.py --scenario circle_step --mode realtime --markers   # started with the run

(the same ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` as the graph). It only reads: the graph
runs the same with or without it (lockstep stays bit-identical to headless).

Parameters (read-only, validated at start-up, ranges in the descriptors; unknown ones are refused)
    ``scenario_file`` (string)          scenario name or path: the arms, the leader transform, the wall
    ``leader_namespace`` (string)       default 'leader'
    ``follower_namespaces`` (string[])  default ['follower'] (run_all --followers N: follower_1..N)
    ``rate_hz`` (double, 0.1..1000)     how often the markers are published, wall clock (default 20)
    ``path_length`` (int, 2..1e6)       leader tool positions kept for the path (default 1000)
    ``force_scale`` (double, 1e-6..10)  arrow length per newton [m/N] (default 0.02)
    ``meshcat_zmq_url`` (string)        also draw the scene in the browser view served there
                                        (:mod:`hybrid_bringup.meshcat_server`, e.g. 'tcp://127.0.0.1:6000');
                                        '' (default): markers only
    ``view_rate_hz`` (double, 0.1..100) how often the browser view is updated, wall clock (default 10)
    ``meshcat_meshes`` (string)         a URDF arm's meshes in the view: 'collision' (default) or 'visual'
    ``wait_for_clock`` (bool)           read the graph only once ``/clock`` has started (default false).
                                        run_all sets it: the graph's start barrier counts the readers each
                                        writer has matched, and a reader that is there before the run starts
                                        would count as one of the graph's own (seen: realtime runs that
                                        started before the follower controller had matched its inputs)

Topics
    sub ``/<arm>/joint_states``     every arm's sensor_msgs/JointState (best effort, volatile: a reader
                                    that never holds a writer back; it matches the graph's writers)
    sub ``/<follower>/wrench``      each follower's wrist-sensor geometry_msgs/WrenchStamped (sensor frame)
    pub ``/markers``                visualization_msgs/MarkerArray, frame ``world``, namespaces
                                    ``<arm>/links`` (line strip: base, joint origins, tool point),
                                    ``<arm>/joints`` (spheres at the joint origins), ``wall`` (cube),
                                    ``<follower>/force`` (arrow of F at the tool point, deleted while
                                    there is no contact) and ``<leader>/path`` (line strip of the
                                    leader's recent tool positions); stamp = the arm's newest state

The geometry is :mod:`hybrid_bringup.scene` (pure, tested without a graph).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from arm_sim.robot_config import graph_joint_names
from arm_sim.world import WorldSpec, load_world
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, WrenchStamped
from hybrid_common.conversions import joint_state_vectors, wrench_vector
from hybrid_common.graph import CLOCK, JOINT_STATES, WRENCH
from hybrid_common.inputs import CountsDrops, DropCounter
from hybrid_common.node_runner import run_node
from hybrid_common.parameters import ParameterCoercion, declare, reject_unknown_parameters, require
from hybrid_common.validation import MessageError, vector
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from hybrid_bringup.scene import (
    FOLLOWER_COLOR,
    FORCE_COLOR,
    LEADER_COLOR,
    PATH_COLOR,
    WALL_COLOR,
    WORLD_FRAME,
    Scene,
    SceneConfig,
    SceneFrame,
)
from hybrid_bringup.viewer import MESH_KINDS, SceneView, ViewerLost

MARKERS_TOPIC = '/markers'
"""Where the MarkerArray is published (absolute: one markers node shows every arm of the graph)."""

LINK_WIDTH = 0.03
"""Line width of the link strips [m]."""
JOINT_DIAMETER = 0.06
"""Diameter of the joint spheres [m]."""
PATH_WIDTH = 0.01
"""Line width of the leader's path [m]."""
ARROW_SIZE = (0.015, 0.04, 0.06)
"""Arrow shaft diameter, head diameter and head length [m] (Marker.scale of an arrow given by two points)."""

READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""How the markers node reads the graph: best effort and volatile match any writer and never hold it back."""


def _color(rgba: Sequence[float]) -> ColorRGBA:
    r, g, b, a = (float(v) for v in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def _points(rows: np.ndarray) -> list[Point]:
    return [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in rows]


def _marker(ns: str, kind: int, stamp: Time, rgba: Sequence[float], scale: Sequence[float] | np.ndarray) -> Marker:
    m = Marker()
    m.header.frame_id = WORLD_FRAME
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, 0, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
    m.color = _color(rgba)
    return m


def _deleted(ns: str, stamp: Time) -> Marker:
    m = Marker()
    m.header.frame_id = WORLD_FRAME
    m.header.stamp = stamp
    m.ns, m.id, m.action = ns, 0, Marker.DELETE
    return m


def scene_markers(frame: SceneFrame, leader: str, followers: Sequence[str], stamps: dict[str, Time]) -> MarkerArray:
    """The MarkerArray of one :class:`SceneFrame` (namespaces as in the module docstring).

    ``stamps``: each arm's newest state stamp (an arm without one gets time 0); the wall and the path
    carry the leader's.
    """
    zero = Time()
    out = MarkerArray()
    for ns, points in frame.arms.items():
        rgba = LEADER_COLOR if ns == leader else FOLLOWER_COLOR
        stamp = stamps.get(ns, zero)
        links = _marker(f'{ns}/links', Marker.LINE_STRIP, stamp, rgba, (LINK_WIDTH, 0.0, 0.0))
        links.points = _points(points)
        joints = _marker(f'{ns}/joints', Marker.SPHERE_LIST, stamp, rgba, (JOINT_DIAMETER,) * 3)
        joints.points = _points(points[1:-1])
        out.markers += [links, joints]
    leader_stamp = stamps.get(leader, zero)
    wall = _marker('wall', Marker.CUBE, leader_stamp, WALL_COLOR, frame.wall.size)
    (wall.pose.position,) = _points(frame.wall.center[None, :])
    qx, qy, qz, qw = (float(v) for v in frame.wall.quaternion_xyzw)
    wall.pose.orientation.x, wall.pose.orientation.y, wall.pose.orientation.z, wall.pose.orientation.w = qx, qy, qz, qw
    out.markers.append(wall)
    for ns in followers:
        stamp = stamps.get(ns, zero)
        if ns in frame.arrows:
            arrow = _marker(f'{ns}/force', Marker.ARROW, stamp, FORCE_COLOR, ARROW_SIZE)
            arrow.points = _points(np.vstack(frame.arrows[ns]))
            out.markers.append(arrow)
        else:
            out.markers.append(_deleted(f'{ns}/force', stamp))
    if len(frame.leader_path) >= 2:
        path = _marker(f'{leader}/path', Marker.LINE_STRIP, leader_stamp, PATH_COLOR, (PATH_WIDTH, 0.0, 0.0))
        path.points = _points(frame.leader_path)
        out.markers.append(path)
    else:
        out.markers.append(_deleted(f'{leader}/path', leader_stamp))
    return out


def _mesh_kind(value: object) -> str | None:
    if value in MESH_KINDS:
        return None
    return f"parameter 'meshcat_meshes': expected one of {list(MESH_KINDS)}, got {value!r}"


@dataclass(frozen=True)
class MarkersParameters:
    """The markers node's parameters (see the module docstring), as declared and validated."""

    scenario_file: str
    leader: str
    followers: list[str]
    rate_hz: float
    path_length: int
    force_scale: float
    meshcat_zmq_url: str
    view_rate_hz: float
    meshcat_meshes: str
    wait_for_clock: bool


def declare_markers_parameters(node: Node) -> MarkersParameters:
    """Declare the markers node's parameters (ranges in the descriptors) and refuse unknown ones."""
    ParameterCoercion(node)  # rate_hz:=20 stays a double
    scenario_file = declare(node, 'scenario_file', '', 'Scenario name (config/scenarios) or scenario file path')
    leader = declare(node, 'leader_namespace', 'leader', "The leader arm's namespace")
    followers = declare(node, 'follower_namespaces', ['follower'], "The follower arms' namespaces")
    rate = declare(
        node, 'rate_hz', 20.0, 'Marker publication rate, wall clock [Hz]', value_range=(0.1, 1000.0), kind='double'
    )
    path_length = declare(
        node, 'path_length', 1000, "Leader tool positions kept for the leader's path", value_range=(2, 1_000_000)
    )
    force_scale = declare(
        node, 'force_scale', 0.02, 'Force arrow length per newton [m/N]', value_range=(1e-6, 10.0), kind='double'
    )
    zmq_url = declare(node, 'meshcat_zmq_url', '', "Browser view (meshcat server's ZeroMQ address); '' = none")
    view_rate = declare(
        node, 'view_rate_hz', 10.0, 'Browser view update rate [Hz]', value_range=(0.1, 100.0), kind='double'
    )
    meshes = declare(
        node,
        'meshcat_meshes',
        'collision',
        "A URDF arm's meshes in the browser view",
        constraints=f'one of {list(MESH_KINDS)}',
        check=_mesh_kind,
    )
    wait_for_clock = declare(
        node,
        'wait_for_clock',
        False,
        "Subscribe to the graph's topics only once /clock has started (the graph's start barrier has passed)",
    )
    reject_unknown_parameters(node)
    namespaces = [str(f).strip('/') for f in followers]
    require(bool(namespaces), 'follower_namespaces', 'expected at least one namespace')
    return MarkersParameters(
        scenario_file, leader, namespaces, rate, path_length, force_scale, zmq_url, view_rate, meshes, wait_for_clock
    )


class MarkersNode(CountsDrops, Node):
    """Keeps every arm's newest state and the followers' newest wrench; publishes the scene at ``rate_hz``."""

    def __init__(self, world: WorldSpec | None = None, node_name: str = 'markers', **kwargs) -> None:
        """``world``: an already-loaded scenario world (tests); otherwise from ``scenario_file``.
        ``kwargs`` go to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``)."""
        super().__init__(node_name, **kwargs)
        params = declare_markers_parameters(self)
        self.leader, self.followers = params.leader, params.followers
        if world is None:
            require(bool(params.scenario_file), 'scenario_file', 'required (a scenario name or a file path)')
            world, _ = load_world(params.scenario_file)
        config = SceneConfig(force_scale=params.force_scale, path_length=params.path_length)
        self.scene = Scene.from_world(world, self.followers, self.leader, config)
        self._drops = DropCounter(self.get_logger())
        self._positions: dict[str, np.ndarray] = {}
        self._wrenches: dict[str, np.ndarray] = {}
        self._stamps: dict[str, Time] = {}
        self._subs: list[Subscription] = []
        self._clock_sub: Subscription | None = None
        if params.wait_for_clock:
            self._clock_sub = self.create_subscription(Clock, CLOCK.name, self._on_first_clock, READER_QOS)
        else:
            self._subscribe()
        self.view: SceneView | None = None
        self.view_updates = 0
        if params.meshcat_zmq_url:
            self.view = SceneView(self.scene, params.meshcat_zmq_url, params.meshcat_meshes)
            self._view_timer = self.create_timer(1.0 / params.view_rate_hz, self.update_view)
            self.get_logger().info(f'browser view at {self.view.viewer.url()} ({params.view_rate_hz:g} Hz)')
        self.published = 0
        self._pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, 10)
        self._timer = self.create_timer(1.0 / params.rate_hz, self.publish_markers)
        # last: hybrid_bringup.live_view waits for this line (scenario loaded, view drawn)
        self.get_logger().info(
            f'markers of {[self.leader, *self.followers]} on {MARKERS_TOPIC} at {params.rate_hz:g} Hz'
        )

    def _subscribe(self) -> None:
        for ns, skeleton in self.scene.skeletons.items():
            names = graph_joint_names(skeleton.model.config, '', ns)
            on_state = functools.partial(self._on_state, ns, names)
            self._subs.append(self.create_subscription(JointState, JOINT_STATES.in_namespace(ns), on_state, READER_QOS))
        for ns in self.followers:
            on_wrench = functools.partial(self._on_wrench, ns)
            self._subs.append(self.create_subscription(WrenchStamped, WRENCH.in_namespace(ns), on_wrench, READER_QOS))

    def _on_first_clock(self, _msg: Clock) -> None:
        if self._clock_sub is None:
            return
        self.destroy_subscription(self._clock_sub)
        self._clock_sub = None
        self._subscribe()
        self.get_logger().info('the graph has started (/clock): reading its states')

    @property
    def subscribed(self) -> bool:
        """Whether the node reads the graph's topics (with ``wait_for_clock``: since the first /clock)."""
        return bool(self._subs)

    def _on_state(self, ns: str, names: list[str], msg: JointState) -> None:
        try:
            (q,) = joint_state_vectors(msg, names, ('position',), f'{ns}/joint_states')
        except MessageError as exc:
            self._drops.exc(exc)
            return
        self._positions[ns] = q
        self._stamps[ns] = msg.header.stamp
        if ns == self.leader:
            self.scene.add_leader_state(q)

    def _on_wrench(self, ns: str, msg: WrenchStamped) -> None:
        try:
            self._wrenches[ns] = vector(wrench_vector(msg.wrench), 6, f'{ns}/wrench')
        except MessageError as exc:
            self._drops.exc(exc)

    def publish_markers(self) -> None:
        """Publish the scene of the newest states (arms without a state yet are left out)."""
        frame = self.scene.frame(self._positions, self._wrenches)
        self._pub.publish(scene_markers(frame, self.leader, self.followers, self._stamps))
        self.published += 1

    def update_view(self) -> None:
        """Draw the newest states in the browser view; a view that stopped answering is given up (logged)."""
        if self.view is None:
            return
        try:
            self.view.show(self._positions, self.scene.frame(self._positions, self._wrenches))
        except ViewerLost as exc:
            self.get_logger().warning(f'browser view: {exc}; markers go on, the view is no longer updated')
            self.view = None
            return
        self.view_updates += 1


def main(args: list[str] | None = None) -> int:
    return run_node(MarkersNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
