"""The pinocchio arm model against independent computations (finite differences, plain DH, URDF)."""

import numpy as np
import pinocchio as pin
import pytest
from arm_sim.euler import b_matrix, b_matrix_inverse, euler_zyx, rotation_zyx, wrap_angle
from arm_sim.robot_config import dh_forward_kinematics
from arm_sim.task_space import mobility_tensor, task_state
from arm_sim.urdf import to_urdf

H = 1e-6


def pose_vector(arm, data, q, previous=None):
    rot, pos = arm.flange_pose(data, q)
    return np.concatenate([pos, euler_zyx(rot, previous)])


def random_states(rng, n=8):
    return [(rng.uniform(-2.5, 2.5, 6), rng.uniform(-1.5, 1.5, 6)) for _ in range(n)]


def test_fk_equals_plain_numpy_dh_product(arm, robot_config, rng):
    data = arm.new_data()
    for q, _ in random_states(rng):
        frames = dh_forward_kinematics(robot_config, q)
        rot, pos = arm.flange_pose(data, q)
        np.testing.assert_allclose(pos, frames[-1][:3, 3], atol=1e-12)
        np.testing.assert_allclose(rot, frames[-1][:3, :3], atol=1e-12)


def test_geometric_jacobian_matches_finite_differences(arm, rng):
    data = arm.new_data()
    for q, _ in random_states(rng):
        jac = arm.jacobian(data, q)
        for i in range(6):
            e = np.zeros(6)
            e[i] = H
            rp, pp = arm.flange_pose(data, q + e)
            rm, pm = arm.flange_pose(data, q - e)
            np.testing.assert_allclose(jac[:3, i], (pp - pm) / (2 * H), atol=1e-8)
            # angular column: ω from the rotation increment, world frame
            omega = pin.log3(rp @ rm.T) / (2 * H)
            np.testing.assert_allclose(jac[3:, i], omega, atol=1e-8)


def test_jdot_qdot_is_the_classical_acceleration(arm, rng):
    """d²/dt² of the flange position and d/dt of ω along q(t) = q + t q̇ (q̈ = 0)."""
    data = arm.new_data()
    h = 1e-4
    for q, qd in random_states(rng):
        terms = arm.terms(data, q, qd)
        _, p0 = arm.flange_pose(data, q)
        _, pp = arm.flange_pose(data, q + h * qd)
        _, pm = arm.flange_pose(data, q - h * qd)
        np.testing.assert_allclose(terms.jdot_qdot[:3], (pp - 2 * p0 + pm) / h**2, atol=2e-6)
        wp = arm.jacobian(data, q + h * qd) @ qd
        wm = arm.jacobian(data, q - h * qd) @ qd
        np.testing.assert_allclose(terms.jdot_qdot[3:], (wp[3:] - wm[3:]) / (2 * h), atol=2e-6)


def test_analytical_jacobian_and_its_derivative_match_finite_differences(arm, rng):
    data = arm.new_data()
    h = 1e-4
    for q, qd in random_states(rng):
        state = task_state(arm.terms(data, q, qd), qd)
        x0 = pose_vector(arm, data, q)
        ja_fd = np.column_stack(
            [
                (pose_vector(arm, data, q + h * e, x0[3:]) - pose_vector(arm, data, q - h * e, x0[3:])) / (2 * h)
                for e in np.eye(6)
            ]
        )
        np.testing.assert_allclose(state.analytical_jacobian, ja_fd, atol=1e-6)
        xp = pose_vector(arm, data, q + h * qd, x0[3:])
        xm = pose_vector(arm, data, q - h * qd, x0[3:])
        np.testing.assert_allclose(state.ja_dot_qdot, (xp - 2 * x0 + xm) / h**2, atol=5e-5)
        np.testing.assert_allclose(state.velocity, state.analytical_jacobian @ qd, atol=1e-12)


def test_mass_matrix_symmetric_positive_definite_and_dynamics_equal_rnea(arm, rng):
    data = arm.new_data()
    for q, qd in random_states(rng):
        terms = arm.terms(data, q, qd)
        m = terms.mass_matrix
        np.testing.assert_allclose(m, m.T, atol=1e-14)
        assert np.linalg.eigvalsh(m).min() > 0
        qdd = rng.uniform(-3, 3, 6)
        tau = m @ qdd + terms.coriolis + terms.gravity
        np.testing.assert_allclose(tau, pin.rnea(arm.model, arm.new_data(), q, qd, qdd), atol=1e-10)
        np.testing.assert_allclose(terms.gravity, pin.rnea(arm.model, arm.new_data(), q, 0 * qd, 0 * qd), atol=1e-10)
        np.testing.assert_allclose(arm.forward_dynamics(data, q, qd, tau), qdd, atol=1e-9)


def test_mobility_tensor_maps_flange_force_to_task_acceleration(arm, rng):
    """W F must equal the Ẍ change a flange wrench F causes through J^T F (4.16)."""
    data = arm.new_data()
    q, qd = random_states(rng, 1)[0]
    terms = arm.terms(data, q, qd)
    state = task_state(terms, qd)
    w = mobility_tensor(state.analytical_jacobian, terms.mass_matrix, terms.jacobian)
    force = rng.normal(size=6)
    dqdd = arm.forward_dynamics(data, q, qd, terms.nonlinear + terms.jacobian.T @ force) - arm.forward_dynamics(
        data, q, qd, terms.nonlinear
    )
    np.testing.assert_allclose(state.analytical_jacobian @ dqdd, w @ force, atol=1e-9)


