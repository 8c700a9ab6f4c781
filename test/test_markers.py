"""The 3D scene (hybrid_bringup.scene) against independent kinematics, its MarkerArray, and the markers node."""

import time

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.contact import Wall, WallConfig
from arm_sim.model import ArmModel
from arm_sim.robot_config import dh_forward_kinematics, graph_joint_names
from arm_sim.world import initial_states, load_world
from hybrid_bringup.scene import MIN_FORCE_N, ArmSkeleton, Scene, SceneConfig, force_arrow, wall_plate
from wall_sensor.sensor import ForceTorqueSensor


def spun_until(executor, condition, timeout=10.0):
    """Spin until ``condition()`` holds or ``timeout`` s have passed; the condition's last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.02)
    return condition()


def marker_points(marker):
    return np.array([[p.x, p.y, p.z] for p in marker.points])


def test_thesis_arm_skeleton_is_the_dh_product(arm, robot_config, rng):
    """Base origin, joint i's origin = DH frame i-1 (i = 1..6), tool = DH frame 6: plain numpy, not pinocchio."""
    skeleton = ArmSkeleton(arm)
    for _ in range(8):
        q = rng.uniform(-2.5, 2.5, 6)
        frames = dh_forward_kinematics(robot_config, q)
        expected = np.vstack([np.zeros(3), *[f[:3, 3] for f in frames]])
        np.testing.assert_allclose(skeleton.points(q), expected, atol=1e-12)


def test_urdf_skeleton_is_the_urdf_joint_frames_in_the_base_frame(rng):
    """UR5 and Panda: the skeleton equals the joint frames of the URDF as pinocchio loads it (not re-rooted,
    fingers not removed), expressed in the robot file's base frame."""
    for name in ('ur5', 'panda'):
        world, _ = load_world(f'robots/{name}_table_circle')
        model = ArmModel(world.robot)
        full = pin.buildModelFromUrdf(str(world.robot.urdf_path))
        full_data = full.createData()
        skeleton = ArmSkeleton(model)
        for _ in range(3):
            q = model.limits.lower + (model.limits.upper - model.limits.lower) * rng.uniform(0.2, 0.8, model.n_joints)
            q_full = pin.neutral(full)
            for joint, value in zip(model.joint_names, q, strict=True):
                q_full[full.joints[full.getJointId(joint)].idx_q] = value
            pin.forwardKinematics(full, full_data, q_full)
            pin.updateFramePlacements(full, full_data)
            base_inv = full_data.oMf[full.getFrameId(world.robot.base_frame)].inverse()
            joints = [(base_inv * full_data.oMi[full.getJointId(j)]).translation for j in model.joint_names]
            tool = (base_inv * full_data.oMf[full.getFrameId(world.robot.tool_frame)]).translation
            np.testing.assert_allclose(skeleton.points(q)[1:], np.vstack([*joints, tool]), atol=1e-9)


def test_leader_tool_is_mapped_into_the_world_by_the_leader_transform():
    """panda_follows_ur5: the leader UR5's base is moved and turned; its path point equals R p + t."""
    world, _ = load_world('robots/panda_follows_ur5')
    scene = Scene.from_world(world, ['follower'])
    leader = scene.skeletons['leader']
    init = initial_states(ArmModel(world.robot), world, leader.model)
    _, p_base = leader.model.flange_pose(leader.model.new_data(), init.leader_q)
    transform = world.leader_start.transform
    assert not transform.is_identity
    point = scene.add_leader_state(init.leader_q)
    np.testing.assert_allclose(point, transform.rotation @ p_base + transform.translation, atol=1e-12)
    # the leader starts on its trajectory, given in the follower's world
    pose, _, _ = world.leader_start.trajectory.sample(0.0)
    np.testing.assert_allclose(point, pose[:3], atol=1e-6)
    np.testing.assert_allclose(scene.frame({'leader': init.leader_q}, {}).arms['leader'][-1], point, atol=1e-12)


