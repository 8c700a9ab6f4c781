"""The MuJoCo plant (:mod:`arm_sim.mujoco_plant`) against algorithms it does not share.

* free space: MuJoCo's RK4 against the builtin RK4 plant (thesis arm) and an RK4 on pinocchio's ``aba`` written
  here (UR5, Panda) under the same open-loop torque sequence; MuJoCo's default integrator converges at first order.
* contact: the tool pressed on the wall by τ = b(q, q̇) + J^T [f n; 0] - damping; the contact wrench against the
  commanded one and against the dynamics identity J^T F = τ - M q̈ - b, the sensor against
  ``wall_sensor.sensor.world_to_sensor`` of the contact wrench, the equivalent stiffness against force/penetration.
* limits, config errors, divergence, query side effects.
"""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.contact import WallConfig
from arm_sim.model import ArmModel
from arm_sim.mujoco_config import MujocoConfig
from arm_sim.mujoco_plant import MujocoPlant, impedance, predict_contact_equivalent, solref_gains
from arm_sim.plant import ArmPlant, PlantConfig, PlantDivergedError
from arm_sim.robot_config import RobotConfig
from hybrid_common.config import ConfigError
from mujoco_robots import ROBOTS, robot
from wall_sensor.sensor import world_to_sensor

LWA = pin.LOCAL_WORLD_ALIGNED
PERIOD = 0.01  # control period [s], zero-order hold
STEP = 1e-3  # MuJoCo time step and RK4 step of the references [s]
POSES = {  # a non-singular pose of each arm, and the normal of a wall touching its tool point there
    'thesis': (np.array([3.0, -2.88, 1.43, -1.51, 0.99, -3.0]), np.array([0.0, 1.0, 0.0])),  # wall y = const
    'ur5': (np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0]), np.array([0.0, 0.0, -1.0])),  # a table under the tool
    'panda': (np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]), np.array([0.0, 0.0, -1.0])),
}
SOLVER_TOL = 1e-5
"""Relative agreement of force quantities that pass through MuJoCo's constraint solver: its Newton iterations
stop at a relative improvement of ``option.tolerance`` = 1e-8, so q̈ and the contact force are mutually consistent
to about that (measured 1e-8 of the force); 1e-5 keeps a margin and still catches a wrong lever arm or sign."""


def mass_matrix(model, data, q):
    m = pin.crba(model, data, q)
    return np.triu(m) + np.triu(m, 1).T


# --- free space ------------------------------------------------------------------------------
def open_loop_torques(r, q0, n):
    """τ_k = RNEA of q_d(t) = q0 + a (1 - cos ω t) at t_k: a gravity hold plus small sinusoids (open loop)."""
    data = r.model.createData()
    omega, a = 2 * np.pi * (0.5 + 0.2 * np.arange(r.n)), 0.1
    return np.array(
        [
            pin.rnea(
                r.model,
                data,
                q0 + a * (1 - np.cos(omega * t)),
                a * omega * np.sin(omega * t),
                a * omega**2 * np.cos(omega * t),
            )
            for t in np.arange(n) * PERIOD
        ]
    )


def rk4_on_aba(r, q0, torques, h):
    """Classic RK4 of q̈ = aba(q, q̇, τ) with τ held per control period: the reference integrator."""
    data = r.model.createData()

    def f(q, v, tau):
        return pin.aba(r.model, data, q, v, tau).copy()

    q, v, out = q0.copy(), np.zeros(r.n), []
    for tau in torques:
        for _ in range(round(PERIOD / h)):
            a1 = f(q, v, tau)
            q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
            a2 = f(q2, v2, tau)
            q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = f(q3, v3, tau)
            q4, v4 = q + h * v3, v + h * a3
            a4 = f(q4, v4, tau)
            q, v = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4), v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        out.append(np.r_[q, v])
    return np.array(out)


def run_plant(plant, torques):
    out = []
    for tau in torques:
        plant.step(tau, PERIOD)
        out.append(np.r_[plant.q, plant.qd])
    return np.array(out)


