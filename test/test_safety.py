"""The follower's safety layer (hybrid_follower.safety) without ROS: nominal = headless, every guard bounded."""

from dataclasses import replace

import numpy as np
import pytest
from arm_sim.hold import joint_hold_torque
from arm_sim.ik import solve_ik
from arm_sim.model import ArmModel
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario
from hybrid_follower.hybrid import HybridController, LeaderObserver
from hybrid_follower.safety import (
    FLAG,
    MODE_FAULT,
    MODE_HYBRID,
    MODE_POSITION,
    MODE_SAFE,
    SafeController,
    SafetyParams,
    check_safety_parameter,
    flag_names,
    safety_params_from,
)
from wall_sensor.sensor import ForceTorqueSensor, world_to_sensor

COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}
STEPS = 120


def cols(ts, first, n=6):
    return ts[:, COL[first] : COL[first] + n]


@pytest.fixture(scope='module')
def reference():
    """Headless inputs and torques of circle_step (in contact after ~0.4 s)."""
    scenario = load_scenario('circle_step')
    ts = HeadlessSimulation(scenario).run(STEPS)
    model = ArmModel(scenario.robot)
    from arm_sim.contact import Wall

    sensor = ForceTorqueSensor(model, Wall(scenario.wall), scenario.sensor, scenario.control_period)
    wrenches = np.array([sensor.measure(q, qd) for q, qd in zip(cols(ts, 'q1'), cols(ts, 'qd1'), strict=True)])
    return scenario, model, ts, wrenches


def make(scenario, model, params=None, config=None):
    params = params or SafetyParams()
    config = config or scenario.follower.control
    observer = LeaderObserver(model, scenario.leader.transform, config.min_cos_theta)
    return SafeController(model, config, observer, scenario.robot.torque_limits, params)


def run_steps(safe, scenario, ts, wrenches, steps, leader=True, wrench=True):
    outs = []
    for k in range(steps):
        lead = (
            (
                ts[k, COL['ql1'] : COL['ql1'] + 6],
                ts[k, COL['qdl1'] : COL['qdl1'] + 6],
                ts[k, COL['qddl1'] : COL['qddl1'] + 6],
            )
            if (leader is True or k < leader)
            else None
        )
        w = wrenches[k] if (wrench is True or k < wrench) else None
        outs.append(
            safe.step(
                ts[k, COL['q1'] : COL['q1'] + 6],
                ts[k, COL['qd1'] : COL['qd1'] + 6],
                lead,
                w,
                scenario.follower.force_reference.wrench(k * scenario.control_period),
            )
        )
    return outs


def test_nominal_steps_are_bit_identical_to_headless(reference):
    scenario, model, ts, wrenches = reference
    outs = run_steps(make(scenario, model), scenario, ts, wrenches, STEPS)
    torques = np.array([o.torque for o in outs])
    assert np.array_equal(torques, cols(ts, 'tau1'))
    assert all(o.nominal and o.mode == MODE_HYBRID and o.flags == 0 for o in outs)


def test_status_report_keeps_every_value_the_analysis_reads_by_name():
    from hybrid_common.validation import DROP_REASONS
    from hybrid_follower.safety import FLAGS
    from hybrid_follower.status import DIAGNOSTIC_KEYS, LEVEL_ERROR, LEVEL_OK, LEVEL_WARN, StatusReport

    keys = set(DIAGNOSTIC_KEYS)
    assert {'step', 'mode', 'flags', 'dropped', 'saturated_steps', 'leader_age_s', 'wrench_age_s'} <= keys
    assert {f'dropped_{r}' for r in DROP_REASONS} | {f'{f}_steps' for f in FLAGS} <= keys
    report = StatusReport(
        42,
        MODE_SAFE,
        FLAG['leader_stale'] | FLAG['saturated'],
        dict(zip(DROP_REASONS, range(9), strict=True)),
        dict(zip(FLAGS, range(10, 10 + len(FLAGS)), strict=True)),
        0.04,
        float('nan'),
    )
    values = dict(report.values())
    assert list(values) == list(DIAGNOSTIC_KEYS)
    assert (values['step'], values['mode'], values['flags']) == ('42', 'safe', 'leader_stale, saturated')
    again = StatusReport.from_values(values)
    assert (again.step, again.mode, again.flags, again.dropped_by_reason, again.flag_steps, again.leader_age_s) == (
        42,
        MODE_SAFE,
        report.flags,
        report.dropped_by_reason,
        report.flag_steps,
        0.04,
    )
    assert again.wrench_age_s != again.wrench_age_s  # NaN: no wrench yet
    assert report.dropped == sum(range(9)) and report.saturated_steps == 17
    assert report.level == LEVEL_WARN and report.message == 'safe: leader_stale, saturated'
    assert replace(report, mode=MODE_FAULT).level == LEVEL_ERROR
    assert replace(report, mode=MODE_HYBRID, flags=0).level == LEVEL_OK


