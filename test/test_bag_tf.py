"""The bag's /robot_description, /tf_static and /tf (hybrid_bringup.robot_frames), read back with an independent
MCAP reader (Foxglove's ``mcap`` + ``mcap-ros2-support``, not rosbags), equal the project's forward kinematics.

The bag is written here with rosbags (joint states of both arms at a few random configurations), then
completed by ``add_robot_frames`` as the graph runner does after a run. The check composes the decoded
transforms from ``world`` down to each arm's tool frame (quaternions turned into matrices here, not by
pinocchio) and compares with :meth:`arm_sim.model.ArmModel.flange_pose` of the same joint state (the
DH model of ``config/robot.yaml``, or the reduced, re-rooted URDF model), mapped into the world by
``leader.transform`` for the leader: a different model-building path from the URDF the bag carries.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotConfig, graph_joint_names
from hybrid_bringup.robot_frames import add_robot_frames
from hybrid_bringup.scenario import load_scenario
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
PERIOD_NS = 10_000_000
STATES = 5
TOL = 1e-9  # [m] and rotation-matrix entries: double round-off through URDF text (12 digits) and quaternions


def tool_frame(robot) -> str:
    return 'flange' if isinstance(robot, RobotConfig) else robot.tool_frame


def write_joint_states(bag: Path, scenario) -> dict[str, list[np.ndarray]]:
    """A bag of STATES joint states per arm (random q inside the joint limits), names in reverse order."""
    rng = np.random.default_rng(7)
    arms = {'leader': scenario.leader_robot, 'follower': scenario.robot}
    T = STORE.types
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    states: dict[str, list[np.ndarray]] = {}
    conns = {
        ns: writer.add_connection(f'/{ns}/joint_states', 'sensor_msgs/msg/JointState', typestore=STORE) for ns in arms
    }
    for k in range(STATES):
        for ns, robot in arms.items():
            limits = ArmModel(robot).limits
            lower, upper = np.maximum(limits.lower, -np.pi), np.minimum(limits.upper, np.pi)
            q = rng.uniform(lower, upper)
            states.setdefault(ns, []).append(q)
            names = graph_joint_names(robot, '', ns)
            sec, nanosec = divmod(k * PERIOD_NS, 1_000_000_000)
            stamp = T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)
            msg = T['sensor_msgs/msg/JointState'](
                header=T['std_msgs/msg/Header'](stamp=stamp, frame_id=''),
                name=names[::-1],
                position=q[::-1].copy(),
                velocity=np.zeros(len(q)),
                effort=np.zeros(len(q)),
            )
            writer.write(conns[ns], 1_000 + k * PERIOD_NS, STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    writer.close()
    return states


def decoded(bag: Path) -> dict[str, list]:
    """topic -> decoded messages of the bag's MCAP file, by mcap-ros2-support."""
    (mcap_file,) = bag.glob('*.mcap')
    out: dict[str, list] = {}
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


def matrix(transform) -> np.ndarray:
    """geometry_msgs/Transform (as mcap-ros2-support decodes it) -> 4x4, quaternion expanded by hand."""
    x, y, z, w = (transform.rotation.x, transform.rotation.y, transform.rotation.z, transform.rotation.w)
    out = np.eye(4)
    out[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    out[:3, 3] = [transform.translation.x, transform.translation.y, transform.translation.z]
    return out


def in_world(frame: str, parents: dict[str, tuple[str, np.ndarray]]) -> np.ndarray:
    """The pose of ``frame`` in ``world`` by walking the tree child -> parent."""
    pose = np.eye(4)
    while frame != 'world':
        frame, step = parents[frame]
        pose = step @ pose
    return pose


@pytest.mark.parametrize('name', ['circle_step', 'robots/panda_follows_ur5'])
def test_bag_frames_decode_and_equal_forward_kinematics(tmp_path, name):
    scenario = load_scenario(name)
    bag = tmp_path / 'bag'
    states = write_joint_states(bag, scenario)
    add_robot_frames(bag, scenario, ['follower'])
    topics = decoded(bag)

    # one scene URDF on /robot_description: world and every link of both arms, prefixed per arm
    (scene,) = topics['/robot_description']
    links = {link.get('name', '') for link in ET.fromstring(scene.data).iter('link')}
    assert 'world' in links
    for ns, robot in (('leader', scenario.leader_robot), ('follower', scenario.robot)):
        (own,) = topics[f'/{ns}/robot_description']
        own_links = {link.get('name', '') for link in ET.fromstring(own.data).iter('link')}
        assert own_links and all(link.startswith(f'{ns}_') for link in own_links) and own_links <= links
        assert f'{ns}_{tool_frame(robot)}' in own_links
        assert 'package://' not in own.data
        assert pin.buildModelFromXML(own.data).nq >= 6
    assert pin.buildModelFromXML(scene.data).nq >= 12

    (static,) = topics['/tf_static']
    parents = {t.child_frame_id: (t.header.frame_id, matrix(t.transform)) for t in static.transforms}
    assert parents[scenario.sensor.frame_id][0] == f'follower_{"flange" if name == "circle_step" else "panda_link8"}'
    tf = topics['/tf']
    assert len(tf) == 2 * STATES  # one per recorded joint state
    for k in range(STATES):
        stamp = k * PERIOD_NS
        now = dict(parents)
        for msg in tf[2 * k : 2 * k + 2]:
            for t in msg.transforms:
                assert t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec == stamp
                assert t.header.frame_id in links and t.child_frame_id in links
                now[t.child_frame_id] = (t.header.frame_id, matrix(t.transform))
        for ns, robot, transform in (
            ('leader', scenario.leader_robot, scenario.leader.transform),
            ('follower', scenario.robot, None),
        ):
            model = ArmModel(robot)
            rot, pos = model.flange_pose(model.new_data(), states[ns][k])
            if transform is not None:
                rot, pos = transform.rotation @ rot, transform.rotation @ pos + transform.translation
            pose = in_world(f'{ns}_{tool_frame(robot)}', now)
            assert np.max(np.abs(pose[:3, 3] - pos)) < TOL, (ns, k, pose[:3, 3], pos)
            assert np.max(np.abs(pose[:3, :3] - rot)) < TOL, (ns, k)