def test_rk4_mujoco_plant_reproduces_the_builtin_plant_on_the_thesis_arm():
    """Same ODE, same classic RK4, same step: the two plants are one discrete map. They differ only because the
    URDF export prints the model with 12 significant digits (parameters off by <= 5e-13 relative)."""
    r = robot('thesis')
    q0 = POSES['thesis'][0]
    torques = open_loop_torques(r, q0, 150)
    builtin = ArmPlant(ArmModel(RobotConfig.from_file('config/robot.yaml')), q0, None, None, PlantConfig(substeps=10))
    mj = MujocoPlant(r.arm, q0, config=MujocoConfig(timestep=STEP, integrator='RK4'))
    a, b = run_plant(builtin, torques), run_plant(mj, torques)
    assert np.abs(a[:, :6] - q0).max() > 0.1  # it moves
    assert np.abs(a - b).max() < 1e-8


@pytest.mark.parametrize('name', ['ur5', 'panda'])
def test_rk4_mujoco_plant_matches_rk4_on_pinocchio_aba(name):
    """Same discrete map on models that agree to round-off (test_mujoco_model): round-off, amplified by 1.5 s of
    unstable open-loop motion (measured <= 2e-12), against 1e-9."""
    r = robot(name)
    q0 = POSES[name][0]
    torques = open_loop_torques(r, q0, 150)
    reference = rk4_on_aba(r, q0, torques, STEP)
    mj = run_plant(MujocoPlant(r.arm, q0, config=MujocoConfig(timestep=STEP, integrator='RK4')), torques)
    assert np.abs(reference[:, : r.n] - q0).max() > 0.1
    assert np.abs(mj - reference).max() < 1e-9


@pytest.mark.parametrize('name', ['thesis', 'ur5'])
def test_integrator_orders(name):
    """Halving the step divides the error of the default (semi-implicit, first-order) integrator by 2 and that of
    RK4 by 16, against RK4 at a step 10x finer; [1.8, 2.2] and [12, 20] allow for the higher-order terms."""
    r = robot(name)
    q0 = POSES[name][0]
    torques = open_loop_torques(r, q0, 100)
    fine = rk4_on_aba(r, q0, torques, STEP / 10)

    def error(integrator, h):
        plant = MujocoPlant(r.arm, q0, config=MujocoConfig(timestep=h, integrator=integrator))
        return np.abs(run_plant(plant, torques)[:, : r.n] - fine[:, : r.n]).max()

    first = error('implicitfast', 2 * STEP) / error('implicitfast', STEP)
    assert 1.8 < first < 2.2, first
    if name == 'ur5':  # the thesis arm's RK4 error at 1 ms is already at round-off (1e-12)
        fourth = error('RK4', 2 * STEP) / error('RK4', STEP)
        assert 12 < fourth < 20, fourth