def test_leader_stale_holds_last_synchronized_pose_and_force(reference):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    outs = run_steps(safe, scenario, ts, wrenches, 80, leader=60)
    held = outs[60:]
    assert all(o.mode == MODE_SAFE and o.flags & FLAG['leader_stale'] for o in held)
    assert all(np.all(np.isfinite(o.torque)) for o in held)
    np.testing.assert_array_equal(held[-1].force_desired, outs[59].force_desired)  # F_d frozen
    assert safe.flag_steps['leader_stale'] == 20
    # the held reference is the last synchronized leader pose (X_e = X_l,59 - X)
    assert np.all(np.isfinite(held[0].pose_error))


def test_leader_stale_before_any_leader_sample_is_joint_hold(reference):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    out = run_steps(safe, scenario, ts, wrenches, 1, leader=0)[0]
    q, qd = ts[0, COL['q1'] : COL['q1'] + 6], ts[0, COL['qd1'] : COL['qd1'] + 6]
    np.testing.assert_allclose(out.torque, joint_hold_torque(model, model.new_data(), q, qd, q))
    assert out.mode == MODE_SAFE and np.all(np.isnan(out.pose_error))


def test_wrench_stale_force_axes_fall_back_to_position_hold(reference):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    outs = run_steps(safe, scenario, ts, wrenches, 90, wrench=70)
    stale = outs[70:]
    assert all(o.mode == MODE_SAFE and o.flags == FLAG['wrench_stale'] for o in stale)
    assert all(np.all(np.isfinite(o.torque)) and np.all(np.isnan(o.force)) for o in stale)
    assert np.all(np.isfinite(stale[0].pose_error))
    # S_p axes still synchronized: same pose error on x, z as the nominal law would see
    assert abs(stale[0].pose_error[0]) < 0.05


def test_kinematic_guard_bounds_the_damped_inverse():
    scenario = load_scenario('circle_zero_force')
    model = ArmModel(scenario.robot)
    q_singular = np.array([2.825, -2.77, 1.2, -3.14, 3.14159, -1.886])  # wrist aligned (σ_min ≈ 1e-5)
    safe = make(scenario, model, config=replace(scenario.follower.control, jacobian_damping=0.0))
    assert safe.sigma_min(q_singular) < 1e-3
    leader = (q_singular + 0.01, np.full(6, 0.5), np.zeros(6))
    out = safe.step(q_singular, np.full(6, 0.3), leader, np.zeros(6), np.zeros(6))
    assert out.flags & FLAG['kinematic_singularity'] and out.mode == MODE_SAFE
    # without the guard, γ = 0 at σ_min ≈ 1e-5 gives a far larger torque
    bare = HybridController(model, replace(scenario.follower.control, jacobian_damping=0.0))
    observer = LeaderObserver(model)
    raw = bare.compute(
        q_singular, np.full(6, 0.3), observer.motion(*leader), np.zeros(6), np.zeros(6), wrench_frame='sensor'
    ).torque
    assert np.max(np.abs(out.torque)) < np.max(np.abs(raw))
    # default damping (1e-6 = σ_s²): flag only, command unchanged
    safe = make(scenario, model)
    out = safe.step(q_singular, np.full(6, 0.3), leader, np.zeros(6), np.zeros(6))
    assert out.flags == FLAG['kinematic_singularity'] and out.nominal and out.mode == MODE_HYBRID


@pytest.fixture(scope='module')
def euler_q(reference):
    _, model, ts, _ = reference
    pose = np.array([0.0, 0.7, 1.0, 0.0, np.pi / 2 - 0.005, 0.0])  # |cos θ| = 0.005 < 0.02
    return solve_ik(model, pose, ts[0, COL['q1'] : COL['q1'] + 6])