def test_wall_plate_lies_on_the_wall_plane():
    for normal, offset in (([0.0, 1.0, 0.0], 0.8), ([0.0, 0.0, 1.0], 0.1), ([1.0, 2.0, -0.5], 0.3)):
        wall = WallConfig.from_dict({'normal': normal, 'position': offset, 'model': 'spring_damper'})
        near = np.array([0.1, 0.6, 1.0])
        config = SceneConfig(wall_size=1.5, wall_thickness=0.02)
        plate = wall_plate(wall, near, config)
        n = wall.normal
        np.testing.assert_allclose(plate.rotation.T @ plate.rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(plate.rotation) == pytest.approx(1.0)
        np.testing.assert_allclose(plate.rotation[:, 2], n, atol=1e-12)
        front = plate.center - 0.5 * config.wall_thickness * n
        assert n @ front == pytest.approx(offset)  # the front face is the plane, the plate is behind it
        np.testing.assert_allclose(front, near - (n @ near - offset) * n, atol=1e-12)  # centred on near's foot
        np.testing.assert_allclose(plate.size, [1.5, 1.5, 0.02])
        rotation = pin.Quaternion(*plate.quaternion_xyzw[[3, 0, 1, 2]]).toRotationMatrix()
        np.testing.assert_allclose(rotation, plate.rotation, atol=1e-12)


@pytest.mark.parametrize('scenario', ['circle_step', 'robots/panda_table_circle'])
def test_force_arrow_is_the_contact_force_from_the_sensor_reading(scenario):
    """The arrow is F, the force the tool applies to the wall (the contact model's), recovered from what the
    wrist sensor reads in its own frame; the Panda's sensor sits 0.1034 m behind the tool point."""
    world, _ = load_world(scenario)
    model = ArmModel(world.robot)
    q = initial_states(model, world).follower_q
    _, p = model.flange_pose(model.new_data(), q)
    normal = np.array(world.wall.normal)
    wall_config = WallConfig.from_dict(
        {'normal': normal.tolist(), 'position': float(normal @ p) - 0.01, 'model': 'spring_damper'}
    )
    reading = ForceTorqueSensor(model, Wall(wall_config)).measure(q, np.zeros(model.n_joints))
    skeleton = ArmSkeleton(model)
    force = skeleton.tool_force(q, reading)
    expected = Wall(wall_config).wrench(p, np.zeros(3))[:3]
    np.testing.assert_allclose(force, expected, atol=1e-9)
    assert force @ normal == pytest.approx(100.0)  # k δ = 1e4 N/m * 0.01 m, into the wall
    start, end = force_arrow(p, force, SceneConfig(force_scale=0.002))
    np.testing.assert_allclose(end - start, 0.2 * normal, atol=1e-12)
    start, end = force_arrow(p, force)  # 0.02 m/N * 100 N is clipped to 0.6 m
    assert np.linalg.norm(end - start) == pytest.approx(0.6)
    assert force_arrow(p, np.full(3, MIN_FORCE_N / 10)) is None


def test_leader_path_keeps_a_point_every_path_spacing(arm):
    world, _ = load_world('circle_step')
    scene = Scene.from_world(world, ['follower'], config=SceneConfig(path_spacing=0.01, path_length=50))
    q = initial_states(arm, world).leader_q
    for _ in range(10):  # at rest: one point
        scene.add_leader_state(q)
    assert len(scene.path) == 1 and scene.path_version == 1
    skeleton = ArmSkeleton(arm)
    kept = [skeleton.points(q)[-1]]
    for k in range(1, 400):  # joint 1 turning: the tool moves ~1 mm per step
        qk = q + np.array([k * 1e-3, 0, 0, 0, 0, 0])
        point = skeleton.points(qk)[-1]
        if np.linalg.norm(point - kept[-1]) >= 0.01:
            kept.append(point)
        scene.add_leader_state(qk)
    assert 10 < len(kept) <= 50
    np.testing.assert_allclose(np.array(scene.path), kept, atol=1e-12)
    assert scene.path_version == len(kept)


def test_scene_config_is_validated():
    invalid = ({'force_scale': 0.0}, {'wall_size': -1.0}, {'path_length': 1}, {'max_arrow_length': np.nan})
    invalid += ({'path_spacing': -1.0},)
    for kwargs in invalid:
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            SceneConfig(**kwargs)
    world, _ = load_world('circle_step')
    with pytest.raises(ValueError, match='twice'):
        Scene.from_world(world, ['follower', 'follower'])


def test_marker_array_carries_the_scene(arm, robot_config):
    from builtin_interfaces.msg import Time
    from hybrid_bringup.markers_node import scene_markers
    from visualization_msgs.msg import Marker

    world, _ = load_world('circle_step')
    scene = Scene.from_world(world, ['follower_1', 'follower_2'], config=SceneConfig(path_length=3))
    init = initial_states(arm, world)
    for dq in (0.0, 0.01, 0.02, 0.03):
        scene.add_leader_state(init.leader_q + dq)
    pressing = np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])  # on the sensor, along its z axis
    positions = {'leader': init.leader_q, 'follower_1': init.follower_q, 'follower_2': init.follower_q + 0.1}
    frame = scene.frame(positions, {'follower_1': pressing, 'follower_2': np.zeros(6)})
    stamps = {'follower_1': Time(sec=3, nanosec=10)}
    markers = scene_markers(frame, 'leader', ['follower_1', 'follower_2'], stamps).markers
    by_ns = {m.ns: m for m in markers}
    assert set(by_ns) == {
        *(f'{arm}/{part}' for arm in ('leader', 'follower_1', 'follower_2') for part in ('links', 'joints')),
        'wall',
        'follower_1/force',
        'follower_2/force',
        'leader/path',
    }
    assert all(m.header.frame_id == 'world' for m in markers)
    for ns, q in positions.items():
        expected = np.vstack([np.zeros(3), *[f[:3, 3] for f in dh_forward_kinematics(robot_config, q)]])
        np.testing.assert_allclose(marker_points(by_ns[f'{ns}/links']), expected, atol=1e-12)
        np.testing.assert_allclose(marker_points(by_ns[f'{ns}/joints']), expected[1:-1], atol=1e-12)
        assert by_ns[f'{ns}/links'].type == Marker.LINE_STRIP
    assert by_ns['follower_1/links'].header.stamp == Time(sec=3, nanosec=10)
    arrow = by_ns['follower_1/force']
    assert (arrow.type, arrow.action) == (Marker.ARROW, Marker.ADD)
    rotation = dh_forward_kinematics(robot_config, init.follower_q)[-1][:3, :3]
    np.testing.assert_allclose(
        marker_points(arrow), [frame.arms['follower_1'][-1], frame.arms['follower_1'][-1] - 0.4 * rotation[:, 2]]
    )
    assert by_ns['follower_2/force'].action == Marker.DELETE  # no force, no arrow
    path = by_ns['leader/path']
    assert len(path.points) == 3  # path_length: the newest three
    np.testing.assert_allclose(marker_points(path)[-1], ArmSkeleton(arm).points(init.leader_q + 0.03)[-1])
    wall = by_ns['wall']
    assert wall.type == Marker.CUBE
    np.testing.assert_allclose([wall.pose.position.y, wall.scale.z], [0.8 + 0.005, 0.01])


