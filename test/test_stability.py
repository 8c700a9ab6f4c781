"""The force-axis stability tool (hybrid_analysis.stability) set against the headless simulation.

One algorithm against another: the tool's linear (continuous, exact-ZOH sampled, delayed) models of
ÿ + K_fd ẏ = w K_fp (F_d - F) are checked against the full 6-DOF pinocchio/RK4 loop of
hybrid_bringup.headless, which knows nothing about them. Thresholds (stated per test):

(a) boundary: k = 0.5 k_max converges (|F - F_d| < 0.05 N over the last second, no contact loss after
    1.5 s), k = 2 k_max bounces (contact lost in >= 20 % of the last second's samples); the DESIGN
    facts k = 1e4 (stable) / 1e5 (bounces) are predicted and reproduced; started in contact, the
    simulated per-step growth/decay ratio of |F - F_d| equals the spectral radius within 0.005 at
    0.9 and 1.03 k_max, with delay 0 and with a 1-step force delay;
(b) free-space approach speed: within 3 % of w K_fp F_d / K_fd (w at the contact pose) at contact,
    and of the local w(q) along the approach;
(c) force settling time (no-ringing case k = 400 N/m, d = 10 N s/m): simulation within 15 % of the
    dominant discrete pole's 2 % settling time, no overshoot;
(d) discrete -> continuous: ln(z)/T -> s as T -> 0 (relative error < 1e-3 at T = 1e-5, O(T));
(e) the CLI: --json figures equal the library's, --help documents the options, bad input exits 2.
Plus the repulsive linearisation (η = 1.25e-5 stable at 10 N, bouncing after the step to 20 N; the previously
shipped η = 1.3e-4 stable only below 23.2 N; the shipped η = 2e-3 stable over the scenarios' 8-30 N and equal to
config/scenarios/_common.yaml), the impact-peak and step-overshoot estimates and the slow-variation bounds. Total
run time is ~15 s.
"""

import copy
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario, scenario_from_dict, scenario_names
from hybrid_common.resources import scenario_dir

from hybrid_analysis import stability as st

COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}
LEADER_GUESS = [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
KFP, KFD, T = 10.0, 40.0, 0.01
CONSTANT_10N = {'axis': 'y', 'terms': [{'type': 'constant', 'value': 10.0}]}
PREVIOUS_ETA = 1.3e-4  # the η shipped before 2e-3 (10 N at 19.9 mm): stable only below 23.2 N


def wall_variant(k, d=50.0, duration=3.0, initial_pose=None, force_reference=None, model='spring_damper', eta=None):
    """const_step with a spring_damper wall (or repulsive with a given η) and optional start / F_d."""
    src = copy.deepcopy(load_scenario('const_step').source)
    src['wall']['model'] = model
    if model == 'spring_damper':
        src['wall']['spring_damper'] = {'stiffness': float(k), 'damping': float(d)}
    if eta is not None:
        src['wall']['repulsive']['eta'] = eta
    src['duration_s'] = duration
    if initial_pose is not None:
        src['initial_pose'] = initial_pose
        src['initial_guess'] = LEADER_GUESS
    if force_reference is not None:
        src['follower']['force_reference'] = force_reference
    return scenario_from_dict(src, 'const_step')


def eta_variant(name, eta, duration=None):
    """A shipped scenario with the repulsive field's η replaced (for the previous η = 1.3e-4)."""
    src = copy.deepcopy(load_scenario(name).source)
    src['wall']['repulsive']['eta'] = eta
    if duration is not None:
        src['duration_s'] = duration
    return scenario_from_dict(src, name)


def delay_sensor(sim, steps):
    """Test-only: make the wrist sensor report the reading of ``steps`` control periods ago."""
    measure, buffer = sim.sensor.measure, []

    def delayed(q, qd):
        buffer.append(measure(q, qd))
        return buffer[-1 - steps] if len(buffer) > steps else buffer[0]

    sim.sensor.measure = delayed
    return sim


def contact_w(k, d=50.0, force=10.0):
    return st.scenario_mobility('const_step', st.ContactSpec('spring_damper', k, d), force)[0]


@pytest.fixture(scope='module')
def w_contact():
    return contact_w(1e4)


# ---------------------------------------------------------------------------------------------
# numerics of the tool itself
# ---------------------------------------------------------------------------------------------
def test_expm_matches_closed_forms():
    """Padé expm against V e^Λ V^-1 (distinct eigenvalues), a nilpotent case and the ZOH Γ of ÿ = u."""
    a = np.array([[0.0, 1.0], [-2000.0, -60.0]])
    lam, vec = np.linalg.eig(a * 0.01)
    exact = (vec @ np.diag(np.exp(lam)) @ np.linalg.inv(vec)).real
    np.testing.assert_allclose(st.expm(a * 0.01), exact, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(st.expm(np.array([[0.0, 0.01], [0.0, 0.0]])), [[1.0, 0.01], [0.0, 1.0]], atol=1e-15)
    phi, gamma = st.plant_discretisation(0.17, 0.0, 0.0, 0.01)
    np.testing.assert_allclose(phi, [[1.0, 0.01], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(gamma, [0.5e-4, 0.01], atol=1e-15)


def test_discrete_poles_tend_to_exp_sT_as_T_goes_to_zero():
    """(d) ln(z)/T of the sampled loop -> the continuous poles s, with error O(T)."""
    w, k, d = 0.17, 1e4, 50.0
    s = st.force_axis_continuous_poles(w, KFP, KFD, k, d)
    errors = []
    for period in (1e-3, 1e-4, 1e-5):
        z = st.force_axis_discrete_poles(w, KFP, KFD, k, d, period)
        s_eq = np.log(z) / period
        # match each continuous pole with the nearest equivalent pole
        err = max(min(abs(se - sc) for se in s_eq) / abs(sc) for sc in s)
        errors.append(err)
        assert (
            max(
                abs(zi - np.exp(sc * period))
                for zi, sc in zip(sorted(z, key=np.imag), sorted(s, key=np.imag), strict=True)
            )
            < 50 * period
        )
    assert errors[-1] < 1e-3
    assert errors[0] / errors[1] > 5 and errors[1] / errors[2] > 5  # first order in T


def test_rule_of_thumb_matches_bisection():
    """k_max ≈ 2 (K_fd / (w (K_fp - 1)) + d) / T within 10 % for the thesis's gains (d = 0 and 50)."""
    for d in (0.0, 50.0):
        exact = st.max_stable_stiffness(0.17, KFP, KFD, d, T)
        assert st.approximate_max_stiffness(0.17, KFP, KFD, d, T) == pytest.approx(exact, rel=0.10)
    assert st.approximate_max_stiffness(0.17, 1.0, KFD, 50.0, T) == math.inf


def test_validation_messages():
    with pytest.raises(ValueError, match='stiffness'):
        st.force_axis_continuous_poles(0.17, KFP, KFD, -1.0)
    with pytest.raises(ValueError, match='w '):
        st.force_axis_discrete_matrix(0.0, KFP, KFD, 1e4)
    with pytest.raises(ValueError, match='delay_steps'):
        st.force_axis_discrete_matrix(0.17, KFP, KFD, 1e4, delay_steps=-1)
    with pytest.raises(ValueError, match='period'):
        st.plant_discretisation(0.17, 1e4, 50.0, 0.0)
    with pytest.raises(ValueError, match='square'):
        st.spectral_radius(np.zeros((2, 3)))
    with pytest.raises(ValueError, match='contact'):
        st.ContactSpec('rubber')
    with pytest.raises(ValueError, match='Hurwitz'):
        st.lyapunov_continuous(np.array([[0.0, 1.0], [1.0, 0.0]]))


def test_mobility_along_normal_is_W_yy(arm):
    from arm_sim.task_space import mobility_tensor, task_state

    q = np.array([3.14159265, -2.7336, 0.8038, 3.14159265, 2.7825, -1.5708])
    terms = arm.terms(arm.new_data(), q, np.zeros(6))
    ts = task_state(terms, np.zeros(6))
    w_yy = mobility_tensor(ts.analytical_jacobian, terms.mass_matrix, terms.jacobian)[1, 1]
    assert st.mobility_along_normal(arm, q, 1) == pytest.approx(w_yy, rel=1e-12)
    assert st.mobility_along_normal(arm, q, [0.0, 1.0, 0.0]) == pytest.approx(w_yy, rel=1e-12)


def test_repulsive_linearisation_numbers():
    """k_loc = η (3/ρ⁴ - 2/(ρ0 ρ³)) at the ρ where F = F_op (docs/stability.md table)."""
    rho, k = st.repulsive_linearisation(10.0, 1.3e-4, 0.05)
    assert rho == pytest.approx(0.01986, abs=1e-5)
    assert k == pytest.approx(1.3e-4 * (3 / rho**4 - 2 / (0.05 * rho**3)), rel=1e-9)
    assert k == pytest.approx(1842, rel=1e-3)
    rho5, k5 = st.repulsive_linearisation(10.0, 1.4e-6, 0.05)
    assert rho5 == pytest.approx(0.005, abs=5e-5)
    assert k5 == pytest.approx(6207, rel=1e-3)
    for force, rho_mm, k_loc in ((10.0, 37.17, 1586), (20.0, 32.63, 2990), (30.0, 29.92, 4502)):  # shipped η = 2e-3
        rho_s, k_s = st.repulsive_linearisation(force, st.DEFAULT_ETA, 0.05)
        assert rho_s * 1e3 == pytest.approx(rho_mm, abs=0.01) and k_s == pytest.approx(k_loc, rel=1e-3)


def test_default_eta_is_the_shipped_config():
    """The tool's default η (CLI --eta, ContactSpec) is the one config/scenarios/_common.yaml ships, and every
    repulsive scenario uses it."""
    common = yaml.safe_load((scenario_dir() / '_common.yaml').read_text())
    assert float(common['wall']['repulsive']['eta']) == st.DEFAULT_ETA
    assert st.ContactSpec('repulsive').eta == st.DEFAULT_ETA
    repulsive = [n for n in scenario_names() if load_scenario(n).wall.model == 'repulsive']
    assert len(repulsive) >= 7
    for name in repulsive:
        assert load_scenario(name).wall.eta == st.DEFAULT_ETA, name


# ---------------------------------------------------------------------------------------------
# (a) the stability boundary against the simulation
# ---------------------------------------------------------------------------------------------
def test_boundary_from_impact_in_headless(w_contact):
    """(a) const_step from X(0) (impact included): 0.5 k_max and 1e4 converge, 2 k_max and 1e5 bounce."""
    k_max = st.max_stable_stiffness(w_contact, KFP, KFD, 50.0, T)
    assert 1.2e4 < k_max < 2.0e4  # DESIGN: 1e4 converges, 1e5 bounces
    for k, stable in ((0.5 * k_max, True), (1e4, True), (2 * k_max, False), (1e5, False)):
        w = contact_w(k)
        assert (st.spectral_radius(st.force_axis_discrete_matrix(w, KFP, KFD, k, 50.0, T)) < 1) == stable
        ts = HeadlessSimulation(wall_variant(k, duration=3.0)).run()
        t, fy = ts[:, 0], ts[:, COL['fy']]
        last = t >= 2.0
        lost_after_settle = np.mean(fy[t >= 1.5] <= 0.0)
        if stable:
            assert np.max(np.abs(fy[last] - 10.0)) < 0.05, k
            assert lost_after_settle == 0.0, k
        else:
            assert np.mean(fy[last] <= 0.0) >= 0.2, k  # bouncing: loses contact again and again
            assert fy[last].max() > 30.0, k


@pytest.mark.parametrize('delay', [0, 1])
def test_growth_rate_in_contact_equals_spectral_radius(delay, w_contact):
    """(a) Started in contact 20 µm off equilibrium: the simulated per-step ratio of the |F - F_d| envelope
    (window maxima 0.2-0.6 s vs 1.0-1.4 s) equals the spectral radius within 0.005 just inside (0.9 k_max)
    and just outside (1.03 k_max) the predicted boundary, with the force measurement 0 or 1 step old."""
    k_max = st.max_stable_stiffness(w_contact, KFP, KFD, 50.0, T, delay)
    for factor in (0.9, 1.03):
        k = factor * k_max
        rho = st.spectral_radius(st.force_axis_discrete_matrix(w_contact, KFP, KFD, k, 50.0, T, delay))
        sc = wall_variant(
            k,
            duration=1.4,
            initial_pose=[0.0, 0.8 + 10.0 / k + 2e-5, 1.0, 0.0, 0.0, '-pi'],
            force_reference=CONSTANT_10N,
        )
        ts = delay_sensor(HeadlessSimulation(sc), delay).run()
        err = np.abs(ts[:, COL['fy']] - 10.0)
        ratio = (err[100:140].max() / err[20:60].max()) ** (1 / 80)
        assert ratio == pytest.approx(rho, abs=0.005), (delay, factor)
        assert (ratio < 1.0) == (factor < 1.0)


# ---------------------------------------------------------------------------------------------
# (b) free-space approach speed
# ---------------------------------------------------------------------------------------------
def test_free_space_approach_speed(w_contact):
    """(b) From y = 0.3 m the arm reaches terminal speed w K_fp F_d / K_fd long before the wall: the speed at the
    last sample before contact is within 3 % of the prediction with w at the contact pose, and along the approach
    (t >= 0.3 s) within 3 % of the prediction with the local w(q)."""
    sim = HeadlessSimulation(wall_variant(1e4, duration=1.3, initial_pose=[0.0, 0.3, 1.0, 0.0, 0.0, '-pi']))
    ts = sim.run()
    fy, t = ts[:, COL['fy']], ts[:, 0]
    k0 = int(np.argmax(fy > 0))
    assert k0 > 50
    data = sim.model.new_data()
    q, qd = ts[:, COL['q1'] : COL['q1'] + 6], ts[:, COL['qd1'] : COL['qd1'] + 6]
    speed = np.array([(sim.model.jacobian(data, q[i]) @ qd[i])[1] for i in range(k0)])
    assert speed[-1] == pytest.approx(st.approach_speed(w_contact, KFP, KFD, 10.0), rel=0.03)
    for i in range(int(0.3 / T), k0, 10):
        local = st.approach_speed(st.mobility_along_normal(sim.model, q[i]), KFP, KFD, 10.0)
        assert speed[i] == pytest.approx(local, rel=0.03), t[i]


# ---------------------------------------------------------------------------------------------
# (c) settling time
# ---------------------------------------------------------------------------------------------
def test_force_settling_time_without_ringing():
    """(c) k = 400 N/m, d = 10 N s/m: k/d = K_fd, so the zero -k/d cancels the pole -K_fd and the force follows a
    first-order lag (no ringing). A 10 N step (F_d = 20 N from the 10 N equilibrium) settles (2 % band, 0.2 N) within
    15 % of the tool's settling time from the dominant discrete pole, without overshoot."""
    k, d = 400.0, 10.0
    w = st.scenario_mobility('const_step', st.ContactSpec('spring_damper', k, d), 15.0)[0]  # mid-way pose
    poles = st.force_axis_discrete_poles(w, KFP, KFD, k, d, T)
    assert np.all(np.abs(np.imag(poles)) < 1e-12) and np.all(np.real(poles) > 0)  # real, positive: no ringing
    predicted = st.settling_time(poles, T)
    sc = wall_variant(
        k,
        d,
        duration=1.0,
        initial_pose=[0.0, 0.8 + 10.0 / k, 1.0, 0.0, 0.0, '-pi'],
        force_reference={'axis': 'y', 'terms': [{'type': 'constant', 'value': 20.0}]},
    )
    ts = HeadlessSimulation(sc).run()
    t, fy = ts[:, 0], ts[:, COL['fy']]
    outside = np.flatnonzero(np.abs(fy - 20.0) > 0.2)
    simulated = t[outside[-1] + 1]
    assert simulated == pytest.approx(predicted, rel=0.15)
    assert fy.max() < 20.02


# ---------------------------------------------------------------------------------------------
# repulsive linearisation and impact
# ---------------------------------------------------------------------------------------------
def test_repulsive_linearisation_predicts_which_phase_of_const_step_bounces():
    """η = 1.25e-5 (10 N at 10 mm): the tool says stable at 10 N (k_loc = 3250 N/m) but unstable at 20 N
    (k_loc = 7918 N/m); const_step settles to 10 N (±0.01) before the step and bounces (loses contact, peaks > 100 N)
    after it. η = 1.3e-4 is stable at both forces (spectral radius 0.96 at 20 N: slow) and has settled to 20 N
    (±0.01) by t = 7.5 s, and so is the shipped η = 2e-3 (0.92 at 20 N)."""
    for eta, stable_after in ((1.25e-5, False), (PREVIOUS_ETA, True), (st.DEFAULT_ETA, True)):
        verdicts = []
        for force in (10.0, 20.0):
            spec = st.ContactSpec('repulsive', eta=eta)
            w = st.scenario_mobility('const_step', spec, force)[0]
            k_loc = spec.linearise(force)[0]
            verdicts.append(st.spectral_radius(st.force_axis_discrete_matrix(w, KFP, KFD, k_loc, 0.0, T)) < 1)
        assert verdicts == [True, stable_after]
        ts = HeadlessSimulation(wall_variant(0, model='repulsive', eta=eta, duration=8.0)).run()
        t, fy = ts[:, 0], ts[:, COL['fy']]
        before = (t >= 3.0) & (t < 5.0)
        assert np.max(np.abs(fy[before] - 10.0)) < 0.01
        if stable_after:
            assert np.max(np.abs(fy[t >= 7.5] - 20.0)) < 0.01
        else:
            assert fy[t >= 6.0].min() < 1e-3 and fy[t >= 6.0].max() > 100.0


def contact_growth_ratio(eta, force):
    """(simulated, predicted) per-step ratio of |F - F_d| for const_step's arm started in contact 20 µm off the
    repulsive equilibrium at ``force`` (window maxima 0.2-0.6 s vs 1.0-1.4 s) and the linearised spectral radius."""
    spec = st.ContactSpec('repulsive', eta=eta)
    w = st.scenario_mobility('const_step', spec, force)[0]
    k_loc, _, delta = spec.linearise(force)
    rho = st.spectral_radius(st.force_axis_discrete_matrix(w, KFP, KFD, k_loc, 0.0, T))
    sc = wall_variant(
        0,
        model='repulsive',
        eta=eta,
        duration=1.4,
        initial_pose=[0.0, 0.8 + delta + 2e-5, 1.0, 0.0, 0.0, '-pi'],
        force_reference={'axis': 'y', 'terms': [{'type': 'constant', 'value': force}]},
    )
    err = np.abs(HeadlessSimulation(sc).run()[:, COL['fy']] - force)
    return (err[100:140].max() / err[20:60].max()) ** (1 / 80), rho


def test_repulsive_field_is_stable_only_below_a_force_limit():
    """The previously shipped field (η = 1.3e-4, given explicitly) stiffens as F_d rises: the tool's largest stable
    operating force is ≈ 23 N. Started in contact 20 µm off the equilibrium, the simulated per-step ratio of
    |F - F_d| equals the linearised spectral radius within 0.005 at 20 N (0.966, decays) and 26 N (1.03, grows).
    const_ramp (F_d = 10 + t) with that η crosses the limit at t ≈ 13 s: |F - F_d| stays < 0.01 N up to 13 s (the
    ramp lag K_fd/(w K_fp k_loc) ≈ 0.005 N) and has grown more than five-fold in the last second. This is why
    η = 2e-3 is shipped (next test)."""
    spec = st.ContactSpec('repulsive', eta=PREVIOUS_ETA)
    f_max = st.max_stable_force(st.scenario_mobility('const_step', spec, 23.0)[0], KFP, KFD, PREVIOUS_ETA)
    assert 22.0 < f_max < 24.5
    for force in (20.0, 26.0):
        ratio, rho = contact_growth_ratio(PREVIOUS_ETA, force)
        assert ratio == pytest.approx(rho, abs=0.005), force
        assert (ratio < 1.0) == (force < f_max)
    ts = HeadlessSimulation(eta_variant('const_ramp', PREVIOUS_ETA)).run()
    t, err = ts[:, 0], np.abs(ts[:, COL['fdy']] - ts[:, COL['fy']])
    settled = err[(t >= 5.0) & (t < 13.0)].max()
    assert settled < 0.01
    # The oscillation grows from the numerical noise of the loop, so how far it has grown by t = 20 s
    # depends on round-off (0.074 N and > 0.1 N with two round-off-equivalent implementations of the
    # law); a five-fold growth over the settled lag does not.
    assert err[t >= 19.0].max() > 5.0 * settled


def test_shipped_repulsive_field_is_stable_over_the_scenarios_force_range():
    """The shipped η = 2e-3 (config/scenarios/_common.yaml) by the rule that chose it: the smallest η with one
    significant digit whose delay-0 spectral radius at the const_step contact pose stays <= 0.98 for every F_d in
    10-30 N (the scenarios use 8-30 N; 1e-3 and 1.5e-3 reach 0.988 and 0.981 at 30 N). Its figures: 0.853 at 10 N,
    0.916 at 20 N, 0.979 at 30 N, largest stable force ≈ 33 N. With the force one step old it is stable only below
    ≈ 12 N. Started in contact at 30 N, the headless per-step ratio of |F - F_d| equals the spectral radius within
    0.005; const_ramp as shipped keeps |F - F_d| < 0.05 N over its last 5 s (F_d = 25-30 N)."""

    def radii(eta, forces, delay=0):
        spec = st.ContactSpec('repulsive', eta=eta)
        out = []
        for force in forces:
            w = st.scenario_mobility('const_step', spec, force)[0]
            out.append(
                st.spectral_radius(st.force_axis_discrete_matrix(w, KFP, KFD, spec.linearise(force)[0], 0.0, T, delay))
            )
        return np.array(out)

    forces = np.arange(8.0, 30.5, 1.0)
    rho = radii(st.DEFAULT_ETA, forces)
    assert rho.max() <= 0.98 and np.all(np.diff(rho) > 0)  # worst at 30 N
    np.testing.assert_allclose(rho[np.isin(forces, (10.0, 20.0, 30.0))], [0.853, 0.916, 0.979], atol=1e-3)
    for smaller in (1e-3, 1.5e-3):  # the rule picks 2e-3: the next smaller candidates miss it at 30 N
        assert radii(smaller, [30.0])[0] > 0.98, smaller
    w30 = st.scenario_mobility('const_step', st.ContactSpec('repulsive'), 30.0)[0]
    assert 33.0 < st.max_stable_force(w30, KFP, KFD, st.DEFAULT_ETA) < 34.0
    assert 11.5 < st.max_stable_force(w30, KFP, KFD, st.DEFAULT_ETA, delay_steps=1) < 12.5
    ratio, rho30 = contact_growth_ratio(st.DEFAULT_ETA, 30.0)
    assert ratio == pytest.approx(rho30, abs=0.005) and ratio < 1.0
    ts = HeadlessSimulation(load_scenario('const_ramp')).run()
    t, err = ts[:, 0], np.abs(ts[:, COL['fdy']] - ts[:, COL['fy']])
    assert err[t >= 15.0].max() < 0.05


def test_one_step_force_delay_destabilises_const_step_as_shipped():
    """const_step as shipped (repulsive η = 2e-3): with the force 1 step old the tool puts k_loc(20 N) = 2990 N/m
    above k_max(delay 1) ≈ 1860 N/m (and k_loc(10 N) = 1586 N/m below it: spectral radius 0.976), so the loop settles
    at 10 N but must bounce after the step to 20 N; the headless run with a delayed sensor does (F within ±0.05 N of
    10 N over 3-5 s, then loses contact and peaks > 100 N), while without delay it settles (±0.01 N by t = 6.5 s;
    spectral radius 0.92 at 20 N)."""
    spec = st.ContactSpec('repulsive')
    w10, w20 = (st.scenario_mobility('const_step', spec, f)[0] for f in (10.0, 20.0))
    k10, k20 = spec.linearise(10.0)[0], spec.linearise(20.0)[0]
    assert k10 < st.max_stable_stiffness(w10, KFP, KFD, 0.0, T, 1)
    assert st.max_stable_stiffness(w20, KFP, KFD, 0.0, T, 1) < k20 < st.max_stable_stiffness(w20, KFP, KFD, 0.0, T, 0)
    for delay in (0, 1):
        ts = delay_sensor(HeadlessSimulation(load_scenario('const_step').with_duration(7.5)), delay).run()
        t, fy = ts[:, 0], ts[:, COL['fy']]
        assert np.max(np.abs(fy[(t >= 3.0) & (t < 5.0)] - 10.0)) < 0.05
        if delay == 0:
            assert np.max(np.abs(fy[t >= 6.5] - 20.0)) < 0.01
        else:
            assert fy[t >= 6.0].min() < 1e-3 and fy[t >= 6.0].max() > 100.0


def test_impact_peak_estimates(w_contact):
    """First contact of const_step on a spring_damper wall (k = 1e4, d = 50): the headless peak lies within 15 % of
    the reduced 1-D sampled loop's worst-phase peak and of the first-period bound (arm inertia 1/w), and below
    the linear bound v0 (d + k T)."""
    ts = HeadlessSimulation(wall_variant(1e4, duration=1.5)).run()
    peak = ts[:, COL['fy']].max()
    _, hi = st.impact_peak_force(w_contact, KFP, KFD, st.ContactSpec('spring_damper', 1e4, 50.0), 10.0)
    v0 = st.approach_speed(w_contact, KFP, KFD, 10.0)
    first = st.impact_first_sample_force(w_contact, v0, 1e4, 50.0)
    assert peak == pytest.approx(hi, rel=0.15)
    assert peak == pytest.approx(first, rel=0.15)
    assert peak < v0 * (50.0 + 1e4 * T)


@pytest.mark.parametrize('model', ['repulsive', 'spring_damper'])
def test_step_overshoot_matches_reduced_model(model):
    """The force spike at the F_d step (10 -> 20 N at t = 5 s) of const_step equals the reduced 1-D sampled loop's
    peak (started at the 10 N equilibrium, w at the 15 N contact pose) within 3 %: repulsive η = 2e-3 (the scenario
    as shipped; 28.3 N) and spring_damper k = 1e4, d = 50 (26.0 N)."""
    spec = st.ContactSpec(model, 1e4, 50.0)
    w = st.scenario_mobility('const_step', spec, 15.0)[0]
    reduced = st.simulate_force_axis(w, KFP, KFD, spec, 20.0, 2.0, spec.linearise(10.0)[2])['force'].max()
    sc = wall_variant(1e4, model=model, duration=7.0)
    ts = HeadlessSimulation(sc).run()
    headless = ts[ts[:, 0] >= 5.0, COL['fy']].max()
    assert headless == pytest.approx(reduced, rel=0.03)
    assert headless > 25.0  # a real spike: > 1.25 F_d


def test_slow_variation_along_the_circle():
    """circle_step: w(q) varies along the circle, but every frozen loop in the range is stable and the observed
    rates are > 100x below the sufficient bounds (continuous relative rate and sampled change per step)."""
    tr = st.mobility_along_trajectory('circle_step', samples=60)
    w_lo, w_hi = tr['w'].min(), tr['w'].max()
    assert 0.10 < w_lo < w_hi < 0.20
    assert st.relative_rate_bound(w_lo, w_hi, KFP, KFD, 1e4, 50.0) > 100 * np.max(tr['wdot'] / tr['w'])
    assert st.sampled_rate_bound(w_lo, w_hi, KFP, KFD, 1e4, 50.0, T) > 100 * np.max(np.abs(tr['wdot'])) * T


# ---------------------------------------------------------------------------------------------
# (e) command line
# ---------------------------------------------------------------------------------------------
def _cli(*args):
    env = {**os.environ, 'MPLBACKEND': 'Agg'}
    return subprocess.run(
        [sys.executable, '-m', 'hybrid_analysis.stability', *args], capture_output=True, text=True, env=env, timeout=60
    )


def test_cli_json_and_plot(tmp_path):
    """(e) --json prints the figures; they equal the library's; --plot writes a small PNG."""
    png = tmp_path / 'region.png'
    out = _cli('--json', '--w', '0.17', '--stiffness', '1e4', '--damping', '50', '--plot', str(png))
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data['stable'] is True
    assert data['spectral_radius'] == pytest.approx(
        st.spectral_radius(st.force_axis_discrete_matrix(0.17, KFP, KFD, 1e4, 50.0, T)), rel=1e-9
    )
    assert data['k_max_by_delay']['0'] == pytest.approx(st.max_stable_stiffness(0.17, KFP, KFD, 50.0, T), rel=1e-6)
    assert data['k_max_by_delay']['1'] == pytest.approx(st.max_stable_stiffness(0.17, KFP, KFD, 50.0, T, 1), rel=1e-6)
    assert data['approach_speed'] == pytest.approx(0.17 * 10 * 10 / 40)
    assert len(data['continuous_poles']) == 2 and len(data['discrete_poles']) == 2
    assert data['gain_margin'] > 1.0
    assert png.is_file() and png.stat().st_size < 150_000


def test_cli_text_help_and_errors():
    out = _cli('--contact', 'repulsive', '--eta', '1.4e-6', '--w', '0.17')
    assert out.returncode == 0, out.stderr
    assert 'stable                        : NO' in out.stdout and 'k_loc = 62' in out.stdout
    helptext = _cli('--help').stdout
    for option in (
        '--kfp',
        '--kfd',
        '--contact',
        '--stiffness',
        '--damping',
        '--eta',
        '--rho0',
        '--force',
        '--w',
        '--scenario',
        '--period',
        '--delay-steps',
        '--plot',
        '--json',
    ):
        assert option in helptext
    bad = _cli('--stiffness', '-5', '--w', '0.17')
    assert bad.returncode == 2 and 'stiffness' in bad.stderr