def test_euler_guard_leader_in_band_holds(reference, euler_q):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    run_steps(safe, scenario, ts, wrenches, 5)
    q, qd = ts[5, COL['q1'] : COL['q1'] + 6], ts[5, COL['qd1'] : COL['qd1'] + 6]
    out = safe.step(q, qd, (euler_q, np.zeros(6), np.zeros(6)), wrenches[5], np.zeros(6))
    assert out.flags & FLAG['euler_singularity'] and out.mode == MODE_SAFE
    assert np.all(np.isfinite(out.torque)) and np.all(np.isfinite(out.pose_error))  # task hold, not joint hold


def test_euler_guard_follower_in_band_joint_holds_back_to_safe_configuration(reference, euler_q):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    run_steps(safe, scenario, ts, wrenches, 5)
    q_safe = safe.q_safe.copy()
    lead = (ts[5, COL['ql1'] : COL['ql1'] + 6], ts[5, COL['qdl1'] : COL['qdl1'] + 6], np.zeros(6))
    out = safe.step(euler_q, np.zeros(6), lead, np.zeros(6), np.zeros(6))
    assert out.flags & FLAG['euler_singularity'] and out.mode == MODE_SAFE
    np.testing.assert_allclose(out.torque, joint_hold_torque(model, model.new_data(), euler_q, np.zeros(6), q_safe))
    assert np.all(np.isnan(out.pose_error)) and safe.faults == 1
    # exactly at the singularity the core raises EulerSingularityError: still a finite hold command
    q_sing = solve_ik(model, np.array([0.0, 0.7, 1.0, 0.0, np.pi / 2, 0.0]), euler_q)
    out = safe.step(q_sing, np.zeros(6), lead, np.zeros(6), np.zeros(6))
    assert out.torque is not None and np.all(np.isfinite(out.torque)) and out.flags & FLAG['euler_singularity']


def test_force_limit_backs_off_with_hysteresis(reference):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model, SafetyParams(max_contact_force=15.0))
    run_steps(safe, scenario, ts, wrenches, 5)
    q, qd = ts[5, COL['q1'] : COL['q1'] + 6], ts[5, COL['qd1'] : COL['qd1'] + 6]
    lead = tuple(ts[5, COL[c] : COL[c] + 6] for c in ('ql1', 'qdl1', 'qddl1'))
    rot = model.flange_pose(model.new_data(), q)[0]
    press = world_to_sensor(np.array([0.0, 20.0, 0, 0, 0, 0]), rot)  # 20 N > 15 N
    f_d = np.array([0.0, 10.0, 0, 0, 0, 0])
    out = safe.step(q, qd, lead, press, f_d)
    assert out.flags & FLAG['force_limit'] and out.force_desired[1] == 0.0 and out.mode == MODE_SAFE
    mid = world_to_sensor(np.array([0.0, 13.0, 0, 0, 0, 0]), rot)  # below the limit, above 0.8 x 15 = 12
    assert safe.step(q, qd, lead, mid, f_d).force_desired[1] == 0.0  # still backing off
    low = world_to_sensor(np.array([0.0, 11.0, 0, 0, 0, 0]), rot)
    out = safe.step(q, qd, lead, low, f_d)
    assert not out.flags & FLAG['force_limit'] and out.force_desired[1] == 10.0
    out = safe.step(q, qd, lead, low, np.array([0.0, 50.0, 0, 0, 0, 0]))  # F_d itself above the limit: clipped
    assert out.flags & FLAG['force_limit'] and out.force_desired[1] == pytest.approx(15.0)


def test_force_limit_in_position_mode_returns_to_safe_configuration():
    scenario = load_scenario('position_wall_farther')
    model = ArmModel(scenario.robot)
    ts = HeadlessSimulation(scenario).run(40)
    safe = make(scenario, model, SafetyParams(max_contact_force=5.0))
    q, qd = ts[10, COL['q1'] : COL['q1'] + 6], ts[10, COL['qd1'] : COL['qd1'] + 6]
    lead = tuple(ts[10, COL[c] : COL[c] + 6] for c in ('ql1', 'qdl1', 'qddl1'))
    assert safe.step(q, qd, lead, np.zeros(6), np.zeros(6)).mode == MODE_POSITION
    out = safe.step(q, qd, lead, np.array([0.0, -8.0, 0, 0, 0, 0]), np.zeros(6))
    assert out.flags & FLAG['force_limit'] and out.mode == MODE_SAFE
    np.testing.assert_allclose(out.torque, joint_hold_torque(model, model.new_data(), q, qd, safe.q_safe))


