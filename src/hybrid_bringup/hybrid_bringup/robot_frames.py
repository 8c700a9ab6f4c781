"""The arms as a bag describes them: URDF on ``/robot_description``, link frames on ``/tf_static`` and ``/tf``.

What Foxglove's 3D panel (or RViz with ``ros2 bag play``) needs to draw both arms from the bag alone,
computed from the recorded joint states by forward kinematics (pure: no rclpy; messages are built and
serialized with the rosbags typestore, which knows ``tf2_msgs/msg/TFMessage`` for Jazzy although no
wheel provides its Python type).

Names. Every link and joint of an arm is prefixed ``<namespace>_`` (``leader_link_3``,
``follower_wrist_1_link``): the joint names are then exactly those of the arm's ``joint_states``
(:func:`arm_sim.robot_config.graph_joint_names`), and a leader and a follower never share a frame.
The thesis arm's URDF is :func:`arm_sim.urdf.to_urdf`; a URDF arm's is its file with every name
prefixed and ``package://`` URIs resolved to ``file://`` (:func:`arm_sim.robot_data.resolve_package_uris`).

Frames. ``world`` is the follower's base frame (README *Conventions*); each arm's URDF root hangs from
it: the follower's base frame *is* ``world``, the leader's base is placed by the scenario's
``leader.transform``. :meth:`ArmFrames.static_transforms` holds ``world`` -> root and every fixed joint
(plus, for one follower, its wrench frame under the sensor frame), :meth:`ArmFrames.transforms` the
moving joints at one joint state: parent link -> child link, exactly the URDF's tree.
``/robot_description`` holds one URDF of the whole scene (``world`` and every arm, each placed by a
fixed joint), the URDF each arm alone is on ``/<namespace>/robot_description``.
"""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from arm_sim.robot_config import RobotConfig, RobotDescription, graph_joint_names
from arm_sim.robot_data import resolve_package_uris
from arm_sim.task_space import RigidTransform
from arm_sim.urdf import to_urdf
from arm_sim.urdf_robot import UrdfRobotConfig
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from hybrid_bringup.bag_repair import AddedTopic, rewrite_bag
from hybrid_bringup.scenario import Scenario, load_scenario

WORLD_FRAME = 'world'
"""The root of the bag's frame tree: the follower's base frame, in which the thesis's X and F are expressed."""

ROBOT_DESCRIPTION_TOPIC = '/robot_description'
"""std_msgs/String: the URDF of the whole scene (every arm under ``world``), written once at the bag's start."""

TF_TOPIC, TF_STATIC_TOPIC = '/tf', '/tf_static'
"""tf2_msgs/TFMessage: the moving joints per recorded joint state; world placements and fixed joints once."""

TF_TYPE, STRING_TYPE = 'tf2_msgs/msg/TFMessage', 'std_msgs/msg/String'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
MOVING = frozenset({'revolute', 'prismatic', 'continuous'})
"""URDF joint types whose transform depends on the joint state (the others are fixed)."""

Transform = tuple[str, str, pin.SE3]
"""(parent frame, child frame, placement of the child in the parent)."""


def prefixed_urdf(text: str, prefix: str, name: str | None = None) -> str:
    """The URDF ``text`` with every link, joint and material name prefixed (and the references to them);
    elements other than links, joints and materials (transmissions, gazebo plugins) are left out."""
    root = ET.fromstring(text)
    robot = ET.Element('robot', {'name': name or f'{prefix}{root.get("name", "robot")}'})
    for element in root:
        if element.tag not in ('link', 'joint', 'material'):
            continue
        element.set('name', prefix + element.get('name', ''))
        for ref in element.iter():
            if ref is element:
                continue
            if ref.tag in ('parent', 'child') and ref.get('link') is not None:
                ref.set('link', prefix + ref.get('link', ''))
            elif ref.tag == 'mimic' and ref.get('joint') is not None:
                ref.set('joint', prefix + ref.get('joint', ''))
            elif ref.tag == 'material' and ref.get('name'):
                ref.set('name', prefix + ref.get('name', ''))
        robot.append(element)
    return ET.tostring(robot, encoding='unicode')


