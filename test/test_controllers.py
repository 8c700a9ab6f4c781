"""The comparison laws (hybrid_follower.controllers): each does what its family promises, on the default
scenario, checked against a computed expectation; the factory, the gains' tuning rule and bounded
integrators (the comparison runner: test_comparison.py).

Expectations (a law at rest in contact, wall of stiffness k at y_w, leader at y_l):
* impedance / admittance: F = F_d + K (y_l - y) and F = wall(y)  ->  for a spring wall
  F = k / (k + K) · (F_d + K (y_l - y_w)) (the two springs in series); for the repulsive field the same
  balance solved numerically.
* parallel (integral force loop): F = F_d whatever the wall position.
* raibert_craig, yoshikawa (integral force loop): F = F_d, also with a wrong gravity model.
"""

import copy
import re

import numpy as np
import pytest
from arm_sim.contact import repulsive_force
from arm_sim.ik import solve_ik
from arm_sim.model import ArmModel
from hybrid_analysis.analysis import COL
from hybrid_analysis.stability import mobility_along_normal
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, scenario_from_dict
from hybrid_common.config import ConfigError
from hybrid_follower.controller_params import controller_parameters, controllers_file, tuning_inputs, tuning_rule
from hybrid_follower.controllers import LAWS, BoundedIntegrator, make_controller
from hybrid_follower.hybrid import ALL_CONTROLLERS, HybridController, LeaderMotion

Q_CONTACT = np.array([3.14159265, -2.7369, 0.8489, 3.14159265, 2.8244, -1.5708])


def variant(name='const_step', controller='hybrid_thesis', params=None, **changes):
    source = copy.deepcopy(load_scenario(name).source)
    source['follower']['controller'] = controller
    if params:
        source['follower']['controller_params'] = params
    for dotted, value in changes.items():
        node = source
        *path, last = dotted.split('.')
        for key in path:
            node = node.setdefault(key, {})
        node[last] = value
    return scenario_from_dict(source, name)


def run(sc, **kwargs):
    ts = HeadlessSimulation(sc, **kwargs).run()
    assert np.all(np.isfinite(ts))
    return ts


def at(ts, t, col):
    return ts[int(np.argmin(np.abs(ts[:, 0] - t))), COL[col]]


def spring_wall(k=1e4, position=0.8):
    return {
        'wall.model': 'spring_damper',
        'wall.spring_damper': {'stiffness': k, 'damping': 50.0},
        'wall.position': position,
    }


def scaled_model(sc, scale):
    import dataclasses

    robot = sc.robot
    return ArmModel(
        dataclasses.replace(robot, links=tuple(dataclasses.replace(lk, mass=lk.mass * scale) for lk in robot.links))
    )


# --- configuration and factory -------------------------------------------------------------------
def _tuning_point_from_first_principles(sc, guess):
    """(X_c, q_c, w, k0) computed without tuning_rule(): the wall distance where the repulsive field
    gives F_d(0) (bisection on the field itself), its stiffness by a central difference, and the
    mobility w as the flange's y acceleration per newton pushed along y, from the articulated-body
    forward dynamics at rest (no mass matrix inverse, no analytical Jacobian)."""
    wall = sc.wall
    f0 = float(np.linalg.norm(sc.follower.force_reference.wrench(0.0)[:3]))
    lo, hi = wall.rho_min, wall.rho0  # the field falls monotonically from rho_min to 0 at rho0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if repulsive_force(mid, wall.eta, wall.rho0, wall.rho_min) > f0 else (lo, mid)
    rho = 0.5 * (lo + hi)
    h = 1e-7
    k0 = (
        repulsive_force(rho - h, wall.eta, wall.rho0, wall.rho_min)
        - repulsive_force(rho + h, wall.eta, wall.rho0, wall.rho_min)
    ) / (2 * h)
    pose = np.array(sc.leader.trajectory.sample(0.0)[0], dtype=float)
    pose[:3] = sc.leader.trajectory.center
    assert np.allclose(wall.normal, [0.0, 1.0, 0.0])
    pose[1] = wall.offset - rho
    model = ArmModel(sc.robot)
    q = solve_ik(model, pose, guess)
    data = model.new_data()
    _, p = model.flange_pose(data, q)
    np.testing.assert_allclose(p, pose[:3], atol=1e-9)
    zero = np.zeros(6)
    jac = model.jacobian(data, q)
    gravity = model.inverse_dynamics(data, q, zero, zero)
    qdd = model.forward_dynamics(data, q, zero, gravity + jac.T @ np.array([0.0, 1.0, 0, 0, 0, 0]))
    w = float(jac[1] @ qdd)  # at rest the flange acceleration is J q'' (no J' q' term)
    return pose, q, w, k0


