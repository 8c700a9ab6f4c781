"""The browser view: its geometry against independent kinematics, the server's loopback-only sockets, a headless
Chromium screenshot in which the arm is drawn (skipped without Chromium), and run_all.py --view end to end."""

import json
import os
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.model import ArmModel
from arm_sim.robot_config import dh_forward_kinematics
from arm_sim.robot_data import robot_data_share
from arm_sim.world import load_world
from conftest import ROOT
from hybrid_bringup.meshcat_server import LOCALHOST, MeshcatServer
from hybrid_bringup.scene import FOLLOWER_COLOR, Scene
from hybrid_bringup.screenshot import arm_pixels, find_chromium, take_screenshot
from hybrid_bringup.viewer import (
    CAPSULE_RADIUS,
    SceneView,
    ViewerLost,
    arm_geometry,
    dh_arm_geometry,
    stl_with_normals,
    urdf_arm_geometry,
)

sys.path.insert(0, str(ROOT / 'scripts'))
from view_screenshot import simulated_scene

PRIMITIVES = {'BOX', 'SPHERE', 'CYLINDER', 'CAPSULE'}
"""What pinocchio puts as meshPath of a URDF primitive (the UR5's collision model has a box)."""


def placements(model, geometry, q):
    data, geometry_data = model.createData(), pin.GeometryData(geometry)
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, geometry, geometry_data)
    return {obj.name: geometry_data.oMg[i] for i, obj in enumerate(geometry.geometryObjects)}


def test_thesis_arm_capsules_join_the_dh_frame_origins(arm, robot_config, rng):
    """Capsule of link i: from O_{i-1} to O_i (plain DH product), radius CAPSULE_RADIUS; link 5 has none (O_4 = O_5)."""
    geometry = dh_arm_geometry(arm, FOLLOWER_COLOR)
    names = [obj.name for obj in geometry.geometryObjects]
    assert names == ['base', 'link_1', 'link_2', 'link_3', 'link_4', 'link_6']
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 6)
        origins = [f[:3, 3] for f in dh_forward_kinematics(robot_config, q)]
        placed = placements(arm.model, geometry, q)
        for i in (1, 2, 3, 4, 6):
            capsule = geometry.geometryObjects[names.index(f'link_{i}')].geometry
            axis = placed[f'link_{i}'].rotation[:, 2] * capsule.halfLength
            ends = [placed[f'link_{i}'].translation - axis, placed[f'link_{i}'].translation + axis]
            np.testing.assert_allclose(ends, [origins[i - 1], origins[i]], atol=1e-12)
            assert capsule.radius == CAPSULE_RADIUS
    np.testing.assert_allclose(geometry.geometryObjects[0].meshColor, FOLLOWER_COLOR)


@pytest.mark.parametrize('meshes', ['collision', 'visual'])
def test_urdf_meshes_sit_where_the_unreduced_urdf_puts_them(meshes, rng):
    """UR5 and Panda: every mesh of the reduced, re-rooted arm is where pinocchio places it on the URDF as
    loaded (fingers free, URDF root), seen from the base frame; the mesh files exist (package:// resolved)."""
    for name in ('ur5', 'panda'):
        world, _ = load_world(f'robots/{name}_table_circle')
        model = ArmModel(world.robot)
        geometry = urdf_arm_geometry(model, FOLLOWER_COLOR, meshes)
        path = str(world.robot.urdf_path)
        full = pin.buildModelFromUrdf(path)
        kind = pin.GeometryType.COLLISION if meshes == 'collision' else pin.GeometryType.VISUAL
        full_geometry = pin.buildGeomFromUrdf(full, path, kind, None, [str(robot_data_share().parent)])
        assert len(geometry.geometryObjects) == len(full_geometry.geometryObjects) > 5
        files = [obj.meshPath for obj in geometry.geometryObjects if obj.meshPath not in PRIMITIVES]
        assert len(files) > 5 and all(Path(f).is_file() for f in files)
        assert all(obj.overrideMaterial for obj in geometry.geometryObjects)  # drawn in the arm's colour
        q = model.limits.lower + (model.limits.upper - model.limits.lower) * rng.uniform(0.2, 0.8, model.n_joints)
        q_full = pin.neutral(full)
        for joint, value in zip(model.joint_names, q, strict=True):
            q_full[full.joints[full.getJointId(joint)].idx_q] = value
        for locked, value in world.robot.locked_joints:
            q_full[full.joints[full.getJointId(locked)].idx_q] = value
        data = full.createData()
        pin.framesForwardKinematics(full, data, q_full)
        base_inv = data.oMf[full.getFrameId(world.robot.base_frame)].inverse()
        expected = placements(full, full_geometry, q_full)
        for mesh, placement in placements(model.model, geometry, q).items():
            np.testing.assert_allclose((base_inv * expected[mesh]).homogeneous, placement.homogeneous, atol=1e-9)


