"""hybrid_robust (hybrid_follower.robust_law): off == hybrid_thesis bit for bit, each extension, the estimators."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from arm_sim.model import ArmModel
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, scenario_from_dict
from hybrid_follower.contact_estimation import ContactDetector, DelayEstimator, ForceRamp, SensorTare
from hybrid_follower.controllers import make_controller
from hybrid_follower.robust_law import SWITCHES, RobustHybridController

ALL_OFF = {s: False for s in SWITCHES}


def _scenario(name: str = 'circle_step', duration: float = 1.0, params: dict | None = None, edit=None):
    src = copy.deepcopy(load_scenario(name).source)
    src['follower']['controller'] = 'hybrid_robust'
    src['follower']['controller_params'] = dict(params or {})
    src['duration_s'] = duration
    if edit is not None:
        edit(src)
    return scenario_from_dict(src, name)


def _torques(scenario, controller: str | None = None) -> np.ndarray:
    if controller is not None:
        src = copy.deepcopy(scenario.source)
        src['follower']['controller'] = controller
        src['follower'].pop('controller_params', None)
        scenario = scenario_from_dict(src, scenario.name)
    sim = HeadlessSimulation(scenario)
    out = sim.run()
    return out[:, [sim.columns.index(f'tau{i}') for i in range(1, 7)]]


def test_all_switches_off_is_hybrid_thesis_bit_for_bit():
    sc = _scenario('circle_step', 1.0, ALL_OFF)
    assert isinstance(make_controller(ArmModel(sc.robot), sc), RobustHybridController)
    robust, thesis = _torques(sc), _torques(sc, 'hybrid_thesis')
    assert np.array_equal(robust, thesis)  # every step, every joint, every bit


@pytest.mark.parametrize('switch', SWITCHES)
def test_each_switch_alone_changes_the_law_and_off_gives_it_back(switch):
    """With only ``switch`` on the torque differs from hybrid_thesis (the switch is wired); with it off the
    law is hybrid_thesis again (the test above); tool compensation acts only with a tool or a bias."""

    def edit(src):
        src['sensor']['bias'] = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
        src['follower']['controller_params']['tool'] = {'mass': 0.5, 'center_of_mass': [0.0, 0.0, 0.05]}

    sc = _scenario('circle_step', 0.6, {**ALL_OFF, switch: True}, edit)
    robust, thesis = _torques(sc), _torques(sc, 'hybrid_thesis')
    assert np.isfinite(robust).all()
    assert not np.array_equal(robust, thesis)


def test_first_contact_and_step_peaks_bounded():
    sc = _scenario('circle_step', 6.5)
    sim = HeadlessSimulation(sc)
    out = sim.run()
    t, fy = out[:, 0], out[:, sim.columns.index('fy')]
    first = np.flatnonzero(fy > 0.5)[0]
    assert fy[first : first + 150].max() <= 1.25 * 10.0
    assert fy[t >= 5.0].max() <= 1.25 * 20.0
    assert abs(fy[-1] - 20.0) < 0.05


def test_contact_detector_hysteresis_and_debounce():
    d = ContactDetector(1.0, 0.3, 0.03, 0.01)
    assert [d.update(f) for f in (0.5, 1.5, 0.5, 0.2, 0.2, 0.2, 0.2)] == [False, True, True, True, True, False, False]
    assert d.ever


def test_force_ramp_is_rate_limited():
    r = ForceRamp(40.0, 0.01)
    r.start(1.0)
    values = [r.update(10.0) for _ in range(30)]
    assert np.allclose(np.diff(values[:20]), 0.4)
    assert values[-1] == 10.0


def test_delay_estimate_from_ages():
    d = DelayEstimator(0.01, 5)
    assert d.steps == 0
    for age in (0.02, 0.0201, 0.0199, 0.02):
        d.observe(age)
    assert d.steps == 2
    with pytest.raises(ValueError):
        d.observe(-1.0)


def test_stiffness_estimate_converges_in_contact():
    """RLS: k̂ within 10 % of the wall's after 0.5 s in contact (spring walls 1e3 and 1e5 N/m)."""
    for k in (1e3, 1e5):

        def edit(src, k=k):
            src['wall']['model'] = 'spring_damper'
            src['wall']['spring_damper'] = {'stiffness': k, 'damping': 50.0}

        sc = _scenario('const_step', 6.0, {}, edit)
        sim = HeadlessSimulation(sc)
        out = sim.run()
        fy = out[:, sim.columns.index('fy')]
        first = int(np.flatnonzero(fy > 1.0)[0])
        assert first + 50 < len(fy)
        assert abs(sim.controller.stiffness_estimate / k - 1.0) < 0.1, (k, sim.controller.stiffness_estimate)


def test_tool_compensation_static_reading_is_zero_in_free_space():
    """The tool's weight, 1 kg 0.1 m off the sensor, plus a 2 N / 0.2 N m bias: compensated reading ≈ 0."""
    model = ArmModel(load_scenario('circle_step').robot)
    tare = SensorTare(1.0, np.array([0.0, 0.0, 0.1]), np.asarray(model.config.gravity), 10)
    rng = np.random.default_rng(1)
    bias = np.array([2.0, 2.0, 2.0, 0.2, 0.2, 0.2])
    for _ in range(12):
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        rot *= np.sign(np.linalg.det(rot))
        reading = tare.tool_wrench(rot) + bias
        out = tare.compensate(reading, rot, free_space=True)
    assert tare.tared
    assert np.abs(out).max() < 1e-12
    assert np.allclose(tare.bias, bias)