def test_yaml_gains_follow_the_stated_tuning_rule():
    """controllers.yaml holds what tuning_rule() computes from the default scenario (rounded to 5 digits),
    and the rule's tuning point (X_c, w, k0) agrees with an independent computation from the model."""
    tune = tuning_inputs()
    sc = load_scenario(tune['scenario'])
    guess = np.array(tune['contact_pose_guess'], dtype=float)
    rule = tuning_rule(ArmModel(sc.robot), sc, guess, float(tune['integral_fraction']))
    pose, q_c, w, k0 = _tuning_point_from_first_principles(sc, guess)
    np.testing.assert_allclose(rule['contact_pose'], pose, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rule['gain_configuration'], q_c, rtol=0, atol=1e-7)
    assert rule['w'] == pytest.approx(w, rel=1e-9)
    assert rule['w'] == pytest.approx(mobility_along_normal(ArmModel(sc.robot), q_c, [0.0, 1.0, 0.0]), rel=1e-9)
    assert rule['wall_stiffness'] == pytest.approx(k0, rel=1e-6)
    assert rule['omega_f2'] == pytest.approx(w * sc.follower.control.gains.K_fp[1] * k0, rel=1e-6)
    # the numbers the file's comments quote are the rule's (they went stale once when the wall changed)
    text = controllers_file().read_text()
    quoted = re.search(
        r'results of the rule, for reference: X_c = \[0, ([0-9.]+), 1, 0, 0, -pi\], w = ([0-9.]+) 1/kg,'
        r'\s*#\s*k0 = ([0-9.]+) N/m, omega_f\^2 = ([0-9.]+) s\^-2, M = ([0-9.]+) kg',
        text,
    )
    assert quoted, 'controllers.yaml: the "results of the rule" comment is missing or reworded'
    expected_values = (pose[1], rule['w'], rule['wall_stiffness'], rule['omega_f2'], rule['mass'])
    for value, expected in zip(map(float, quoted.groups()), expected_values, strict=True):
        assert value == pytest.approx(expected, rel=5e-6), 'controllers.yaml comment: stale tuning-point number'
    for law in LAWS:
        params = controller_parameters(variant('circle_step', law).follower.control)
        for name, expected in rule[law].items():
            np.testing.assert_allclose(
                params[name], expected, rtol=2e-5 if name == 'gain_pose' else 1e-4, err_msg=f'{law}.{name}'
            )
    # the matched contact bandwidth, including the normal springs of parallel and impedance
    p = controller_parameters(variant('circle_step', 'parallel').follower.control)
    assert p['K_P'][1] * (1 + p['C_P'][1] * rule['wall_stiffness']) == pytest.approx(rule['omega_f2'], rel=1e-4)
    i = controller_parameters(variant('circle_step', 'impedance').follower.control)
    assert (i['K_d'][1] + rule['wall_stiffness']) / i['M_d'][1] == pytest.approx(rule['omega_f2'], rel=1e-4)


