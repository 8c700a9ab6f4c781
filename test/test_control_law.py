"""The hybrid law against its own analysis: S_p errors follow 4.42; the force axis follows 4.45."""

import copy

import numpy as np
import pytest
from arm_sim.contact import repulsive_distance_for_force
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, scenario_from_dict

COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}


def variant(name, **changes):
    source = copy.deepcopy(load_scenario(name).source)
    for dotted, value in changes.items():
        node = source
        *path, last = dotted.split('.')
        for key in path:
            node = node[key]
        node[last] = value
    return scenario_from_dict(source, name)


def zoh_pd_response(e0, kp, kd, period, n):
    """Exact sampled response of ë = -kp e - kd ė with the input held over each period."""
    a = np.array([[1.0, period], [0.0, 1.0]])
    b = np.array([0.5 * period**2, period])
    x = np.array([e0, 0.0])
    out = []
    for _ in range(n):
        out.append(x[0])
        u = -kp * x[0] - kd * x[1]
        x = a @ x + b * u
    return np.array(out)


@pytest.mark.parametrize('period', [0.01, 0.002])
def test_position_axes_follow_linear_error_dynamics_in_contact(period):
    """With the exact model and the measured force fed forward, S_p errors obey ë + K_pd ė + K_pp e = 0 (4.42)
    even while the force axis is pressing on the wall."""
    e0_x, e0_z, e0_psi = 0.01, -0.005, 0.02
    wall = load_scenario('const_step').wall
    y0 = wall.offset - repulsive_distance_for_force(10.0, wall.eta, wall.rho0)  # at rest where F = F_d
    sc = variant(
        'const_step',
        initial_pose=[e0_x, y0, 1.0 + e0_z, 0.0, 0.0, f'-pi + {e0_psi}'],
        initial_guess=[3.14, -2.74, 0.91, 3.14, 2.89, -1.57],
        control_period_s=period,
        duration_s=1.0,
        **{'plant.substeps': 4},
    )
    ts = HeadlessSimulation(sc).run()
    t = ts[:, 0]
    assert ts[:, COL['fy']].min() > 1.0  # in contact throughout
    err_x = ts[:, COL['xl']] - ts[:, COL['x']]
    err_z = ts[:, COL['zl']] - ts[:, COL['z']]
    err_psi = np.angle(np.exp(1j * (ts[:, COL['psil']] - ts[:, COL['psi']])))
    n = len(t)
    for err, e0, kp, kd in ((err_x, -e0_x, 400, 40), (err_z, -e0_z, 400, 40), (err_psi, -e0_psi, 100, 20)):
        # continuous solution of 4.42 (critically damped) ...
        wn = np.sqrt(kp)
        continuous = e0 * (1 + wn * t) * np.exp(-wn * t)
        assert np.max(np.abs(err - continuous)) < 0.05 * abs(e0) * (period / 0.01)
        # ... and the exact sampled-data (zero-order-hold) solution, which the 100 Hz loop must match closely
        sampled = zoh_pd_response(e0, kp, kd, period, n)
        assert np.max(np.abs(err - sampled)) < 2e-3 * abs(e0)


def test_force_axis_free_space_approach_speed_matches_4_45():
    """No contact: ÿ + K_fd ẏ = w K_fp F_d, so ẏ -> w K_fp F_d / K_fd with w = e_y^T W e_y."""
    sc = variant(
        'const_step',
        initial_pose=[0.0, 0.3, 1.0, 0.0, 0.0, '-pi'],
        initial_guess=[3.14, -2.74, 0.91, 3.14, 2.89, -1.57],
        duration_s=0.3,
    )
    sim = HeadlessSimulation(sc)
    ts = sim.run()
    assert ts[:, COL['fy']].max() == 0.0
    from arm_sim.task_space import mobility_tensor, task_state

    data = sim.model.new_data()
    q = ts[-1, COL['q1'] : COL['q1'] + 6]
    qd = ts[-1, COL['qd1'] : COL['qd1'] + 6]
    terms = sim.model.terms(data, q, qd)
    st = task_state(terms, qd)
    w = mobility_tensor(st.analytical_jacobian, terms.mass_matrix, terms.jacobian)[1, 1]
    predicted = w * 10.0 * 10.0 / 40.0
    assert st.velocity[1] == pytest.approx(predicted, rel=0.03)