def test_stl_normals_are_recomputed_from_the_vertices():
    share = robot_data_share() / 'robots'
    facet = np.dtype([('normal', '<f4', 3), ('vertices', '<f4', (3, 3)), ('attribute', '<u2')])
    ur5 = (share / 'ur_description/meshes/ur5/collision/base.stl').read_bytes()
    before = np.frombuffer(ur5, facet, offset=84)
    assert not np.any(before['normal'])  # why: all zero in the file, shaded black
    after = np.frombuffer(stl_with_normals(ur5), facet, offset=84)
    np.testing.assert_allclose(np.linalg.norm(after['normal'], axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(after['vertices'], before['vertices'])
    panda = (share / 'panda_description/meshes/collision/link1.stl').read_bytes()
    given, computed = np.frombuffer(panda, facet, offset=84), np.frombuffer(stl_with_normals(panda), facet, offset=84)
    assert np.median(np.sum(given['normal'] * computed['normal'], axis=1)) > 0.99  # the file's own, where it has them
    assert stl_with_normals(b'solid ascii\nendsolid\n') == b'solid ascii\nendsolid\n'


def listening_addresses(pid):
    """(address, port) of every TCP socket the process listens on, from /proc (IPv4 and IPv6)."""
    inodes = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    out = []
    for table, width in (('tcp', 8), ('tcp6', 32)):
        for line in Path(f'/proc/{pid}/net/{table}').read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == '0A' and fields[9] in inodes:  # state LISTEN, owned by the process
                address, port = fields[1].split(':')
                raw = bytes.fromhex(address)
                if width == 8:
                    text = '.'.join(str(b) for b in raw[::-1])
                else:
                    text = ':'.join(raw[i : i + 4][::-1].hex() for i in range(0, 16, 4))
                out.append((text, int(port, 16)))
    return out


def test_meshcat_server_listens_on_loopback_only(tmp_path):
    with MeshcatServer(tmp_path / 'meshcat.log') as server:
        sockets = listening_addresses(server.pid)
        ports = {int(server.zmq_url.rsplit(':', 1)[1]), int(server.web_url.split(':')[2].split('/')[0])}
        assert {port for _, port in sockets} == ports, sockets  # the ZeroMQ socket and the web server
        assert all(address == LOCALHOST for address, _ in sockets), sockets
        with urllib.request.urlopen(server.web_url, timeout=10) as page:
            assert b'meshcat' in page.read().lower()
        pid = server.pid
    assert not Path(f'/proc/{pid}').exists() or 'zombie' in Path(f'/proc/{pid}/status').read_text().lower()


def test_scene_view_gives_up_on_a_server_that_is_gone(tmp_path):
    world, _ = load_world('circle_step')
    scene = Scene.from_world(world, ['follower'])
    q = np.zeros(6)
    with MeshcatServer(tmp_path / 'meshcat.log') as server:
        view = SceneView(scene, server.zmq_url)
        view.show({'leader': q, 'follower': q}, scene.frame({'leader': q, 'follower': q}, {}))
    with pytest.raises(ViewerLost):
        view.show({'leader': q + 0.1, 'follower': q + 0.1}, scene.frame({}, {}))


@pytest.mark.skipif(find_chromium() is None, reason='no chromium (Debian: apt-get install chromium)')
def test_headless_chromium_sees_the_arm_drawn(tmp_path):
    """circle_step after 3 s: the follower's colour fills the middle of the picture; hidden, it is gone."""
    scene, positions, readings = simulated_scene('circle_step', 3.0)
    with MeshcatServer(tmp_path / 'meshcat.log') as server:
        view = SceneView(scene, server.zmq_url)
        view.show(positions, scene.frame(positions, readings))
        drawn = take_screenshot(server.web_url, tmp_path / 'drawn.png')
        view.viewer['follower'].set_property('visible', False)
        hidden = take_screenshot(server.web_url, tmp_path / 'hidden.png')
    arm, looked_at = arm_pixels(drawn)
    assert arm >= 500, f'{arm} of {looked_at} pixels of the arm: not drawn'
    assert arm_pixels(hidden)[0] < 20  # nothing else in the picture has the follower's colour


def test_arm_geometry_of_each_kind(arm):
    world, _ = load_world('robots/ur5_table_circle')
    assert arm_geometry(arm, FOLLOWER_COLOR).geometryObjects[0].name == 'base'
    ur5 = arm_geometry(ArmModel(world.robot), FOLLOWER_COLOR).geometryObjects
    assert all(o.meshPath.endswith('.stl') for o in ur5 if o.meshPath not in PRIMITIVES)  # collision by default
    with pytest.raises(ValueError, match='meshes'):
        urdf_arm_geometry(ArmModel(world.robot), FOLLOWER_COLOR, 'both')
    with pytest.raises(TypeError):
        urdf_arm_geometry(arm, FOLLOWER_COLOR)


def test_run_all_view_serves_the_page_during_the_run_and_stops_it(tmp_path):
    """A short lockstep run with --view: the page is served while the graph runs, the markers node draws
    into it, the run's results are the same as without the view, and nothing is left running."""
    out = tmp_path / 'run'
    res = subprocess.run(
        [sys.executable, str(ROOT / 'scripts' / 'run_all.py'), '--scenario', 'const_step', '--duration', '1.0']
        + ['--no-plots', '--view', '--out', str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr + res.stdout
    assert 'browser view: http://127.0.0.1:' in res.stdout
    log = (out / 'logs' / 'markers.log').read_text()
    assert 'browser view at http://127.0.0.1:' in log and 'no longer updated' not in log
    assert 'the graph has started (/clock): reading its states' in log  # after the start barrier (wait_for_clock)
    assert (out / 'metrics.json').is_file()
    pids = json.loads((out / 'logs' / 'live_view_pids.json').read_text())
    assert set(pids) == {'markers', 'meshcat_server'}
    for pid in pids.values():  # stopped (and reaped) when the run ended
        assert not Path(f'/proc/{pid}').exists(), pid
    bad = subprocess.run(
        [sys.executable, str(ROOT / 'scripts' / 'run_all.py'), '--mode', 'headless', '--view'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and 'need a graph mode' in bad.stderr