def test_factory_returns_the_unchanged_hybrid_controller_bit_identically():
    sc = load_scenario('const_step')
    arm = ArmModel(sc.robot)
    leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), np.full(6, 0.01), np.full(6, 0.1))
    wrench = np.array([0.3, -7.0, 0.2, 0.01, 0.0, 0.02])
    for cfg in (sc.follower.control, load_scenario('position_exact').follower.control):
        a = make_controller(arm, cfg)
        assert type(a) is HybridController
        b = HybridController(arm, cfg)
        for frame in ('world', 'sensor'):
            ta = a.compute(Q_CONTACT, np.full(6, 0.02), leader, wrench, sc.follower.force_reference.wrench(1.0), frame)
            tb = b.compute(Q_CONTACT, np.full(6, 0.02), leader, wrench, sc.follower.force_reference.wrench(1.0), frame)
            np.testing.assert_array_equal(ta.torque, tb.torque)
    assert type(make_controller(arm, sc)) is HybridController  # a Scenario or FollowerSpec is accepted too
    assert type(make_controller(arm, sc.follower)) is HybridController


@pytest.mark.parametrize('law', sorted(LAWS))
def test_every_law_has_the_hybrid_interface(law):
    sc = variant('const_step', law)
    arm = ArmModel(sc.robot)
    ctrl = make_controller(arm, sc)
    assert ctrl.config.controller == law and ctrl.period == sc.control_period
    leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), np.zeros(6), np.zeros(6))
    f_world = np.array([0.0, 8.0, 0.0, 0.0, 0.0, 0.0])
    out = ctrl.compute(Q_CONTACT, np.zeros(6), leader, f_world, np.array([0, 10.0, 0, 0, 0, 0]))
    assert out.torque.shape == (6,) and np.all(np.isfinite(out.torque))
    np.testing.assert_allclose(out.force, f_world)
    np.testing.assert_allclose(out.force_error[1], 2.0)
    # the same wrench given as the sensor reports it (on the sensor, flange frame) gives the same torque
    from wall_sensor.sensor import world_to_sensor

    rotation = arm.flange_pose(arm.new_data(), Q_CONTACT)[0]
    ctrl.reset()
    sensor = make_controller(arm, sc).compute(
        Q_CONTACT,
        np.zeros(6),
        leader,
        world_to_sensor(f_world, rotation),
        np.array([0, 10.0, 0, 0, 0, 0]),
        wrench_frame='sensor',
    )
    np.testing.assert_allclose(sensor.torque, out.torque, atol=1e-9)


def test_hybrid_controller_refuses_a_comparison_law_and_bad_params_name_the_key():
    sc = variant('const_step', 'impedance')
    with pytest.raises(ConfigError, match='make_controller'):
        HybridController(ArmModel(sc.robot), sc.follower.control)
    with pytest.raises(ConfigError, match=r'follower\.controller_params\.K_x: unknown key'):
        variant('const_step', 'impedance', params={'K_x': 1})
    with pytest.raises(ConfigError, match=r'follower\.controller_params\.K_d\[1\]'):
        variant('const_step', 'impedance', params={'K_d': [1, -1, 1, 1, 1, 1]})
    with pytest.raises(ConfigError, match=r'takes its gains from follower\.gains'):
        variant('const_step', 'hybrid_thesis', params={'K_d': [1] * 6})
    assert set(ALL_CONTROLLERS) == set(LAWS) | {'hybrid_thesis', 'position'}
    over = variant('const_step', 'impedance', params={'force_reference': False})
    assert controller_parameters(over.follower.control)['force_reference'] is False


def test_integrators_are_gated_bounded_and_resettable():
    integ = BoundedIntegrator(np.array([0, 1, 0, 0, 0, 0]), np.full(6, 50.0), 20.0, 0.01, 0.5)
    for _ in range(1000):  # free space: no force measured -> nothing integrates
        integ.update(np.array([0, 10.0, 0, 0, 0, 0]), np.zeros(6))
    assert not integ.state.any()
    for _ in range(1000):  # in contact with a persistent error: clamps at |K_I z| = 20 N
        integ.update(np.array([5.0, 10.0, 0, 0, 0, 0]), np.array([3.0, 3.0, 0, 0, 0, 0]))
    assert integ.state[1] * 50.0 == pytest.approx(20.0) and integ.saturated
    assert integ.state[0] == 0.0  # not a force axis
    integ.reset()
    assert not integ.state.any()
    # the admittance's compliant offset is bounded too, and reset() clears it
    sc = variant('const_step', 'admittance')
    ctrl = make_controller(ArmModel(sc.robot), sc)
    leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), np.zeros(6), np.zeros(6))
    for _ in range(2000):
        ctrl.compute(Q_CONTACT, np.zeros(6), leader, np.array([0, 1e4, 0, 0, 0, 0]), np.zeros(6))
    assert abs(ctrl.offset[1]) == pytest.approx(ctrl.params['offset_limit_m'])
    assert not ctrl.offset[[0, 2, 3, 4, 5]].any()
    ctrl.reset()
    assert not ctrl.offset.any() and ctrl._euler is None