def arm_urdf(robot: RobotDescription, prefix: str) -> str:
    """The URDF of one arm with names prefixed by ``prefix`` (see the module docstring)."""
    if isinstance(robot, RobotConfig):
        return to_urdf(robot, prefix, name=f'{prefix}arm')
    return resolve_package_uris(prefixed_urdf(robot.urdf_path.read_text(), prefix))


def _placement(transform: RigidTransform) -> pin.SE3:
    return pin.SE3(np.asarray(transform.rotation, dtype=float), np.asarray(transform.translation, dtype=float))


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` of a URDF: its name, type and the links it connects."""

    name: str
    kind: str
    parent: str
    child: str


def urdf_joints(urdf: str) -> list[UrdfJoint]:
    """The joints of a URDF in document order."""
    out = []
    for joint in ET.fromstring(urdf).iter('joint'):
        parent, child = joint.find('parent'), joint.find('child')
        if parent is None or child is None:
            continue
        name, kind = joint.get('name', ''), joint.get('type', 'fixed')
        out.append(UrdfJoint(name, kind, parent.get('link', ''), child.get('link', '')))
    return out


def root_link(urdf: str) -> str:
    """The link that is no joint's child."""
    children = {j.child for j in urdf_joints(urdf)}
    roots = [link.get('name', '') for link in ET.fromstring(urdf).iter('link') if link.get('name') not in children]
    if len(roots) != 1:
        raise ValueError(f'URDF has {len(roots)} root links {roots}, expected one')
    return roots[0]


class ArmFrames:
    """The frame tree of one arm in namespace ``namespace`` (see the module docstring).

    ``world_from_base``: the arm's base frame in ``world`` (identity for the follower, ``leader.transform``
    for the leader). ``wrench_frame``: the ``frame_id`` of the arm's wrench messages, hung under its sensor
    frame (None: none).
    """

    def __init__(
        self,
        namespace: str,
        robot: RobotDescription,
        world_from_base: RigidTransform,
        wrench_frame: str | None = None,
    ) -> None:
        self.namespace = namespace.strip('/')
        self.prefix = f'{self.namespace}_'
        self.urdf = arm_urdf(robot, self.prefix)
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        self.joints = urdf_joints(self.urdf)
        self.root = root_link(self.urdf)
        self.joint_names = graph_joint_names(robot, '', self.namespace)
        self._q = pin.neutral(self.model)
        self._index = [self._q_index(n) for n in self.joint_names]
        if isinstance(robot, UrdfRobotConfig):
            for name, value in robot.locked_joints:
                self._q[self._q_index(self.prefix + name)] = value
            base = robot.base_frame
        else:
            base = self.root[len(self.prefix) :]  # the DH arm's base is link_0, its URDF root
        self._frame = {f.name: fid for fid, f in enumerate(self.model.frames)}
        pin.framesForwardKinematics(self.model, self.data, self._q)
        root_from_base = self.data.oMf[self._frame[self.prefix + base]]  # fixed: the base never moves
        self.world_from_root = _placement(world_from_base) * root_from_base.inverse()
        sensor = robot.sensor_frame if isinstance(robot, UrdfRobotConfig) else 'flange'
        self.sensor_frame = self.prefix + sensor
        self.wrench_frame = wrench_frame
        self._moving = [j for j in self.joints if j.kind in MOVING]
        self._fixed = [j for j in self.joints if j.kind not in MOVING]

    def _q_index(self, joint_name: str) -> int:
        if not self.model.existJointName(joint_name):
            raise ValueError(f'{self.namespace}: joint {joint_name!r} is not in the URDF')
        joint = self.model.joints[self.model.getJointId(joint_name)]
        if joint.nq != 1:
            raise ValueError(f'{self.namespace}: joint {joint_name!r} has {joint.nq} configuration values, expected 1')
        return int(joint.idx_q)

    def configuration(self, names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
        """The model's q for a joint state (names in any order; joints it lacks keep their locked/neutral value)."""
        q = self._q.copy()
        index = dict(zip(self.joint_names, self._index, strict=True))
        for name, value in zip(names, positions, strict=True):
            if name in index:
                q[index[name]] = value
        return q

    def _relative(self, joints: Iterable[UrdfJoint]) -> list[Transform]:
        oMf, frame = self.data.oMf, self._frame
        return [(j.parent, j.child, oMf[frame[j.parent]].actInv(oMf[frame[j.child]])) for j in joints]

    def static_transforms(self) -> list[Transform]:
        """``world`` -> root, every fixed joint, and the wrench frame under the sensor frame."""
        pin.framesForwardKinematics(self.model, self.data, self._q)
        out: list[Transform] = [(WORLD_FRAME, self.root, self.world_from_root), *self._relative(self._fixed)]
        if self.wrench_frame and self.wrench_frame != self.sensor_frame:
            out.append((self.sensor_frame, self.wrench_frame, pin.SE3.Identity()))
        return out

    def moving_frames(self) -> list[tuple[str, str]]:
        """(parent, child) of every moving joint, in the order of :meth:`transforms`."""
        return [(j.parent, j.child) for j in self._moving]

    def transforms(self, names: Sequence[str], positions: Sequence[float]) -> list[Transform]:
        """Every moving joint at the joint state (``names``, ``positions``): parent link -> child link."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(names, positions))
        return self._relative(self._moving)

    def world_placement(self, frame: str, names: Sequence[str], positions: Sequence[float]) -> pin.SE3:
        """A link frame in ``world`` at a joint state (forward kinematics of this arm's own URDF)."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(names, positions))
        return self.world_from_root * self.data.oMf[self._frame[frame]]


def scene_urdf(arms: Sequence[ArmFrames], name: str = 'hybrid_scene') -> str:
    """One URDF of every arm under a ``world`` link, each root placed by a fixed joint ``world_to_<root>``."""
    robot = ET.Element('robot', {'name': name})
    ET.SubElement(robot, 'link', {'name': WORLD_FRAME})
    for arm in arms:
        joint = ET.SubElement(robot, 'joint', {'name': f'{WORLD_FRAME}_to_{arm.root}', 'type': 'fixed'})
        xyz = ' '.join(f'{v:.12g}' for v in arm.world_from_root.translation)
        rpy = ' '.join(f'{v:.12g}' for v in pin.rpy.matrixToRpy(arm.world_from_root.rotation))
        ET.SubElement(joint, 'origin', {'xyz': xyz, 'rpy': rpy})
        ET.SubElement(joint, 'parent', {'link': WORLD_FRAME})
        ET.SubElement(joint, 'child', {'link': arm.root})
        robot.extend(ET.fromstring(arm.urdf))
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'


class TfWriter:
    """Builds and serializes the messages of this module with a rosbags ``typestore``."""

    def __init__(self, typestore: Typestore) -> None:
        self.store = typestore
        t = typestore.types
        self._tf, self._stamped = t[TF_TYPE], t['geometry_msgs/msg/TransformStamped']
        self._header, self._time = t['std_msgs/msg/Header'], t['builtin_interfaces/msg/Time']
        self._transform, self._vector = t['geometry_msgs/msg/Transform'], t['geometry_msgs/msg/Vector3']
        self._quaternion, self._string = t['geometry_msgs/msg/Quaternion'], t[STRING_TYPE]

    def tf_message(self, transforms: Sequence[Transform], stamp_ns: int) -> bytes:
        """CDR bytes of one TFMessage holding ``transforms``, every one stamped ``stamp_ns``."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        values = [(sec, nanosec, *_values(placement)) for _, _, placement in transforms]
        return self.serialize([(parent, child) for parent, child, _ in transforms], values)

    def serialize(self, frames: Sequence[tuple[str, str]], values: Sequence[tuple]) -> bytes:
        """CDR bytes of a TFMessage: per (parent, child) frame pair its (sec, nanosec, x, y, z, qx, qy, qz, qw)."""
        items: list[Any] = []
        for (parent, child), (sec, nanosec, x, y, z, qx, qy, qz, qw) in zip(frames, values, strict=True):
            header = self._header(stamp=self._time(sec=sec, nanosec=nanosec), frame_id=parent)
            transform = self._transform(
                translation=self._vector(x=x, y=y, z=z), rotation=self._quaternion(x=qx, y=qy, z=qz, w=qw)
            )
            items.append(self._stamped(header=header, child_frame_id=child, transform=transform))
        return bytes(self.store.serialize_cdr(self._tf(transforms=items), TF_TYPE))

    def template(self, frames: Sequence[tuple[str, str]]) -> TfTemplate:
        """A :class:`TfTemplate` for TFMessages of these (parent, child) frames, always in this order."""
        return TfTemplate(self, frames)

    def string_message(self, text: str) -> bytes:
        """CDR bytes of one std_msgs/String."""
        return bytes(self.store.serialize_cdr(self._string(data=text), STRING_TYPE))


def _values(placement: pin.SE3) -> list[float]:
    """translation x, y, z and quaternion x, y, z, w of a placement."""
    return pin.SE3ToXYZQUAT(placement).tolist()


class TfTemplate:
    """TFMessages of fixed frames, fast: serialized once by the typestore, then only their numbers rewritten.

    For given frame names every message has the same CDR layout; the template is serialized with a
    distinct marker in every number, and the offsets of the markers are where each message's stamp
    (int32 sec, uint32 nanosec) and 7 doubles (translation, quaternion) go. Equal, byte for byte, to
    :meth:`TfWriter.tf_message` (``test/test_bag_tf.py`` decodes the result with another reader).
    """

    _STAMP = struct.Struct('<iI')
    _DOUBLES = struct.Struct('<7d')

    def __init__(self, writer: TfWriter, frames: Sequence[tuple[str, str]]) -> None:
        self.frames = list(frames)
        markers = [  # distinct sec, nanosec and doubles per transform
            (0x5EC0_0000 + i, 0x0A50_0000 + i, *(1e9 + 16.0 * i + j + 0.25 for j in range(7)))
            for i in range(len(frames))
        ]
        self._bytes = writer.serialize(self.frames, markers)
        self._offsets = [
            (self._find(self._STAMP.pack(m[0], m[1])), self._find(self._DOUBLES.pack(*m[2:]))) for m in markers
        ]

    def _find(self, pattern: bytes) -> int:
        at = self._bytes.find(pattern)
        if at < 0 or self._bytes.find(pattern, at + 1) >= 0:
            raise ValueError('TFMessage template: a marker is not found exactly once')
        return at

    def message(self, placements: Sequence[pin.SE3], stamp_ns: int) -> bytes:
        """CDR bytes of the TFMessage of :attr:`frames` at ``placements``, every transform stamped ``stamp_ns``."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        buf = bytearray(self._bytes)
        for (stamp_at, values_at), placement in zip(self._offsets, placements, strict=True):
            self._STAMP.pack_into(buf, stamp_at, sec, nanosec)
            self._DOUBLES.pack_into(buf, values_at, *_values(placement))
        return bytes(buf)


def scenario_arms(scenario: Scenario, followers: Sequence[str], leader: str = 'leader') -> list[ArmFrames]:
    """The leader and every follower of a graph run of ``scenario`` (one follower: its wrench frame too)."""
    wrench = scenario.sensor.frame_id if len(followers) == 1 else None  # one frame name for every follower
    arms = [ArmFrames(leader, scenario.leader_robot, scenario.leader.transform)]
    arms += [ArmFrames(ns, scenario.robot, RigidTransform.identity(), wrench) for ns in followers]
    return arms


def add_robot_frames(bag: Path, scenario: Scenario, followers: Sequence[str], leader: str = 'leader') -> int:
    """Rewrite ``bag`` with ``/robot_description``, ``/<ns>/robot_description``, ``/tf_static`` (at the start)
    and one ``/tf`` per recorded ``/<ns>/joint_states`` (same log time, stamped as the state); returns
    the messages added. See :func:`hybrid_bringup.bag_repair.rewrite_bag`."""
    store = get_typestore(Stores.ROS2_JAZZY)
    writer = TfWriter(store)
    arms = scenario_arms(scenario, followers, leader)
    by_topic = {f'/{arm.namespace}/joint_states': arm for arm in arms}
    topics = [
        AddedTopic(ROBOT_DESCRIPTION_TOPIC, STRING_TYPE, latched=True),
        *(AddedTopic(f'/{arm.namespace}{ROBOT_DESCRIPTION_TOPIC}', STRING_TYPE, latched=True) for arm in arms),
        AddedTopic(TF_STATIC_TOPIC, TF_TYPE, latched=True),
        AddedTopic(TF_TOPIC, TF_TYPE),
    ]
    with Reader(bag) as reader:
        start = reader.start_time
    head = [
        (ROBOT_DESCRIPTION_TOPIC, writer.string_message(scene_urdf(arms))),
        *((f'/{arm.namespace}{ROBOT_DESCRIPTION_TOPIC}', writer.string_message(arm.urdf)) for arm in arms),
        (TF_STATIC_TOPIC, writer.tf_message([t for arm in arms for t in arm.static_transforms()], start)),
    ]

    templates = {topic: writer.template(arm.moving_frames()) for topic, arm in by_topic.items()}

    def derived(topic: str, _log_time: int, raw: bytes) -> list[tuple[str, bytes]]:
        arm = by_topic.get(topic)
        if arm is None:
            return []
        msg: Any = store.deserialize_cdr(raw, JOINT_STATE_TYPE)
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        placements = [t[2] for t in arm.transforms(list(msg.name), msg.position)]
        return [(TF_TOPIC, templates[topic].message(placements, stamp))]

    return rewrite_bag(bag, topics, head, derived)


def main(argv: list[str] | None = None) -> int:
    """``python -m hybrid_bringup.robot_frames BAG [--scenario FILE] [--followers NS ...]``: add the frames to
    a run's bag (the graph runner does it after a completed run; a failed or interrupted one is left without)."""
    import argparse
    import json
    import sys

    p = argparse.ArgumentParser(description="Add /robot_description, /tf_static and /tf to a run's bag.")
    p.add_argument('bag', type=Path)
    p.add_argument('--scenario', type=Path, default=None, help='scenario file (default: BAG/../scenario.yaml)')
    p.add_argument('--followers', nargs='+', default=None, help="default: run_info.json's, else 'follower'")
    args = p.parse_args(argv)
    info_file = args.bag.parent / 'run_info.json'
    info = json.loads(info_file.read_text()) if info_file.exists() else {}
    followers = args.followers or info.get('followers') or ['follower']
    with Reader(args.bag) as reader:
        if any(c.topic == TF_TOPIC for c in reader.connections):
            print(f'{args.bag} has {TF_TOPIC} already', file=sys.stderr)
            return 1
    added = add_robot_frames(args.bag, load_scenario(args.scenario or args.bag.parent / 'scenario.yaml'), followers)
    print(f'{args.bag}: {added} messages added ({ROBOT_DESCRIPTION_TOPIC}, {TF_STATIC_TOPIC}, {TF_TOPIC})')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