def test_non_finite_law_output_never_reaches_the_command(reference, monkeypatch):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    run_steps(safe, scenario, ts, wrenches, 3)
    original = safe.controller.compute

    def nan_law(*args, **kwargs):
        out = original(*args, **kwargs)
        out.torque = np.full(6, np.nan)
        return out

    monkeypatch.setattr(safe.controller, 'compute', nan_law)
    out = run_steps(safe, scenario, ts, wrenches, 4)[-1]
    assert out.flags & FLAG['non_finite'] and out.mode == MODE_SAFE and np.all(np.isfinite(out.torque))
    monkeypatch.setattr(safe, 'joint_hold', lambda q, qd: np.full(6, np.nan))
    out = run_steps(safe, scenario, ts, wrenches, 1)[-1]
    assert out.torque is None and out.mode == MODE_FAULT
    assert flag_names(out.flags) == ['non_finite']


def test_saturation_is_counted(reference):
    scenario, model, ts, wrenches = reference
    limits = np.full(6, 50.0)
    safe = SafeController(model, scenario.follower.control, LeaderObserver(model), limits)
    outs = run_steps(safe, scenario, ts, wrenches, 10)
    assert all(np.all(np.abs(o.torque) <= 50.0) for o in outs)
    assert safe.saturated == sum(bool(o.flags & FLAG['saturated']) for o in outs) > 0


@pytest.mark.parametrize(
    'name, value, ok',
    [
        ('leader_stale_periods', 3, True),
        ('leader_stale_periods', 0, False),
        ('leader_stale_periods', 2.5, False),
        ('max_contact_force', 50, True),
        ('max_contact_force', -1.0, False),
        ('max_contact_force', float('inf'), False),
        ('force_release_ratio', 1.0, False),
        ('euler_guard_cos', 0.0, True),
        ('hold_damping', 0.0, False),
        ('min_singular_value', 0.0, True),
        ('hold_stiffness', True, False),
        ('max_lead_periods', '10', False),
    ],
)
def test_safety_parameter_validation(name, value, ok):
    reason = check_safety_parameter(name, value)
    assert (reason is None) == ok
    if not ok:
        assert reason.startswith(f"parameter '{name}': expected")
        with pytest.raises(ValueError, match=name):
            safety_params_from({name: value})


def test_singular_linear_solve_in_the_law_is_a_joint_hold(reference, monkeypatch):
    scenario, model, ts, wrenches = reference
    safe = make(scenario, model)
    run_steps(safe, scenario, ts, wrenches, 2)

    def singular(*_args, **_kwargs):
        raise np.linalg.LinAlgError('Singular matrix')

    monkeypatch.setattr(safe.controller, 'compute', singular)
    out = run_steps(safe, scenario, ts, wrenches, 3)[-1]
    assert out.flags & FLAG['non_finite'] and out.mode == MODE_SAFE and np.all(np.isfinite(out.torque))


def test_cholesky_singularity_guard_agrees_with_the_svd():
    """near_singular(q) (a Cholesky of J J^T - σ_s² I) is σ_min(J) < σ_s computed by an SVD."""
    scenario = load_scenario('circle_zero_force')
    model = ArmModel(scenario.robot)
    safe = make(scenario, model)
    rng = np.random.default_rng(7)
    q_singular = np.array([2.825, -2.77, 1.2, -3.14, 3.14159, -1.886])
    configs = [rng.uniform(-np.pi, np.pi, 6) for _ in range(200)]
    configs += [q_singular + rng.normal(0, s, 6) for s in (1e-6, 1e-4, 1e-3, 1e-2) for _ in range(20)]
    sigma_s = safe.params.min_singular_value
    verdicts = [(safe.near_singular(q), safe.sigma_min(q) < sigma_s) for q in configs]
    assert all(a == b for a, b in verdicts)
    assert any(a for a, _ in verdicts) and not all(a for a, _ in verdicts)  # both outcomes exercised