# --- each family's promise -----------------------------------------------------------------------
@pytest.mark.parametrize('shift', [0.005, -0.005])
def test_parallel_force_converges_to_fd_despite_a_wall_position_error(shift):
    """The integral of the force loop takes up the wall offset: F -> F_d at 10 N and after the step to 20 N."""
    sc = variant('const_step', 'parallel', duration_s=10.0, **{'wall.position': 0.8 + shift})
    ts = run(sc)
    assert at(ts, 4.99, 'fy') == pytest.approx(10.0, rel=2e-3)
    assert ts[-1, COL['fy']] == pytest.approx(20.0, rel=2e-3)
    # the position loop is on all axes: y follows the leader's y plus the force loop's shift x_F
    assert abs(ts[-1, COL['xl']] - ts[-1, COL['x']]) < 1e-5 and abs(ts[-1, COL['zl']] - ts[-1, COL['z']]) < 1e-5


def test_parallel_without_integral_keeps_the_force_its_proportional_shift_implies():
    """C_I = 0: at rest y = y_l + C_P (F_d - F) and F = wall(y) (solved for the repulsive field)."""
    sc = variant(
        'const_step', 'parallel', params={'C_I': [0, 0, 0, 0, 0, 0]}, duration_s=4.0, **{'wall.position': 0.805}
    )
    ts = run(sc)
    c_p = controller_parameters(sc.follower.control)['C_P'][1]
    y_l, w = ts[-1, COL['yl']], sc.wall
    expected = _solve_balance(lambda f: y_l + c_p * (10.0 - f), w)
    assert ts[-1, COL['fy']] == pytest.approx(expected, rel=2e-3)
    assert abs(expected - 10.0) > 1.0  # ... which is visibly not F_d: the integral is what removes it


def _solve_balance(y_of_force, wall, lo=0.0, hi=200.0):
    """F with F = repulsive(y_w - y(F)) by bisection (the law's static balance against the field)."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        rho = wall.offset - y_of_force(mid)
        f_wall = repulsive_force(rho, wall.eta, wall.rho0, wall.rho_min)
        lo, hi = (mid, hi) if f_wall > mid else (lo, mid)
    return 0.5 * (lo + hi)


IDEAL = {'inner_loop': 'ideal'}  # the admittance's idealised inner loop (ID + J^T F): the impedance expressions


@pytest.mark.parametrize('law', ['impedance', 'admittance'])
def test_impedance_families_settle_where_their_spring_and_the_wall_imply(law):
    """Default scenario (repulsive wall), F_d = 10 N: F = F_d + K (y_l - y) with F = field(y_w - y), i.e. the
    reference offset by F_d/K pressed through the law's spring (admittance: ideal inner loop)."""
    sc = variant('const_step', law, params=IDEAL if law == 'admittance' else None, duration_s=4.0)
    ts = run(sc)
    k = controller_parameters(sc.follower.control)['K_d' if law == 'impedance' else 'K_a'][1]
    y_l = ts[-1, COL['yl']]
    expected = _solve_balance(lambda f: y_l - (f - 10.0) / k, sc.wall)
    assert ts[-1, COL['fy']] == pytest.approx(expected, rel=1e-3)
    assert expected > 12.0  # the leader's y is on the wall plane, the field holds the arm ~30-33 mm off


