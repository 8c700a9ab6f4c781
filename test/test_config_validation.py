"""Bad robot and scenario files fail at load with a message naming the key."""

import copy
import re

import numpy as np
import pytest
import yaml
from arm_sim.ik import UnreachablePoseError, solve_ik
from arm_sim.robot_config import RobotConfig
from conftest import ROBOT_YAML
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, scenario_from_dict
from hybrid_common.config import ConfigError


@pytest.fixture
def robot_dict():
    return yaml.safe_load(ROBOT_YAML.read_text())['robot']


@pytest.fixture
def scenario_source():
    return copy.deepcopy(load_scenario('const_step').source)


def mutate(data, dotted, value=None, delete=False):
    node = data
    *path, last = dotted.split('.')
    for key in path:
        node = node[int(key)] if isinstance(node, list) else node[key]
    if delete:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


@pytest.mark.parametrize(
    'dotted, value, delete, message',
    [
        ('gravity', None, True, 'robot.gravity: missing'),
        ('dh', [[0, 0, 0, 0]] * 3, False, 'robot.dh: expected a list of 7 rows'),
        ('links.2.mass', -1.0, False, 'robot.links[2].mass: expected a positive'),
        ('links.0.inertia', [1, 1], False, 'robot.links[0].inertia: expected a list of 3'),
        ('dh.3.alpha', 'pie', False, 'robot.dh[3].alpha: expected a number'),
        ('torque_limits', [1, 2, 3], False, 'robot.torque_limits: expected a list of 6'),
        ('colour', 'red', False, 'robot.colour: unknown key'),
    ],
)
def test_bad_robot_file(robot_dict, dotted, value, delete, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        RobotConfig.from_dict(mutate(robot_dict, dotted, value, delete))


@pytest.mark.parametrize(
    'dotted, value, delete, message',
    [
        ('follower.gains', None, True, 'follower.gains: missing'),
        ('follower.gains.K_pp', [400, 400, 400], False, 'follower.gains.K_pp: expected a list of 6 positive numbers'),
        ('follower.gains.K_fd', [40, 40, -40, 10, 10, 10], False, 'follower.gains.K_fd[2]: expected a positive number'),
        (
            'follower.selection_force',
            [0, 2, 0, 0, 0, 0],
            False,
            'follower.selection_force: expected 6 entries each 0 or 1',
        ),
        ('follower.selection_position', [1, 1, 1, 1, 1, 1], False, 'S_p + S_f must equal I'),
        ('follower.controller', 'pid', False, 'follower.controller: expected one of'),
        ('wall.model', 'jelly', False, 'wall.model: expected one of'),
        ('wall.repulsive.eta', 0.0, False, 'wall.repulsive.eta: expected a positive number'),
        ('initial_pose', [0, 0.6, 1], False, 'initial_pose: expected a list of 6'),
        ('duration_s', 'long', False, 'duration_s: expected a number'),
        ('follower.force_reference.terms', [{'type': 'square'}], False, 'terms[0].type: expected one of'),
        ('leader.trajectory.type', 'spiral', False, 'leader.trajectory.type: expected one of'),
        ('plant.substeps', 0, False, 'plant.substeps: expected an integer >= 1'),
        ('follower.gain', {}, False, 'follower.gain: unknown key'),
    ],
)
def test_bad_scenario_file(scenario_source, dotted, value, delete, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        scenario_from_dict(mutate(scenario_source, dotted, value, delete))


def test_scenario_file_path_and_unknown_name(tmp_path, scenario_source):
    path = tmp_path / 'mine.yaml'
    scenario_source['follower']['gains']['K_fp'] = [5, 5, 5, 1, 1, 1]
    path.write_text(yaml.safe_dump(scenario_source))
    assert load_scenario(path).follower.control.gains.K_fp[1] == 5
    with pytest.raises(ConfigError, match='unknown scenario'):
        load_scenario('no_such_scenario')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('follower: [unclosed')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_scenario(bad)


def test_unreachable_initial_pose_is_reported(scenario_source, arm):
    scenario_source['initial_pose'] = [0.0, 3.0, 1.0, 0.0, 1.0, 0.0]  # 3 m away: beyond the arm's reach
    sc = scenario_from_dict(scenario_source)
    with pytest.raises(UnreachablePoseError, match='unreachable'):
        HeadlessSimulation(sc)
    with pytest.raises(ValueError, match='6 finite numbers'):
        solve_ik(arm, np.array([0.0, np.nan, 1, 0, 0, 0]), np.zeros(6))