def test_pure_position_mode_ignores_the_force_measurement():
    """controller: position -> the torque does not depend on the measured wrench at all."""
    from arm_sim.model import ArmModel
    from hybrid_follower.hybrid import HybridController, LeaderMotion

    sc = load_scenario('position_exact')
    arm = ArmModel(sc.robot)
    ctrl = HybridController(arm, sc.follower.control)
    q = np.array([3.0, -2.88, 1.43, -1.51, 0.99, -3.0])
    leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), np.zeros(6), np.zeros(6))
    a = ctrl.compute(q, np.zeros(6), leader, np.zeros(6), np.zeros(6)).torque
    ctrl2 = HybridController(arm, sc.follower.control)
    b = ctrl2.compute(q, np.zeros(6), leader, np.array([0, 50.0, 0, 0, 0, 0]), np.array([0, 10.0, 0, 0, 0, 0])).torque
    np.testing.assert_array_equal(a, b)


def test_hybrid_feeds_measured_force_forward_through_jacobian_transpose():
    from arm_sim.model import ArmModel
    from hybrid_follower.hybrid import HybridController, LeaderMotion

    sc = load_scenario('const_step')
    arm = ArmModel(sc.robot)
    q = np.array([3.0, -2.88, 1.43, -1.51, 0.99, -3.0])
    leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), np.zeros(6), np.zeros(6))
    f = np.array([0, 7.0, 0, 0, 0, 0])
    out = HybridController(arm, sc.follower.control).compute(q, np.zeros(6), leader, f, f)  # F_e = 0
    out0 = HybridController(arm, sc.follower.control).compute(q, np.zeros(6), leader, 0 * f, 0 * f)
    jac = arm.jacobian(arm.new_data(), q)
    np.testing.assert_allclose(out.torque - out0.torque, jac.T @ f, atol=1e-9)


@pytest.mark.parametrize('name', ['circle_step', 'position_exact'])
def test_readable_law_closes_the_loop_to_task_acceleration_u(name):
    """With the thesis law's τ (4.29) in the arm dynamics M q̈ + C q̇ + g + J^T F = τ (4.12), the task
    acceleration is Ẍ = J_a q̈ + J̇_a q̇ = u (4.18) whatever F is (undamped J_a^-1: exact to round-off).
    In pure position mode F is not fed forward, so it reaches Ẍ through W (4.16): Ẍ = u - W F."""
    from dataclasses import replace

    from arm_sim.model import ArmModel
    from arm_sim.task_space import task_state
    from hybrid_follower.hybrid import LeaderMotion
    from hybrid_follower.thesis_law import hybrid_law

    sc = load_scenario(name)
    config = replace(sc.follower.control, jacobian_damping=0.0)
    arm = ArmModel(sc.robot)
    data = arm.new_data()
    rng = np.random.default_rng(8)
    q, qd = np.array([3.0, -2.88, 1.43, -1.51, 0.99, -3.0]), rng.normal(0, 0.5, 6)
    leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), rng.normal(0, 0.2, 6), rng.normal(0, 1.0, 6))
    force, f_d = rng.normal(0, 5.0, 6), np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0])
    terms = arm.terms(data, q, qd)
    out = hybrid_law(terms, qd, leader, force, f_d, config)
    qdd = arm.forward_dynamics(data, q, qd, out.torque - terms.jacobian.T @ force)
    state = task_state(terms, qd)
    xdd = state.analytical_jacobian @ qdd + state.ja_dot_qdot
    expected = out.u - (out.mobility @ force if config.controller == 'position' else 0.0)
    np.testing.assert_allclose(xdd, expected, atol=1e-8)
    # on the force axis, u is α_f = W K_fp F_e - K_fd Ẋ (4.32); elsewhere α_p (4.31)
    g, axis = config.gains, 1
    alpha_f = out.mobility[axis] @ (g.K_fp * out.force_error) - g.K_fd[axis] * out.velocity[axis]
    alpha_p = leader.acceleration + g.K_pd * out.velocity_error + g.K_pp * out.pose_error
    force_axis = config.effective_selection_force[axis] == 1
    assert out.u[axis] == pytest.approx(alpha_f if force_axis else alpha_p[axis], abs=1e-12)
    others = np.arange(6) != axis
    np.testing.assert_allclose(out.u[others], alpha_p[others], rtol=0, atol=1e-12)