def test_urdf_export_loads_in_pinocchio_with_same_kinematics_and_inertia(arm, robot_config, rng):
    urdf_model = pin.buildModelFromXML(to_urdf(robot_config))
    urdf_data = urdf_model.createData()
    flange = urdf_model.getFrameId('flange')
    data = arm.new_data()
    for q, _ in random_states(rng, 4):
        pin.framesForwardKinematics(urdf_model, urdf_data, q)
        rot, pos = arm.flange_pose(data, q)
        np.testing.assert_allclose(urdf_data.oMf[flange].translation, pos, atol=1e-9)
        np.testing.assert_allclose(urdf_data.oMf[flange].rotation, rot, atol=1e-9)
        m_urdf = pin.crba(urdf_model, urdf_data, q)
        m_urdf = np.triu(m_urdf) + np.triu(m_urdf, 1).T
        np.testing.assert_allclose(m_urdf, arm.terms(data, q, 0 * q).mass_matrix, atol=1e-9)


def test_com_convention_puts_link_com_on_joint_axis_segment(arm, robot_config):
    # link 2: a = 1 along x of its joint frame, lc = 0.5 -> COM at (0.5, 0, 0)
    np.testing.assert_allclose(arm.model.inertias[2].lever, [0.5, 0.0, 0.0], atol=1e-12)
    # link 5 has zero length: direction toward O_6 is used
    assert np.linalg.norm(arm.model.inertias[5].lever) == pytest.approx(0.025)


class TestEuler:
    def test_round_trip(self, rng):
        for _ in range(200):
            theta = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)])
            np.testing.assert_allclose(rotation_zyx(euler_zyx(rotation_zyx(theta))), rotation_zyx(theta), atol=1e-12)
            np.testing.assert_allclose(euler_zyx(rotation_zyx(theta), theta), theta, atol=1e-9)

    def test_no_two_pi_jumps_across_psi_equal_pi(self):
        psis = np.linspace(np.pi - 0.3, np.pi + 0.3, 301)  # crosses +pi (= -pi)
        prev = None
        out = []
        for psi in psis:
            prev = euler_zyx(rotation_zyx(np.array([0.1, 0.2, psi])), prev)
            out.append(prev[2])
        assert np.max(np.abs(np.diff(out))) < 0.01
        np.testing.assert_allclose(out, psis - (psis[0] - out[0]), atol=1e-9)

    def test_b_matrix_inverse_and_singularity_guard(self, rng):
        theta = np.array([0.3, 0.4, -0.2])
        np.testing.assert_allclose(b_matrix_inverse(theta) @ b_matrix(theta), np.eye(3), atol=1e-12)
        from arm_sim.euler import EulerSingularityError

        with pytest.raises(EulerSingularityError, match='cos'):
            b_matrix_inverse(np.array([0.0, np.pi / 2, 0.0]))

    def test_b_matrix_relates_euler_rates_and_angular_velocity(self):
        theta, rates = np.array([0.3, 0.4, -0.2]), np.array([0.5, -0.7, 0.9])
        h = 1e-6
        dr = (rotation_zyx(theta + h * rates) - rotation_zyx(theta - h * rates)) / (2 * h)
        skew = dr @ rotation_zyx(theta).T
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(b_matrix(theta) @ rates, omega, atol=1e-8)

    def test_scalar_core_equals_the_matrix_forms(self, rng):
        """The per-step floats (the fast kernel's) against B^-1, Ḃ and Θ̈ = B^-1 (ω̇ - Ḃ Θ̇) on arrays."""
        from arm_sim.euler import (
            b_dot_times,
            b_inverse_entries,
            b_inverse_times,
            b_matrix_dot,
            euler_acceleration_entries,
            euler_trig,
        )

        for _ in range(50):
            theta = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)])
            rates, omega_dot = rng.normal(size=3), rng.normal(size=3)
            trig = euler_trig(*theta[:2])
            cf, sf, ct, st, tt = trig
            b_inv = b_matrix_inverse(theta)
            np.testing.assert_allclose(
                b_inverse_entries(cf, sf, ct, tt), b_inv[[0, 0, 1, 1, 2, 2], [0, 1, 0, 1, 0, 1]], rtol=0, atol=1e-12
            )
            np.testing.assert_allclose(b_inverse_times(cf, sf, ct, tt, *omega_dot), b_inv @ omega_dot, atol=1e-12)
            b_dot_rates = b_matrix_dot(theta, rates) @ rates
            np.testing.assert_allclose(b_dot_times(cf, sf, ct, st, *rates), b_dot_rates, atol=1e-12)
            np.testing.assert_allclose(
                euler_acceleration_entries(*trig, *rates, *omega_dot),
                np.linalg.solve(b_matrix(theta), omega_dot - b_dot_rates),
                atol=1e-9,
            )

    def test_wrap_angle_range(self):
        a = wrap_angle(np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi + 1e-9, 0.0]))
        assert np.all(a > -np.pi) and np.all(a <= np.pi)
        np.testing.assert_allclose(a[:2], [np.pi, np.pi])