@pytest.mark.parametrize('law, force_reference', [('impedance', True), ('impedance', False), ('admittance', True)])
def test_impedance_families_on_a_spring_wall_are_springs_in_series(law, force_reference):
    """Reference 10 mm inside a k = 1e4 wall: F = k/(k + K) (F_d + K (y_l - y_w)) = k K/(k + K) (y_r - y_w) with
    the offset reference y_r = y_l + F_d/K (F_d = 0 if not used; admittance: ideal inner loop)."""
    params = None if force_reference else {'force_reference': False}
    if law == 'admittance':
        params = IDEAL
    sc = variant('const_step', law, params=params, duration_s=4.0, **spring_wall(1e4, 0.79))
    ts = run(sc)
    k_law = controller_parameters(sc.follower.control)['K_d' if law == 'impedance' else 'K_a'][1]
    f_d = 10.0 if force_reference else 0.0
    expected = 1e4 / (1e4 + k_law) * (f_d + k_law * (ts[-1, COL['yl']] - 0.79))
    assert ts[-1, COL['fy']] == pytest.approx(expected, rel=1e-3)


def test_admittance_without_spring_regulates_the_force_and_stays_stiff_tangentially():
    """K_a = 0: the compliant offset integrates F_d - F until F = F_d; only the selected axis (S_f) complies."""
    sc = variant('const_step', 'admittance', params={'K_a': [0] * 6, **IDEAL}, duration_s=4.0, **spring_wall(1e4, 0.79))
    ctrl_ts = run(sc)
    assert ctrl_ts[-1, COL['fy']] == pytest.approx(10.0, rel=1e-3)
    assert abs(ctrl_ts[-1, COL['xl']] - ctrl_ts[-1, COL['x']]) < 1e-6


def test_raibert_craig_integral_brings_the_force_to_fd_even_with_a_wrong_gravity_model():
    """Controller masses +10 % (gravity compensation off by 10 %): with K_fI the force still -> F_d; without,
    the static error remains."""
    sc = variant('const_step', 'raibert_craig', duration_s=16.0)  # the 20-N step rings for ~8 s
    ts = run(sc, controller_model=scaled_model(sc, 1.1))
    assert at(ts, 4.99, 'fy') == pytest.approx(10.0, rel=3e-3)
    assert ts[-1, COL['fy']] == pytest.approx(20.0, rel=3e-3)
    p_only = variant('const_step', 'raibert_craig', params={'K_fI': [0] * 6}, duration_s=4.0)
    ts0 = run(p_only, controller_model=scaled_model(p_only, 1.1))
    assert abs(ts0[-1, COL['fy']] - 10.0) > 10 * abs(at(ts, 3.99, 'fy') - 10.0)


def test_yoshikawa_position_and_force_converge():
    """Circle (default scenario): tangential error small, force -> F_d; constant position: the force
    reaches F_d exactly even with a wrong gravity model (integral), the position exactly with the right one."""
    sc = variant('circle_step', 'yoshikawa', duration_s=12.0)
    ts = run(sc)
    late = ts[:, 0] > 9.0
    tan = np.hypot(ts[late, COL['xl']] - ts[late, COL['x']], ts[late, COL['zl']] - ts[late, COL['z']])
    assert tan.max() < 2e-3
    assert np.sqrt(np.mean((ts[late, COL['fy']] - 20.0) ** 2)) < 1.0
    # a 10 % heavy model: the gravity error is a constant force disturbance the integral removes
    # (a 10 % light one scales the normal damping K_fd down to 36 1/s and the 20-N step crosses the
    # sampled-data limit a < 2 K_fd / T: see docs/comparison.md)
    sc = variant('const_step', 'yoshikawa', duration_s=12.0)
    ts = run(sc, controller_model=scaled_model(sc, 1.1))
    assert ts[-1, COL['fy']] == pytest.approx(20.0, rel=2e-3)
    # with the exact model the PD position axes converge exactly
    ts_exact = run(variant('const_step', 'yoshikawa', duration_s=12.0))
    for col, lcol in (('x', 'xl'), ('z', 'zl')):
        assert abs(ts_exact[-1, COL[lcol]] - ts_exact[-1, COL[col]]) < 1e-5
    assert ts_exact[-1, COL['fy']] == pytest.approx(20.0, rel=1e-3)


