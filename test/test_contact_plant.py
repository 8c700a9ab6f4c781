"""Contact models and plant integration."""

import numpy as np
import pytest
from arm_sim.contact import (
    Wall,
    WallConfig,
    repulsive_distance_for_force,
    repulsive_force,
    repulsive_stiffness,
)
from arm_sim.plant import ArmPlant, PlantConfig

Y_WALL = 0.8


def wall(model='repulsive', **kw):
    return Wall(WallConfig(np.array([0.0, 1.0, 0.0]), Y_WALL, model, **kw))


def at(y):
    return np.array([0.0, y, 1.0])


def test_repulsive_matches_spong_formula_and_vanishes_beyond_rho0():
    w = wall(eta=1.3e-4, rho0=0.05)
    for rho in (0.002, 0.01, 0.02, 0.049):
        expected = 1.3e-4 * (1 / rho - 1 / 0.05) / rho**2
        assert w.normal_force(at(Y_WALL - rho), np.zeros(3)) == pytest.approx(expected)
    assert w.normal_force(at(Y_WALL - 0.06), np.zeros(3)) == 0.0


def test_repulsive_is_finite_and_monotone_through_the_wall():
    rhos = np.linspace(0.06, -0.05, 2001)  # ends 5 cm *inside* the wall
    forces = np.array([repulsive_force(r, 1.3e-4, 0.05, 1e-3) for r in rhos])
    assert np.all(np.isfinite(forces))
    assert np.all(np.diff(forces) >= 0)
    # value and slope continuous at rho_min
    lo, hi = repulsive_force(1e-3 - 1e-9, 1.3e-4, 0.05, 1e-3), repulsive_force(1e-3 + 1e-9, 1.3e-4, 0.05, 1e-3)
    assert lo == pytest.approx(hi, rel=1e-5)


def test_repulsive_stiffness_is_minus_the_derivative():
    eta, rho0 = 1.3e-4, 0.05
    for rho in (0.005, 0.01, 0.02):
        h = 1e-7
        fd = -(repulsive_force(rho + h, eta, rho0, 1e-3) - repulsive_force(rho - h, eta, rho0, 1e-3)) / (2 * h)
        assert repulsive_stiffness(rho, eta, rho0, 1e-3) == pytest.approx(fd, rel=1e-5)


def test_repulsive_distance_inverts_force():
    rho = repulsive_distance_for_force(10.0, 1.3e-4, 0.05)
    assert repulsive_force(rho, 1.3e-4, 0.05, 1e-3) == pytest.approx(10.0, rel=1e-9)
    assert 0.019 < rho < 0.021  # the documented choice: 10 N at ~20 mm


def test_spring_damper_is_unilateral():
    w = wall('spring_damper', stiffness=1e4, damping=50.0)
    assert w.normal_force(at(Y_WALL - 1e-3), np.array([0, 1.0, 0])) == 0.0
    assert w.normal_force(at(Y_WALL + 2e-3), np.zeros(3)) == pytest.approx(20.0)
    assert w.normal_force(at(Y_WALL + 2e-3), np.array([0, 0.1, 0])) == pytest.approx(25.0)
    # pulling out fast: the damper may not pull the robot into the wall
    assert w.normal_force(at(Y_WALL + 1e-3), np.array([0, -1.0, 0])) == 0.0
    assert np.isfinite(w.normal_force(at(Y_WALL + 10.0), np.zeros(3)))


def test_friction_opposes_sliding_on_the_robot():
    w = wall('spring_damper', stiffness=1e4, damping=0.0, friction=0.5)
    f = w.wrench(at(Y_WALL + 1e-3), np.array([0.2, 0.0, 0.0]))
    assert f[1] == pytest.approx(10.0)
    assert f[0] == pytest.approx(5.0, rel=1e-6)  # applied to the wall along the motion: on the robot it opposes it


def test_contact_enters_the_plant_as_jacobian_transpose(arm):
    """q̈ with the wall equals ABA with τ - J^T F computed independently."""
    from arm_sim.ik import solve_ik

    guess = np.array([3.14, -2.74, 0.91, 3.14, 2.89, -1.57])
    q = solve_ik(arm, np.array([0.0, Y_WALL - 0.01, 1.0, 0.0, 0.0, -np.pi]), guess)
    w = wall()
    plant = ArmPlant(arm, q, None, w)
    tau = np.zeros(6)
    data = arm.new_data()
    f = w.wrench(arm.flange_pose(data, q)[1], np.zeros(3))
    assert f[1] > 0
    expected = arm.forward_dynamics(data, q, np.zeros(6), tau - arm.jacobian(data, q).T @ f)
    np.testing.assert_allclose(plant.acceleration(q, np.zeros(6), tau), expected, atol=1e-12)


def test_rk4_converges_at_fourth_order_in_free_fall(arm):
    """Unactuated arm from rest: halving the sub-step shrinks the error ~16x (against a fine reference)."""
    q0 = np.array([0.3, -1.0, 0.8, 0.2, 0.5, -0.4])
    zero = np.zeros(6)

    def run(substeps):
        p = ArmPlant(arm, q0, None, None, PlantConfig(substeps=substeps))
        for _ in range(20):
            p.step(zero, 0.01)
        return p.q

    ref = run(64)
    e1, e2 = np.linalg.norm(run(2) - ref), np.linalg.norm(run(4) - ref)
    assert 10 < e1 / e2 < 24


def test_energy_is_conserved_without_torque_and_contact(arm):
    import pinocchio as pin

    q0 = np.array([0.3, -1.0, 0.8, 0.2, 0.5, -0.4])
    p = ArmPlant(arm, q0, None, None, PlantConfig(substeps=8))
    data = arm.new_data()

    def energy():
        return pin.computeKineticEnergy(arm.model, data, p.q, p.qd) + pin.computePotentialEnergy(arm.model, data, p.q)

    e0 = energy()
    for _ in range(100):
        p.step(np.zeros(6), 0.01)
    assert abs(energy() - e0) < 1e-3 * max(1.0, abs(e0))