def test_tool_and_bias_headless_force_error():
    """Scenario sensor.tool + bias with the law told the same tool: normal force within 0.05 N of F_d."""

    def edit(src):
        src['sensor']['tool'] = {'mass': 1.0, 'center_of_mass': [0.0, 0.0, 0.1]}
        src['sensor']['bias'] = [2.0, 2.0, 2.0, 0.2, 0.2, 0.2]
        src['follower']['controller_params']['tool'] = {'mass': 1.0, 'center_of_mass': [0.0, 0.0, 0.1]}

    sc = _scenario('const_step', 5.0, {}, edit)
    sim = HeadlessSimulation(sc)
    out = sim.run()
    t = out[:, 0]
    fy, fd = out[:, sim.columns.index('fy')], out[:, sim.columns.index('fdy')]
    late = (t > 3.5) & (t < 5.0)
    assert np.sqrt(np.mean((fy[late] - fd[late]) ** 2)) < 0.05


def test_rotation_error_is_the_log_map_and_continuous():
    sc = _scenario('circle_step', 0.1, {**ALL_OFF, 'rotation_error': True})
    law = make_controller(ArmModel(sc.robot), sc)
    angle = 0.7
    axis = np.array([0.0, 0.6, 0.8])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    assert np.allclose(law._log_error(r), angle * axis)
    law._quat = None
    near_pi = np.eye(3) + np.sin(np.pi) * k + 2.0 * k @ k  # exactly π about axis
    e = law._log_error(near_pi)
    assert np.isclose(np.linalg.norm(e), np.pi) and np.allclose(np.abs(e), np.pi * axis)


def _pose_at_euler_singularity(model: ArmModel, q0: np.ndarray) -> np.ndarray:
    """q near ``q0`` whose flange orientation has θ = π/2 exactly (cos θ = 0): damped least squares on the
    orientation error log(R_des R^T), R_des = Rz(φ) Ry(π/2) Rx(ψ) with φ, ψ of the start pose."""
    import pinocchio as pin
    from arm_sim.euler import euler_zyx, rotation_zyx

    data = model.new_data()
    phi, _, psi = euler_zyx(model.flange_pose(data, q0)[0])
    target = rotation_zyx(np.array([phi, np.pi / 2, psi]))
    q = np.array(q0, dtype=float)
    for _ in range(200):
        rot = model.flange_pose(data, q)[0]
        err = pin.log3(target @ rot.T)
        if np.linalg.norm(err) < 1e-13:
            break
        pin.computeJointJacobians(model.model, data, q)
        pin.updateFramePlacements(model.model, data)
        jw = pin.getFrameJacobian(model.model, data, model.flange_frame_id, pin.LOCAL_WORLD_ALIGNED)[3:]
        q += jw.T @ np.linalg.solve(jw @ jw.T + 1e-9 * np.eye(3), err)
    return q


def test_rotation_error_passes_the_euler_singularity_and_the_thesis_law_still_raises():
    """R.6 on: at a follower pose with cos θ = 0 (and a leader at θ = π/2) compute() returns a finite torque and
    counts the clamped Euler report; R.6 off (every switch off, hybrid_thesis) raises as the thesis law does."""
    from arm_sim.euler import EulerSingularityError, euler_zyx
    from hybrid_follower.hybrid import LeaderMotion

    sc = _scenario('const_step', 0.1, {**ALL_OFF, 'rotation_error': True})
    model = ArmModel(sc.robot)
    q = _pose_at_euler_singularity(model, np.array([3.14159265, -2.7369, 0.8489, 3.14159265, 2.8244, -1.5708]))
    rot, pos = model.flange_pose(model.new_data(), q)
    assert abs(np.hypot(rot[0, 0], rot[1, 0])) < 1e-9  # |cos θ| = 0 to round-off
    euler = euler_zyx(rot)
    leader = LeaderMotion(np.array([*pos, euler[0], np.pi / 2, euler[2]]), np.zeros(6), np.zeros(6))
    qd = np.full(q.size, 0.05)
    robust = make_controller(model, sc)
    out = robust.compute(q, qd, leader, np.zeros(6), np.zeros(6))
    assert np.isfinite(out.torque).all() and robust.euler_clamped == 1
    thesis = make_controller(model, _scenario('const_step', 0.1, ALL_OFF))
    with pytest.raises(EulerSingularityError):
        thesis.compute(q, qd, leader, np.zeros(6), np.zeros(6))


def test_tare_refuses_a_reading_that_is_not_free_space():
    """R.5: a compensated reading above tare_max_force_N is never averaged into the bias; it closes the window
    (counted), so a run that starts in contact neither takes its contact force as bias nor waits forever."""
    tare = SensorTare(0.0, np.zeros(3), np.array([0.0, 0.0, -9.81]), 10, 5.0)
    small = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])
    tare.compensate(small, np.eye(3), free_space=True)
    contact = np.array([0.0, 8.0, 0.0, 0.0, 0.0, 0.0])
    out = tare.compensate(contact, np.eye(3), free_space=True)
    assert tare.refused == 1 and tare.tared
    assert np.allclose(tare.bias, small) and np.allclose(out, contact - small)
    fresh = SensorTare(0.0, np.zeros(3), np.array([0.0, 0.0, -9.81]), 10, 5.0)
    assert np.allclose(fresh.compensate(contact, np.eye(3), free_space=True), contact) and fresh.tared
    with pytest.raises(ValueError, match='tare_max_force_N'):
        SensorTare(0.0, np.zeros(3), np.zeros(3), 10, 0.0)