def test_textbook_parallel_regulates_friction_the_selected_variant_leaves_it_to_the_position_loop():
    """Circle on a spring wall with μ = 0.3: the textbook law (no selection matrix) answers the tangential force
    error (F_d = 0 there) by shifting its tangential reference, but a sliding contact's friction stays μ F_n
    whatever the shift, so the integral winds to its bound and the follower leaves the leader; the S_f variant
    keeps the tangential axes on position control and follows the leader under the same friction force."""
    friction = {**spring_wall(1e4, 0.8), 'wall.friction': 0.3, 'duration_s': 7.0}
    out = {}
    for name, params in (('textbook', None), ('selected', {'force_axes': 'selection_force'})):
        ts = run(variant('circle_step', 'parallel', params=params, **friction))
        late = ts[:, 0] > 4.0
        tan = np.hypot(ts[late, COL['xl']] - ts[late, COL['x']], ts[late, COL['zl']] - ts[late, COL['z']])
        f_tan = np.hypot(ts[late, COL['fx']], ts[late, COL['fz']])
        out[name] = (float(np.sqrt(np.mean(tan**2))), float(np.mean(f_tan)), float(np.mean(ts[late, COL['fy']])))
    assert out['selected'][1] == pytest.approx(0.3 * out['selected'][2], rel=0.1)  # μ F_n while sliding
    assert out['textbook'][1] == pytest.approx(0.3 * out['textbook'][2], rel=0.1)  # still sliding
    assert out['textbook'][0] > 10 * out['selected'][0]
    assert (
        out['textbook'][0]
        > 0.5 * controller_parameters(variant('circle_step', 'parallel').follower.control)['position_offset_limit_m']
    )  # the tangential shift sits near its bound


def test_admittance_joint_servo_is_not_impedance_and_tracks_with_its_own_compliance():
    """The real inner loop (differential IK + joint PD through M_c) yields c F = (e_y^T J_a M_c^-1 J^T e_y / ω²) F
    under the contact force, in series with K_a and the wall: F = k (y_l - y_w + F_d/K_a) / (1 + k/K_a + k c);
    the ideal inner loop gives back impedance's k/(k + K) F_d."""
    from arm_sim.task_space import mobility_tensor, task_state

    kw = {'duration_s': 4.0, **spring_wall(1e4, 0.79)}
    servo = variant('const_step', 'admittance', **kw)
    ts = run(servo)
    ideal = run(variant('const_step', 'admittance', params={'inner_loop': 'ideal'}, **kw))
    imped = run(variant('const_step', 'impedance', **kw))
    assert ideal[-1, COL['fy']] == pytest.approx(imped[-1, COL['fy']], rel=1e-6)
    p = controller_parameters(servo.follower.control)
    arm = ArmModel(servo.robot)
    ctrl = make_controller(arm, servo)
    q = ts[-1, COL['q1'] : COL['q1'] + 6]
    zero = np.zeros(6)
    terms = arm.terms(arm.new_data(), q, zero)
    w_c = mobility_tensor(task_state(terms, zero).analytical_jacobian, ctrl.joint_inertia, terms.jacobian)[1, 1]
    k, k_a, c = 1e4, p['K_a'][1], w_c / p['inner_omega'] ** 2
    expected = k * (ts[-1, COL['yl']] - 0.79 + 10.0 / k_a) / (1 + k / k_a + k * c)
    assert ts[-1, COL['fy']] == pytest.approx(expected, rel=1e-2)
    assert abs(ts[-1, COL['fy']] - imped[-1, COL['fy']]) > 0.1  # not the impedance law
    assert abs(ts[-1, COL['xl']] - ts[-1, COL['x']]) < 2e-3 and abs(ts[-1, COL['zl']] - ts[-1, COL['z']]) < 2e-3