def test_initial_torque_is_the_gravity_hold():
    r = robot('ur5')
    q0, qd0 = POSES['ur5'][0], np.linspace(-0.5, 0.5, 6)
    plant = MujocoPlant(r.arm, q0, qd0)
    expected = pin.rnea(r.model, r.model.createData(), q0, qd0, np.zeros(6))
    assert np.allclose(plant.tau, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    assert np.abs(plant.measured_acceleration()).max() < 1e-9


def test_queries_do_not_change_the_trajectory_and_periods_split_evenly():
    r = robot('panda')
    q0, n = POSES['panda']
    p = MujocoPlant(r.arm, q0).tool_pose()[1]
    wall = WallConfig(n, float(n @ p) + 0.002, 'spring_damper')  # the tool falls onto it
    plain, queried = MujocoPlant(r.arm, q0, wall=wall), MujocoPlant(r.arm, q0, wall=wall)
    tau = plain.tau * 0.9
    for _ in range(50):
        queried.measured_acceleration(), queried.contact_wrench(), queried.sensor_wrench()
        queried.contact_equivalent()
        plain.step(tau, PERIOD)
        queried.step(tau, PERIOD)
    assert queried.contact_equivalent() is not None  # the contact was active
    assert np.array_equal(plain.q, queried.q) and np.array_equal(plain.qd, queried.qd)
    start = plain.data.time
    plain.step(tau, 0.0105)  # not a multiple of the 1 ms step: 10 equal steps of 1.05 ms
    assert math.isclose(plain.data.time - start, 0.0105, rel_tol=1e-12)
    assert plain.model.opt.timestep == plain.config.timestep


# --- contact ---------------------------------------------------------------------------------
def press(name, config=None, force=15.0, periods=200, tangential=None):
    """Press the tool on a wall through its starting point with ``force`` along n (plus a ``tangential`` force with
    its moment about the tool point from the sphere's contact point, if given); return the plant, the worst
    violation of J^T F = τ - M q̈ - b during the run (N), the wall normal and the commanded wrench."""
    r = robot(name)
    q0, n = POSES[name]
    model, data = r.model, r.model.createData()
    pin.framesForwardKinematics(model, data, q0)
    wall = WallConfig(n, float(n @ data.oMf[r.tool_frame].translation), 'spring_damper')
    plant = MujocoPlant(r.arm, q0, wall=wall, config=config or MujocoConfig())
    command = np.r_[force * n, np.zeros(3)]
    if tangential is not None:
        lever = plant.config.tool_radius * n  # the sphere touches the wall at p + r n
        command = np.r_[force * n + tangential, np.cross(lever, tangential)]
    worst = 0.0
    for _ in range(periods):
        q, qd = plant.q, plant.qd
        jac = pin.computeFrameJacobian(model, data, q, r.tool_frame, LWA)
        # damping with the mass matrix (time constant 0.1 s): a diagonal gain would be unstable on light wrists
        tau = pin.nonLinearEffects(model, data, q, qd) + jac.T @ command - 10.0 * mass_matrix(model, data, q) @ qd
        plant.step(tau, PERIOD)
        q, qd = plant.q, plant.qd
        jac = pin.computeFrameJacobian(model, data, q, r.tool_frame, LWA)
        residual = tau - pin.rnea(model, data, q, qd, plant.measured_acceleration())
        identity = np.linalg.solve(jac @ jac.T, jac @ residual)  # F with J^T F = τ - M q̈ - b (J^T has full rank)
        worst = max(worst, float(np.abs(identity - plant.contact_wrench()).max()))
    return plant, worst, n, command


@pytest.mark.parametrize('name', ROBOTS)
def test_pressing_on_the_wall(name):
    plant, identity_error, n, command = press(name)
    force = command[:3] @ n
    assert identity_error < SOLVER_TOL * force  # during the whole run, transient included
    assert np.abs(plant.qd).max() < 1e-6  # settled (20 time constants of the damping)
    wrench = plant.contact_wrench()
    assert np.abs(wrench - command).max() < SOLVER_TOL * force  # F on the wall = the commanded push, no moment
    # The sensor: the same wrench moved to the sensor origin, as the environment's wrench on the sensor.
    rot_s, p_s = plant.sensor_pose()
    _, p_t = plant.tool_pose()
    at_sensor = np.r_[wrench[:3], wrench[3:] + np.cross(p_t - p_s, wrench[:3])]
    reading = plant.sensor_wrench()
    assert np.abs(reading - world_to_sensor(at_sensor, rot_s)).max() < 1e-9 * force
    assert math.isclose((rot_s @ reading[:3]) @ n, -force, rel_tol=SOLVER_TOL)  # the wall pushes the sensor back
    # Equivalent stiffness: f_n = K_eq δ + B_eq δ̇ at this state (J q̈ = 0 at rest).
    eq = plant.contact_equivalent()
    assert eq.penetration > 0
    r = robot(name)
    jac = pin.computeFrameJacobian(r.model, r.model.createData(), plant.q, r.tool_frame, LWA)
    normal_speed = float(n @ jac[:3] @ plant.qd)  # δ̇
    predicted = eq.stiffness * eq.penetration + eq.damping * normal_speed
    assert math.isclose(wrench[:3] @ n, predicted, rel_tol=SOLVER_TOL)
    before = plant.predicted_contact_equivalent(eq.penetration)
    assert math.isclose(before.stiffness, eq.stiffness, rel_tol=1e-12)
    assert math.isclose(before.damping, eq.damping, rel_tol=1e-12)


@pytest.mark.parametrize('cone', ['pyramidal', 'elliptic'])
def test_equivalent_stiffness_with_friction(cone):
    """With friction the pyramid's rows are regularised by 2 μ² R (MuJoCo's mj_makeImpedance): the normal stiffness
    grows by 2/(μ² (1 + μ²)) over the frictionless one; the elliptic cone keeps the frictionless value."""
    mu = 0.5
    plant, _, n, _ = press('ur5', MujocoConfig(friction=mu, cone=cone), periods=150)
    eq = plant.contact_equivalent()
    assert math.isclose(plant.contact_wrench()[:3] @ n, eq.stiffness * eq.penetration, rel_tol=SOLVER_TOL)
    before = plant.predicted_contact_equivalent(eq.penetration)
    assert math.isclose(before.stiffness, eq.stiffness, rel_tol=1e-12)
    assert math.isclose(before.damping, eq.damping, rel_tol=1e-12)
    frictionless = predict_contact_equivalent(MujocoConfig(), plant.contact_mass, eq.penetration)
    factor = 2 / (mu**2 * (1 + mu**2)) if cone == 'pyramidal' else 1.0
    assert math.isclose(eq.stiffness, factor * frictionless.stiffness, rel_tol=1e-12)


def test_contact_wrench_with_friction_matches_the_dynamics():
    """A tangential push inside the friction cone: the contact's moment about the tool point (the friction force
    acts at the sphere's surface, r from the tool point) must appear in F for J^T F = τ - M q̈ - b to hold."""
    tangential = np.array([4.0, 0.0, 0.0])  # 4 N along x on the table, μ f_n = 7.5 N
    plant, identity_error, n, _ = press('ur5', MujocoConfig(friction=0.5), periods=100, tangential=tangential)
    wrench = plant.contact_wrench()
    assert np.linalg.norm(wrench[:3] - (wrench[:3] @ n) * n) > 0.5 * np.linalg.norm(tangential)  # friction acts
    assert identity_error < SOLVER_TOL * 15.0


def test_predicted_stiffness_follows_solref_and_solimp():
    """Frictionless contact of effective mass m: K_eq = K d² m/(1 - d), B_eq = B d m/(1 - d), with K, B of a
    standard solref (1/(d_w² τ² ζ²), 2/(d_w τ)) or a direct one (k/d_w², b/d_w); MuJoCo's refsafe; d(r) of solimp."""
    mass, d = 3.0, 0.9
    standard = predict_contact_equivalent(MujocoConfig(solref=(0.05, 0.8), solimp=(d, d, 0.001, 0.5, 2)), mass)
    k, b = 1 / (d**2 * 0.05**2 * 0.8**2), 2 / (d * 0.05)
    assert math.isclose(standard.stiffness, k * d * d * mass / (1 - d), rel_tol=1e-12)
    assert math.isclose(standard.damping, b * d * mass / (1 - d), rel_tol=1e-12)
    direct = predict_contact_equivalent(MujocoConfig(solref=(-2e4, -100.0), solimp=(d, d, 0.001, 0.5, 2)), mass)
    assert math.isclose(direct.stiffness, 2e4 / d**2 * d * d * mass / (1 - d), rel_tol=1e-12)
    # A time constant below 2 steps is raised to 2 steps, as MuJoCo's refsafe does.
    fast = MujocoConfig(solref=(1e-4, 1.0))
    assert solref_gains(fast.solref, fast.solimp, 1e-3) == solref_gains((2e-3, 1.0), fast.solimp, 1e-3)
    solimp = MujocoConfig().solimp  # d0 at r = 0, d_width beyond the width, the midpoint halfway
    assert impedance(solimp, 0.0) == solimp[0]
    assert impedance(solimp, -2 * solimp[2]) == solimp[1]
    assert math.isclose(impedance(solimp, -solimp[3] * solimp[2]), 0.5 * (solimp[0] + solimp[1]), rel_tol=1e-12)


def test_no_wall_no_contact():
    r = robot('ur5')
    plant = MujocoPlant(r.arm, POSES['ur5'][0])
    plant.step(plant.tau, PERIOD)
    assert not plant.contact_wrench().any() and not plant.sensor_wrench().any()
    assert plant.contact_equivalent() is None


# --- limits ----------------------------------------------------------------------------------
def test_position_limit_holds_a_joint_pushed_into_it():
    """The UR5 elbow (range ±π) pushed past its bound by a joint-space PD. MuJoCo's range is a soft constraint:
    a joint arriving at speed v passes the bound by about v τ_c d_w / e (critically damped reference, τ_c its
    solref time constant), plus the static yield f / K_eq at the softest impedance d0; the plant clips the speed to
    the velocity limit, which bounds v. At rest the yield is f / K_eq (the equivalent stiffness of the limit row)."""
    r = robot('ur5')
    arm = r.with_limits()
    model, data = r.model, r.model.createData()
    q0 = np.array([0.0, -1.2, 2.9, -1.9, -1.57, 0.0])
    target = q0.copy()
    target[2] = np.pi + 0.3
    plant = MujocoPlant(arm, q0)
    worst = -np.inf
    for _ in range(300):
        q, qd = plant.q, plant.qd
        mass = mass_matrix(model, data, q)
        plant.step(pin.nonLinearEffects(model, data, q, qd) + mass @ (50.0 * (target - q) - 10.0 * qd), PERIOD)
        worst = max(worst, plant.q[2] - np.pi)
    m, elbow = plant.model, plant.model.joint('elbow_joint').id
    solref, solimp = tuple(m.jnt_solref[elbow]), tuple(m.jnt_solimp[elbow])
    k, _ = solref_gains(solref, solimp, m.opt.timestep)
    inverse_inertia = m.dof_invweight0[m.jnt_dofadr[elbow]]

    def stiffness(d):
        return k * d * d / ((1 - d) * inverse_inertia)

    push = abs((mass_matrix(model, data, plant.q) @ (50.0 * (target - plant.q)))[2])  # held by the limit at rest
    tolerance = r.limits.velocity[2] * solref[0] * solimp[1] / math.e + push / stiffness(solimp[0])
    assert 0 < worst < tolerance
    penetration = plant.q[2] - np.pi
    assert math.isclose(penetration, push / stiffness(impedance(solimp, -penetration)), rel_tol=1e-3)
    counts = plant.limit_counts
    assert counts.position > 0 and counts.joints['position'][2] == counts.position
    assert not np.delete(counts.joints['position'], 2).any()  # the other joints never reached theirs


def test_velocity_and_torque_limits():
    r = robot('ur5')
    plant = MujocoPlant(r.with_limits(), POSES['ur5'][0])
    model, data = r.model, r.model.createData()
    for _ in range(50):
        tau = pin.nonLinearEffects(model, data, plant.q, plant.qd)
        tau[5] += 1000.0  # far beyond the wrist's 28 N m
        plant.step(tau, PERIOD)
        assert np.all(np.abs(plant.qd) <= r.limits.velocity)
        assert plant.tau[5] == r.limits.effort[5]
    counts = plant.limit_counts
    assert counts.torque == 50 and counts.joints['torque'].tolist() == [0, 0, 0, 0, 0, 50]
    assert counts.velocity > 0 and counts.joints['velocity'][5] > 0
    assert plant.qd[5] == r.limits.velocity[5]  # spinning at its speed limit


def test_divergence_raises_and_is_logged_not_written_to_the_working_directory(tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    r = robot('thesis')
    plant = MujocoPlant(r.arm, POSES['thesis'][0])
    with pytest.raises(PlantDivergedError, match='mjWARN_BADQACC'):
        plant.step(np.full(6, 1e14), PERIOD)
    assert any('MuJoCo: Nan, Inf or huge value in QACC' in m for m in caplog.messages)
    assert not list(tmp_path.iterdir())  # no MUJOCO_LOG.TXT


# --- configuration errors --------------------------------------------------------------------
@pytest.mark.parametrize(
    ('data', 'key'),
    [
        ({'integrator': 'rk45'}, 'plant.mujoco.integrator'),
        ({'timestep': 0}, 'plant.mujoco.timestep'),
        ({'timestep': -1e-3}, 'plant.mujoco.timestep'),
        ({'timestpe': 1e-3}, 'plant.mujoco.timestpe'),
        ({'solref': [0.02, -1.0]}, 'plant.mujoco.solref'),
        ({'solimp': [0.9, 0.95, 0.001, 0.5]}, 'plant.mujoco.solimp'),
        ({'solimp': [0.9, 1.5, 0.001, 0.5, 2]}, 'plant.mujoco.solimp'),
        ({'friction': -0.1}, 'plant.mujoco.friction'),
        ({'tool_radius': 0}, 'plant.mujoco.tool_radius'),
        ({'cone': 'round'}, 'plant.mujoco.cone'),
        ({'keep_joint_dynamics': 'yes'}, 'plant.mujoco.keep_joint_dynamics'),
    ],
)
def test_bad_mujoco_config_names_the_key(data, key):
    with pytest.raises(ConfigError, match=f'^{key}:'):
        MujocoConfig.from_dict(data)


def test_mujoco_config_defaults_and_round_trip():
    assert MujocoConfig.from_dict({}) == MujocoConfig()
    config = MujocoConfig.from_dict(
        {'timestep': 5e-4, 'integrator': 'RK4', 'solref': [-1e4, -50], 'friction': 0.3, 'cone': 'pyramidal'}, 'x'
    )
    assert config == MujocoConfig(5e-4, 'RK4', (-1e4, -50.0), friction=0.3, cone='pyramidal')
    with pytest.raises(ConfigError, match=r'^follower\.plant\.mujoco\.timestep:'):
        MujocoConfig.from_dict({'timestep': 'soon'}, 'follower.plant.mujoco')


def spec_with(base, **changes):
    return dataclasses.replace(base, **changes)


@pytest.mark.parametrize(
    ('changes', 'key'),
    [
        ({'tool_frame': 'nope'}, 'robot.tool_frame'),
        ({'sensor_frame': 'nope'}, 'robot.sensor_frame'),
        ({'sensor_frame': 'panda_link3'}, 'robot.tool_frame'),  # not rigidly attached to the tool
        ({'sensor_frame': 'panda_link0'}, 'robot.sensor_frame'),  # does not move
        ({'locked_joints': {'panda_finger_joint1': 0.0, 'panda_finger_joint3': 0.0}}, 'robot.locked_joints'),
        ({'locked_joints': {'panda_finger_joint1': 0.0}}, 'robot.locked_joints'),  # finger 2 neither locked nor driven
        ({'joint_names': ('panda_joint1', 'panda_joint2', 'panda_jointX')}, 'robot.joint_names'),
        ({'urdf_text': '<robot name="x"><link name="a"></robot>'}, 'robot.urdf'),
        ({'urdf_text': '<sdf/>'}, 'robot.urdf'),
        ({'base_frame': 'panda_link2'}, 'robot.base_frame'),
    ],
)
def test_bad_arm_names_the_key(changes, key):
    with pytest.raises(ConfigError, match=f'^{key}[.:]'):
        MujocoPlant(spec_with(robot('panda').arm, **changes), POSES['panda'][0])


def test_base_frame_re_roots_the_world():
    """With base_frame = a static link, poses are expressed in it: UR5's 'base' is 'base_link' turned by π."""
    r = robot('ur5')
    q0 = POSES['ur5'][0]
    _, p_root = MujocoPlant(r.arm, q0).tool_pose()
    _, p_base = MujocoPlant(spec_with(r.arm, base_frame='base'), q0).tool_pose()
    assert np.allclose(p_base, [-p_root[0], -p_root[1], p_root[2]], atol=1e-12)
