"""URDF arms (UR5, Panda): model loading, refusals, null space, limits, gain rule, closed-loop convergence.

Each check sets one computation against another: the null-space projection against its defining
property (J M^-1 τ_n = 0) and the explicit projector; the fast kernel against the readable thesis law
on a 7-joint arm with an offset sensor; the leader's base-frame reference against finite differences;
the scenario files' gains against the gain rule; the headless closed loop against its targets.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.euler import rotation_zyx
from arm_sim.ik import UnreachablePoseError, solve_ik
from arm_sim.limits import JointLimits, enforce_state_limits
from arm_sim.model import ArmModel
from arm_sim.plant import ArmPlant
from arm_sim.robot_config import graph_joint_names, load_robot_file
from arm_sim.task_space import (
    BaseFrameTrajectory,
    NullspaceGains,
    RigidTransform,
    nullspace_torque,
)
from arm_sim.trajectory import Circle
from arm_sim.world import initial_states
from hybrid_analysis.analysis import column_index, compute_metrics
from hybrid_analysis.gain_rule import derive_force_gain, rounded, thesis_force_bandwidth
from hybrid_bringup.headless import HeadlessSimulation, timeseries_columns
from hybrid_bringup.scenario import load_scenario
from hybrid_common.config import ConfigError
from hybrid_follower.hybrid import HybridController
from hybrid_follower.thesis_law import ThesisLaw

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / 'config' / 'robots'
ROBOT_SCENARIOS = (
    'robots/ur5_table_circle',
    'robots/ur5_table_line',
    'robots/panda_table_circle',
    'robots/panda_follows_ur5',
)


@pytest.fixture(scope='module')
def panda() -> ArmModel:
    return ArmModel(load_robot_file(ROBOTS / 'panda.yaml'))


@pytest.fixture(scope='module')
def ur5() -> ArmModel:
    return ArmModel(load_robot_file(ROBOTS / 'ur5.yaml'))


def _robot_file(tmp_path: Path, **robot: object) -> Path:
    import yaml

    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump({'robot': robot}))
    return path


# --- loading and refusals -----------------------------------------------------------------------


def test_urdf_models_have_their_joints_limits_and_frames(ur5: ArmModel, panda: ArmModel) -> None:
    assert ur5.n_joints == 6 and panda.n_joints == 7  # Panda's two finger joints are locked
    assert panda.joint_names == [f'panda_joint{i}' for i in range(1, 8)]
    np.testing.assert_array_equal(ur5.limits.effort, [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(panda.limits.velocity, [2.175] * 4 + [2.61] * 3)
    assert ur5.sensor_in_tool is None  # sensor at the tool point
    # Panda: sensor at the flange panda_link8, the tool point 0.1034 m further along its z.
    np.testing.assert_allclose(panda.sensor_in_tool.translation, [0, 0, -0.1034], atol=1e-9)
    assert graph_joint_names(panda.config, '', 'follower')[0] == 'follower_panda_joint1'


def test_reduced_panda_equals_the_full_model_with_fingers_at_zero(panda: ArmModel) -> None:
    """buildReducedModel (locked fingers) against the full URDF model: same tool pose, M and g."""
    full = pin.buildModelFromUrdf(str(panda.config.urdf_path))
    full.gravity = panda.model.gravity
    fdata, data = full.createData(), panda.new_data()
    rng = np.random.default_rng(3)
    tool = full.getFrameId('panda_hand_tcp')
    for _ in range(5):
        q = rng.uniform(panda.limits.lower, panda.limits.upper)
        qfull = np.concatenate([q, [0.0, 0.0]])
        pin.framesForwardKinematics(full, fdata, qfull)
        rot, pos = panda.flange_pose(data, q)
        np.testing.assert_allclose(pos, fdata.oMf[tool].translation, atol=1e-12)
        np.testing.assert_allclose(rot, fdata.oMf[tool].rotation, atol=1e-12)
        m_full = pin.crba(full, fdata, qfull)
        m = pin.crba(panda.model, data, q)
        np.testing.assert_allclose(np.triu(m), np.triu(m_full[:7, :7]), atol=1e-10)
        np.testing.assert_allclose(
            pin.computeGeneralizedGravity(panda.model, data, q),
            pin.computeGeneralizedGravity(full, fdata, qfull)[:7],
            atol=1e-10,
        )


@pytest.mark.parametrize(
    ('robot', 'key'),
    [
        ({'urdf': 'ur5', 'base_frame': 'base_link', 'tool_frame': 'no_such_frame'}, 'robot.tool_frame'),
        ({'urdf': 'ur5', 'base_frame': 'nowhere', 'tool_frame': 'tool0'}, 'robot.base_frame'),
        ({'urdf': 'ur5', 'base_frame': 'base_link', 'tool_frame': 'tool0', 'sensor_frame': 'x'}, 'robot.sensor_frame'),
        ({'urdf': 'missing.urdf', 'base_frame': 'a', 'tool_frame': 'b'}, 'robot.urdf'),
        (
            {'urdf': 'ur5', 'base_frame': 'base_link', 'tool_frame': 'tool0', 'locked_joints': {'nope': 0}},
            'robot.locked_joints',
        ),
        (
            {'urdf': 'ur5', 'base_frame': 'base_link', 'tool_frame': 'tool0', 'locked_joints': {'wrist_3_joint': 0}},
            'robot.urdf',  # 5 joints left
        ),
        (
            {'urdf': 'ur5', 'base_frame': 'base_link', 'tool_frame': 'tool0', 'rest_posture': [0, 0]},
            'robot.rest_posture',
        ),
    ],
)
def test_bad_robot_files_are_refused_naming_the_key(tmp_path: Path, robot: dict, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_robot_file(_robot_file(tmp_path, **robot))
    message = str(info.value)
    assert message.startswith(key) and '\n' not in message, message


def test_a_urdf_that_does_not_load_is_refused(tmp_path: Path) -> None:
    (tmp_path / 'broken.urdf').write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute">')
    with pytest.raises(ConfigError, match=r'^robot\.urdf: .*does not load'):
        load_robot_file(_robot_file(tmp_path, urdf='broken.urdf', base_frame='a', tool_frame='a'))


def test_fewer_than_six_joints_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r'^robot\.urdf: .* has 5 movable joints .* at least 6'):
        load_robot_file(
            _robot_file(
                tmp_path, urdf='ur5', base_frame='base_link', tool_frame='tool0', locked_joints={'elbow_joint': 0}
            )
        )


def test_a_pose_outside_the_workspace_is_refused_naming_the_key(ur5: ArmModel) -> None:
    scenario = load_scenario('robots/ur5_table_circle')
    far = dataclasses.replace(scenario, initial_pose=np.array([2.0, 0.0, 0.1, 0.0, 0.0, np.pi]))
    with pytest.raises(UnreachablePoseError, match=r'^initial_pose: task pose .* unreachable'):
        initial_states(ur5, far)


# --- the null-space term ------------------------------------------------------------------------


def test_nullspace_torque_is_dynamically_consistent(panda: ArmModel) -> None:
    """J M^-1 τ_n = 0 (no task acceleration) and τ_n = (I - J^T Λ J M^-1) τ_0 (the explicit projector)."""
    rng = np.random.default_rng(7)
    data = panda.new_data()
    gains = NullspaceGains(25.0, 10.0)
    for _ in range(10):
        q = rng.uniform(panda.limits.lower + 0.2, panda.limits.upper - 0.2)
        qd, rest = rng.normal(size=7), rng.uniform(panda.limits.lower, panda.limits.upper)
        terms = panda.terms(data, q, qd)
        m, j = terms.mass_matrix, terms.jacobian
        tau_n = nullspace_torque(m, j, q, qd, rest, gains, damping=0.0)
        minv = np.linalg.inv(m)
        assert np.abs(j @ minv @ tau_n).max() < 1e-9 * max(1.0, np.abs(tau_n).max())
        tau0 = m @ (gains.stiffness * (rest - q) - gains.damping * qd)
        lam = np.linalg.inv(j @ minv @ j.T)
        np.testing.assert_allclose(tau_n, (np.eye(7) - j.T @ lam @ j @ minv) @ tau0, atol=1e-8, rtol=1e-8)


def test_fast_kernel_equals_the_readable_law_on_the_panda() -> None:
    """HybridController vs ThesisLaw over a whole Panda run (7 joints, null space, offset sensor)."""
    scenario = load_scenario('robots/panda_table_circle').with_duration(3.0)
    fast = HeadlessSimulation(scenario).run()
    readable = HeadlessSimulation(scenario)
    readable.controller = ThesisLaw(readable.model, scenario.follower.control)
    reference = readable.run()
    np.testing.assert_allclose(fast, reference, rtol=1e-7, atol=1e-8)


def test_panda_nullspace_posture_converges_without_disturbing_the_task(panda: ArmModel) -> None:
    """Panda holding a pose in contact, started away from its rest posture along the self-motion:
    the posture converges to the rest posture's null-space component, and the task error stays that of
    the run without the posture term."""
    base = load_scenario('robots/panda_table_circle')
    centre = np.array([0.5, 0.0, 0.2, 0.0, 0.0, np.pi])
    rest = solve_ik(panda, centre, np.array([0.3, 0.1, -0.3, -2.3, 0.05, 2.4, 0.7]))
    start_guess = np.array(base.initial_guess)
    assert np.abs(rest - solve_ik(panda, centre, start_guess)).max() > 0.2  # a different self-motion posture

    def run(gains: NullspaceGains) -> tuple[np.ndarray, dict, ArmModel]:
        from arm_sim.trajectory import ConstantPose

        leader = dataclasses.replace(base.leader, trajectory=ConstantPose(centre))
        control = dataclasses.replace(base.follower.control, nullspace=gains)
        sc = dataclasses.replace(
            base,
            initial_pose=centre + np.array([0, 0, 0.02, 0, 0, 0]),
            leader=leader,
            follower=dataclasses.replace(base.follower, control=control),
        ).with_duration(6.0)
        sim = HeadlessSimulation(sc)
        ts = sim.run()
        return ts, compute_metrics(ts, sc, mode='headless', wall_time_s=1.0), sc

    ts_on, m_on, sc = run(NullspaceGains(25.0, 10.0, rest))
    _, m_off, _ = run(NullspaceGains(0.0, 0.0))
    cols = column_index(sc)
    q_end = ts_on[-1, cols['q1'] : cols['q1'] + 7]
    q_start = ts_on[0, cols['q1'] : cols['q1'] + 7]
    # The posture error in the null space of J shrinks (the task pins the rest).
    data = panda.new_data()
    j = panda.terms(data, q_end, np.zeros(7)).jacobian
    null = np.eye(7) - np.linalg.pinv(j) @ j
    assert np.linalg.norm(null @ (rest - q_end)) < 0.05 * np.linalg.norm(null @ (rest - q_start))
    assert m_on['final_force_N'] == pytest.approx(15.0, abs=0.1)
    assert m_on['rms_position_error_m'] < 2 * m_off['rms_position_error_m'] + 1e-5


# --- limits, frames, gains ----------------------------------------------------------------------


def test_builtin_plant_enforces_and_counts_joint_limits(ur5: ArmModel) -> None:
    limits = JointLimits(np.full(6, -0.5), np.full(6, 0.5), np.full(6, 1.0), np.full(6, 10.0))
    q, qd, hit_p, hit_v = enforce_state_limits(
        limits, np.array([0.6, 0, 0, 0, 0, -0.7]), np.array([2.0, 0, 0, 0, 0, -0.2])
    )
    np.testing.assert_array_equal(q, [0.5, 0, 0, 0, 0, -0.5])
    np.testing.assert_array_equal(qd, [0.0, 0, 0, 0, 0, 0.0])  # clipped to 1, then stopped at the bound
    assert hit_p and hit_v
    plant = ArmPlant(ur5, np.zeros(6))
    plant.limits = limits  # tighter than the UR5's, to hit them
    plant._state_limits, plant._torque_limits = True, limits.effort
    plant.step(np.full(6, 200.0), 0.5)
    assert np.all(plant.q <= 0.5) and np.all(np.abs(plant.qd) <= 1.0)
    assert plant.limit_counts.as_dict() == {'position': 1, 'velocity': 1, 'torque': 1}
    np.testing.assert_array_equal(plant.tau, np.full(6, 10.0))


class _TurningCircle:
    """A circle whose orientation turns too (Θ = Θ0 + Ω t): exercises the Euler-rate mapping."""

    def __init__(self) -> None:
        self.circle = Circle(np.array([0.5, 0.0, 0.2]), 0.1, 0.9, np.zeros(3), (0, 1))
        self.theta0, self.rate = np.array([0.3, 0.2, 2.5]), np.array([0.4, -0.3, 0.2])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pose, vel, acc = self.circle.sample(t)
        pose[3:], vel[3:] = self.theta0 + self.rate * t, self.rate
        return pose, vel, acc


def test_leader_base_frame_reference_matches_finite_differences() -> None:
    """BaseFrameTrajectory: pose mapped by the transform; rates and accelerations = finite differences."""
    reference = _TurningCircle()
    transform = RigidTransform(rotation_zyx(np.array([-np.pi / 2, 0.1, 0.0])), np.array([0.05, 0.5, 0.1]))
    t, h = 1.3, 1e-5
    pose, vel, acc = BaseFrameTrajectory(reference, transform).sample(t)
    world = reference.sample(t)[0]
    np.testing.assert_allclose(transform.rotation @ pose[:3] + transform.translation, world[:3], atol=1e-12)
    np.testing.assert_allclose(transform.rotation @ rotation_zyx(pose[3:]), rotation_zyx(world[3:]), atol=1e-12)
    before = BaseFrameTrajectory(reference, transform).sample(t - h)
    after = BaseFrameTrajectory(reference, transform).sample(t + h)
    np.testing.assert_allclose(vel, (after[0] - before[0]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(acc, (after[1] - before[1]) / (2 * h), atol=1e-5)
    identity = BaseFrameTrajectory(reference, RigidTransform.identity()).sample(t)
    for mapped, original in zip(identity, reference.sample(t), strict=True):
        np.testing.assert_array_equal(mapped, original)  # identity: the reference itself (thesis runs)


@pytest.mark.parametrize('name', ROBOT_SCENARIOS)
def test_scenario_force_gains_follow_the_gain_rule(name: str) -> None:
    scenario = load_scenario(name)
    derived = derive_force_gain(scenario, thesis_force_bandwidth())
    k_fp = scenario.follower.control.gains.K_fp[derived['axis']]
    assert k_fp == rounded(derived['K_fp']), f'{name}: K_fp {k_fp} != rule {rounded(derived["K_fp"])}'


def test_timeseries_columns_follow_the_joint_counts() -> None:
    columns = timeseries_columns(7, 6)
    assert columns[1:8] == tuple(f'q{i}' for i in range(1, 8)) and 'q8' not in columns
    assert columns.index('ql1') == 1 + 3 * 7 + 6 and 'qddl6' in columns and 'qddl7' not in columns


# --- closed loop ----------------------------------------------------------------------------------


@pytest.mark.parametrize('name', ROBOT_SCENARIOS)
def test_robot_scenarios_converge_on_the_builtin_plant(name: str) -> None:
    """Position errors on the S_p axes settle to a fraction of a millimetre; the normal force to F_d."""
    scenario = load_scenario(name).with_duration(8.0)
    sim = HeadlessSimulation(scenario)
    ts = sim.run()
    m = compute_metrics(ts, scenario, mode='headless', wall_time_s=1.0)
    assert m['finite'] and m['saturated_steps'] == 0
    assert m['max_position_error_after_5s_m'] < 5e-4, m
    assert m['rms_orientation_error_rad'] < 5e-3, m
    assert m['final_force_N'] == pytest.approx(15.0, abs=0.15), m
    assert m['force_error_rms_N'] < 0.2, m
    assert sim.follower_plant.limit_counts.as_dict() == {'position': 0, 'velocity': 0, 'torque': 0}
    assert ts.shape[1] == len(timeseries_columns(scenario.robot.n_joints, scenario.leader_robot.n_joints))


def test_hybrid_controller_refuses_a_rest_posture_of_the_wrong_length(panda: ArmModel) -> None:
    control = load_scenario('robots/panda_table_circle').follower.control
    bad = dataclasses.replace(control, nullspace=NullspaceGains(25.0, 10.0, np.zeros(6)))
    with pytest.raises(ConfigError, match=r'^follower\.nullspace\.rest_posture: expected 7'):
        HybridController(panda, bad)


@pytest.mark.parametrize('name', ['robots/ur5_table_circle', 'robots/panda_table_circle'])
def test_robot_scenarios_converge_on_the_mujoco_plant(name: str) -> None:
    """The same targets on MuJoCo's own dynamics and contact (default solref/solimp, K_eq ~1e5 N/m)."""
    from arm_sim.plant import PlantConfig

    scenario = dataclasses.replace(load_scenario(name), plant=PlantConfig(engine='mujoco', mujoco={})).with_duration(
        8.0
    )
    sim = HeadlessSimulation(scenario)
    m = compute_metrics(sim.run(), scenario, mode='headless', wall_time_s=1.0)
    assert m['finite'] and m['saturated_steps'] == 0
    assert m['max_position_error_after_5s_m'] < 5e-4, m
    assert m['final_force_N'] == pytest.approx(15.0, abs=0.15), m
    assert m['force_error_rms_N'] < 0.2, m
    equivalent = sim.follower_plant.contact_equivalent()
    assert equivalent is not None and equivalent.stiffness > 0  # in contact at the end, K_eq reported