def test_markers_node_publishes_the_scene_of_the_states_it_reads(context):
    """In process: joint states and a wrench in, a MarkerArray with every namespace out on /markers."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from hybrid_bringup.markers_node import MARKERS_TOPIC, MarkersNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    world, _ = load_world('circle_step')
    init = initial_states(ArmModel(world.robot), world)
    node = MarkersNode(world, context=context, parameter_overrides=[Parameter('rate_hz', Parameter.Type.DOUBLE, 50.0)])
    peer = rclpy.create_node('markers_peer', context=context)
    received = []
    peer.create_subscription(MarkerArray, MARKERS_TOPIC, received.append, 10)
    pubs = {
        'leader': peer.create_publisher(JointState, '/leader/joint_states', 10),
        'follower': peer.create_publisher(JointState, '/follower/joint_states', 10),
        'wrench': peer.create_publisher(WrenchStamped, '/follower/wrench', 10),
    }
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)

    def spin_until(condition, timeout=10.0):
        return spun_until(executor, condition, timeout)

    try:
        assert spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()) and received)
        assert {m.ns for m in received[-1].markers} == {'wall', 'follower/force', 'leader/path'}  # no state yet
        wrench = WrenchStamped()
        wrench.header.frame_id = 'follower_ft_sensor'
        wrench.wrench.force.z = 15.0
        for k in range(5):  # repeated (best effort); the leader moves, so that it has a path
            for ns, q in (('leader', init.leader_q + 0.01 * k), ('follower', init.follower_q)):
                names = graph_joint_names(world.robot, '', ns)
                pubs[ns].publish(JointState(name=names, position=q.tolist()))
            pubs['wrench'].publish(wrench)
            spin_until(lambda: False, 0.05)
        expected = {f'{arm}/{part}' for arm in ('leader', 'follower') for part in ('links', 'joints')}
        expected |= {'wall', 'follower/force', 'leader/path'}

        def complete():
            return bool(received) and {m.ns for m in received[-1].markers if m.action == 0} == expected

        assert spin_until(complete), [(m.ns, m.action) for m in received[-1].markers]
        links = next(m for m in received[-1].markers if m.ns == 'follower/links')
        np.testing.assert_allclose(marker_points(links), ArmSkeleton(ArmModel(world.robot)).points(init.follower_q))
        assert node.dropped == 0
        pubs['follower'].publish(JointState(name=['wrong'] * 6, position=[0.0] * 6))
        assert spin_until(lambda: node.dropped_by_reason['names'] >= 1)
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_markers_node_waiting_for_clock_reads_nothing_before_the_graph_starts(context):
    """wait_for_clock (run_all's setting): no subscription on the graph's topics (so none that the start barrier
    could count as the graph's) until /clock has started."""
    import rclpy
    from hybrid_bringup.markers_node import MarkersNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    world, _ = load_world('circle_step')
    node = MarkersNode(world, context=context, parameter_overrides=[Parameter('wait_for_clock', value=True)])
    peer = rclpy.create_node('clock_peer', context=context)
    clock = peer.create_publisher(Clock, '/clock', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)
    try:
        assert not node.subscribed
        assert peer.count_subscribers('/follower/joint_states') == 0
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not node.subscribed:
            clock.publish(Clock())
            executor.spin_once(timeout_sec=0.05)
        assert node.subscribed

        def graph_shows(clock_readers, wrench_readers):
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                if (peer.count_subscribers('/clock'), peer.count_subscribers('/follower/wrench')) == (
                    clock_readers,
                    wrench_readers,
                ):
                    return True
                executor.spin_once(timeout_sec=0.05)
            return False

        assert graph_shows(0, 1)  # the clock subscription is gone once it has served; the wrench is read
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()
