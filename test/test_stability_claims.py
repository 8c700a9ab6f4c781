"""The corrected claims of docs/stability.md (issue 14, item 4), each checked with the stability tool.

One test per corrected statement; each sets the statement against the tool or against the headless
simulation, never against a copied figure:

(1) K_fp = 1 does not make the sampled loop unconditionally stable: the sampled K_fd ẏ term on the wall's
    own mass-spring has the boundary θ cot(θ/2) = K_fd T (θ = √(w k) T, d = 0), derived from the ZOH matrix
    here in closed form and found by the tool's bisection; θ* ≈ π - 2 K_fd T / π; with d = 50 the unstable
    band brackets θ = π;
(2) k > 0 is needed: with k = 0 the continuous loop has a pole at 0, the sampled one an eigenvalue 1, and the
    held-input recursion has no equilibrium (δ grows, F settles below F_d);
(3) the global continuous-time result is for constant w only: along circle_step (as shipped) w(q(t)) of the
    headless run varies by ~15 %, within the §2.3 local bounds;
(4) x_{k+1} = Φ x_k + Γ v_k is exact for the frozen 1-D model (its own RK4 integration agrees to round-off)
    but only approximate on the arm (the headless force departs from the recursion);
(5) η = 1.25e-5: which phase of const_step bounces depends on the IK branch (w), not on the force phase alone.

And two of the thesis observations we do not reproduce (docs/discussion.md §8), with their faithful variants:
(6) with F_d = 0, y stays put under the exact model but drifts under a controller model error (away from the
    wall for masses +10 %, toward it for -10 %), as in the thesis's Fig. 5.9;
(7) on the thesis's repulsive field a position reference 4 mm short of the wall still presses (Fig. 5.12's
    "never achieves contact" needs a contact that starts at the surface).

And (8) the statements of docs/stability.md §6 about hybrid_robust's extensions, at the law's configured values
(config/controllers.yaml): R.1's first-period impact bound and its w >= w0 scope, R.2's schedule margin over its
box (and where it is > 1), R.3's zero steady error under a constant disturbance, R.6's θ̇ = u^T (ω_l - ω).
"""

import copy
import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from arm_sim.ik import solve_ik
from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotConfig
from hybrid_analysis.stability.model import force_axis_integral_matrix
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import Scenario, load_scenario, scenario_from_dict

from hybrid_analysis import stability as st

COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}
KFP, KFD, T = 10.0, 40.0, 0.01
WALL_D = 50.0  # the spring_damper wall's damping [N s/m] (config/scenarios/_common.yaml)
LEADER_GUESS = [3.14, -2.74, 0.91, 3.14, 2.89, -1.57]
X0 = [0.0, 0.6, 1.0, 0.0, 1.0, 0.0]  # X(0) of eq. 5.1
OTHER_BRANCH_SEED = np.array([3.142, -2.074, -1.217, 3.142, 1.421, -1.571])
"""IK seed of another branch of const_step's contact pose (q2, q3 of the other elbow; docs/stability.md §3)."""


@pytest.fixture(scope='module')
def w_contact() -> float:
    """w at const_step's spring_damper contact pose (k = 1e4, 10 N)."""
    return st.scenario_mobility('const_step', st.ContactSpec('spring_damper', 1e4, WALL_D), 10.0)[0]


def radius(w: float, kfp: float, k: float, d: float, delay: int = 0) -> float:
    return st.spectral_radius(st.force_axis_discrete_matrix(w, kfp, KFD, k, d, T, delay))


def velocity_feedback_boundary(kfd_t: float) -> float:
    """θ* in (0, π) with θ cot(θ/2) = K_fd T: the Jury boundary of the wall's undamped mass-spring under the
    sampled velocity feedback -K_fd ẏ_k (char. polynomial z² - (2 cos θ - β) z + 1 - β, β = K_fd T sin θ / θ)."""
    lo, hi = 1e-9, math.pi - 1e-12
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid / math.tan(mid / 2) > kfd_t:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ---------------------------------------------------------------------------------------------
# (1) K_fp = 1: the sampled K_fd ẏ term has its own boundary near √(wk) T = π
# ---------------------------------------------------------------------------------------------
def test_kfp_one_closed_form_characteristic_polynomial(w_contact: float) -> None:
    """(1) d = 0, K_fp = 1: the tool's closed-loop matrix has trace 2 cos θ - β and determinant 1 - β."""
    for k in (1e4, 3e5, 6e5):
        theta = math.sqrt(w_contact * k) * T
        beta = KFD * T * math.sin(theta) / theta
        a = st.force_axis_discrete_matrix(w_contact, 1.0, KFD, k, 0.0, T)
        assert np.trace(a) == pytest.approx(2 * math.cos(theta) - beta, abs=1e-10)
        assert np.linalg.det(a) == pytest.approx(1 - beta, abs=1e-10)


def test_kfp_one_is_not_unconditionally_stable(w_contact: float) -> None:
    """(1) The rule of thumb has no stiffness limit at K_fp = 1 (no net sampled force feedback), but the exact
    loop has one: the tool's k_max (d = 0) equals the derived θ*²/(w T²), the radius crosses 1 between 0.98 and
    1.02 of it, θ* is within 1 % of π - 2 K_fd T / π, and the loop stays unstable up to θ = 2π (sin θ < 0)."""
    assert math.isinf(st.approximate_max_stiffness(w_contact, 1.0, KFD, 0.0, T))
    theta_star = velocity_feedback_boundary(KFD * T)
    k_star = theta_star**2 / (w_contact * T**2)
    assert st.max_stable_stiffness(w_contact, 1.0, KFD, 0.0, T) == pytest.approx(k_star, rel=1e-6)
    assert radius(w_contact, 1.0, 0.98 * k_star, 0.0) < 1.0 < radius(w_contact, 1.0, 1.02 * k_star, 0.0)
    assert theta_star == pytest.approx(math.pi - 2 * KFD * T / math.pi, rel=0.01)
    for theta in np.linspace(math.pi + 0.05, 2 * math.pi - 0.05, 12):
        assert radius(w_contact, 1.0, theta**2 / (w_contact * T**2), 0.0) > 1.0


def test_kfp_one_with_wall_damping_is_unstable_in_a_band_around_pi(w_contact: float) -> None:
    """(1) d = 50: the boundary lies within 2 % of the undamped θ*, the loop is unstable at θ = 3 (the issue's
    k = 5.36e5 N/m), stable again just above θ = π (the wall's damping closes the band), and the whole K_fp = 10
    stable interval (0, k_max) lies far below it."""
    theta_star = velocity_feedback_boundary(KFD * T)
    k_of = lambda theta: theta**2 / (w_contact * T**2)  # noqa: E731
    k_max = st.max_stable_stiffness(w_contact, 1.0, KFD, WALL_D, T)
    assert k_max is not None and k_max == pytest.approx(k_of(theta_star), rel=0.02)
    assert radius(w_contact, 1.0, k_of(3.0), WALL_D) > 1.05
    assert radius(w_contact, 1.0, 5.36e5, WALL_D) > 1.05
    assert radius(w_contact, 1.0, k_of(1.02 * math.pi), WALL_D) < 1.0
    k_max_thesis = st.max_stable_stiffness(w_contact, KFP, KFD, WALL_D, T)
    assert k_max_thesis is not None and k_max_thesis < 0.05 * k_max


# ---------------------------------------------------------------------------------------------
# (2) k > 0 is needed
# ---------------------------------------------------------------------------------------------
def test_zero_stiffness_has_no_equilibrium(w_contact: float) -> None:
    """(2) k = 0: a continuous pole at s = 0 and a sampled eigenvalue 1 (not asymptotically stable); iterating
    the exact held-input recursion from rest in contact, δ grows without bound and F = d ẏ settles at
    F_d a d / (K_fd + a d) < F_d, a = w K_fp."""
    d, fd = WALL_D, 10.0
    poles = st.force_axis_continuous_poles(w_contact, KFP, KFD, 0.0, d)
    assert np.min(np.abs(poles)) < 1e-12
    a_cl = st.force_axis_discrete_matrix(w_contact, KFP, KFD, 0.0, d, T)
    assert st.spectral_radius(a_cl) == pytest.approx(1.0, abs=1e-12)
    _, gamma = st.plant_discretisation(w_contact, 0.0, d, T)
    x = np.zeros(2)
    deltas = []
    for _ in range(2000):
        x = a_cl @ x + gamma * w_contact * KFP * fd
        deltas.append(x[0])
    a = w_contact * KFP
    assert d * x[1] == pytest.approx(fd * a * d / (KFD + a * d), rel=1e-9)
    assert d * x[1] < 0.9 * fd
    assert deltas[-1] > 2 * deltas[999] > 0  # linear growth: no equilibrium


# ---------------------------------------------------------------------------------------------
# (3) scope: constant w in §2.2; on the arm w(q(t)) varies, §2.3 is local
# ---------------------------------------------------------------------------------------------
def test_mobility_varies_along_circle_step_within_the_local_bounds() -> None:
    """(3) circle_step as shipped (repulsive wall): w(q(t)) of the headless run over t >= 1 s spans 0.15-0.18
    (more than 10 % variation, so the constant-w result of §2.2 does not apply as such); the reference-based
    mobility_along_trajectory gives the same range within 0.005; the observed ẇ/w is far inside the
    continuous bound relative_rate_bound and every frozen loop in the range is stable at 20 N."""
    sc = load_scenario('circle_step')
    model = ArmModel(sc.robot)
    ts = HeadlessSimulation(sc).run()
    t = ts[:, 0]
    sel = np.flatnonzero(t >= 1.0)[::5]
    w = np.array([st.mobility_along_normal(model, ts[i, COL['q1'] : COL['q1'] + 6], 1) for i in sel])
    assert (round(w.min(), 2), round(w.max(), 2)) == (0.15, 0.18)
    assert w.max() / w.min() > 1.1
    spec = st.ContactSpec('repulsive')
    ref = st.mobility_along_trajectory('circle_step', contact=spec, operating_force=20.0)
    assert ref['w'].min() == pytest.approx(w.min(), abs=0.005)
    assert ref['w'].max() == pytest.approx(w.max(), abs=0.005)
    k_loc = spec.linearise(20.0)[0]
    mu = st.relative_rate_bound(w.min(), w.max(), KFP, KFD, k_loc)
    assert np.max(ref['wdot'] / ref['w']) < 0.01 * mu
    assert max(radius(x, KFP, k_loc, 0.0) for x in np.linspace(w.min(), w.max(), 9)) < 1.0


# ---------------------------------------------------------------------------------------------
# (4) "exactly" only for the frozen-configuration 1-D model
# ---------------------------------------------------------------------------------------------
def contact_start_variant(k: float, duration: float) -> Scenario:
    """const_step on a spring_damper wall (k, d = 50) started in contact 20 µm beyond the 10 N equilibrium."""
    src = copy.deepcopy(load_scenario('const_step').source)
    src['wall']['model'] = 'spring_damper'
    src['wall']['spring_damper'] = {'stiffness': float(k), 'damping': WALL_D}
    src['duration_s'] = duration
    src['initial_pose'] = [0.0, 0.8 + 10.0 / k + 2e-5, 1.0, 0.0, 0.0, '-pi']
    src['initial_guess'] = LEADER_GUESS
    src['follower']['force_reference'] = {'axis': 'y', 'terms': [{'type': 'constant', 'value': 10.0}]}
    return scenario_from_dict(src, 'const_step')


def test_zoh_recursion_is_exact_for_the_1d_model_only(w_contact: float) -> None:
    """(4) From the same start (20 µm beyond δ*, at rest), 0.4 s at 0.9 k_max: the force error of the recursion
    z_{k+1} = A z_k equals the RK4-integrated reduced 1-D loop to 1e-6 of its amplitude (exact for that model),
    but the 6-DOF headless arm departs from it by more than 1e-4 of the amplitude (a model, not exact), while
    staying within 2 %."""
    k_max = st.max_stable_stiffness(w_contact, KFP, KFD, WALL_D, T)
    assert k_max is not None
    k = 0.9 * k_max
    n = 40
    a_cl = st.force_axis_discrete_matrix(w_contact, KFP, KFD, k, WALL_D, T)
    z, forces = np.array([2e-5, 0.0]), []
    for _ in range(n):
        forces.append(k * z[0] + WALL_D * z[1])
        z = a_cl @ z
    recursion = np.array(forces)
    scale = np.abs(recursion).max()
    reduced = st.simulate_force_axis(
        w_contact, KFP, KFD, st.ContactSpec('spring_damper', k, WALL_D), 10.0, n * T, 10.0 / k + 2e-5
    )
    assert np.max(np.abs(reduced['force'] - 10.0 - recursion)) < 1e-6 * scale
    headless = HeadlessSimulation(contact_start_variant(k, n * T)).run()[:n, COL['fy']] - 10.0
    departure = np.max(np.abs(headless - recursion)) / scale
    assert 1e-4 < departure < 0.02


# ---------------------------------------------------------------------------------------------
# (5) η = 1.25e-5: a different IK branch (different w), not only a different force phase
# ---------------------------------------------------------------------------------------------
def branch_variant(eta: float, initial_guess: np.ndarray | None, duration: float) -> Scenario:
    """const_step with the repulsive field's η replaced, started from X(0) on the IK branch of ``initial_guess``."""
    sc = load_scenario('const_step')
    src = copy.deepcopy(sc.source)
    src['wall']['repulsive']['eta'] = eta
    src['duration_s'] = duration
    if initial_guess is not None:
        q0 = solve_ik(ArmModel(sc.robot), np.array(X0), initial_guess)
        src['initial_guess'] = [float(v) for v in q0]
    return scenario_from_dict(src, 'const_step')


def test_eta_1_25e_5_verdict_at_20_n_depends_on_the_ik_branch() -> None:
    """(5) At const_step's 20 N equilibrium of η = 1.25e-5, the shipped branch (w at the contact pose) is
    unstable and the other elbow branch (smaller w) stable. The headless const_step agrees: on the shipped
    branch it bounces after the step (contact lost, peaks > 100 N), on the other branch it converges to 20 N
    (±0.01 N over its last second) through the same step; both settle at 10 N before it."""
    eta, force = 1.25e-5, 20.0
    spec = st.ContactSpec('repulsive', eta=eta)
    sc = load_scenario('const_step')
    model = ArmModel(sc.robot)
    q_ours, pose, axis = st.contact_configuration(sc, spec, force)
    q_other = solve_ik(model, pose, OTHER_BRANCH_SEED)
    assert np.max(np.abs(q_other - q_ours)) > 1.0  # a different branch of the same pose
    k_loc = spec.linearise(force)[0]
    w_ours, w_other = (st.mobility_along_normal(model, q, axis) for q in (q_ours, q_other))
    assert radius(w_ours, KFP, k_loc, 0.0) > 1.0 > radius(w_other, KFP, k_loc, 0.0)
    for guess, converges, duration in ((None, False, 8.0), (OTHER_BRANCH_SEED, True, 14.0)):
        ts = HeadlessSimulation(branch_variant(eta, guess, duration)).run()
        t, fy = ts[:, 0], ts[:, COL['fy']]
        assert np.max(np.abs(fy[(t >= 3.0) & (t < 5.0)] - 10.0)) < 0.01
        if converges:
            assert np.max(np.abs(fy[t >= 13.0] - 20.0)) < 0.01
            assert st.mobility_along_normal(model, ts[-1, COL['q1'] : COL['q1'] + 6], axis) == pytest.approx(
                w_other, rel=0.02
            )
        else:
            assert fy[t >= 6.0].min() < 1e-3 and fy[t >= 6.0].max() > 100.0


# ---------------------------------------------------------------------------------------------
# (6), (7) thesis observations we do not reproduce, and their faithful variants
# ---------------------------------------------------------------------------------------------
def scaled_mass_model(robot: RobotConfig, factor: float) -> ArmModel:
    """The controller's model with every link mass times ``factor`` (inertias unchanged)."""
    links = tuple(dataclasses.replace(link, mass=factor * link.mass) for link in robot.links)
    return ArmModel(dataclasses.replace(robot, links=links))


def test_zero_force_y_drifts_only_under_model_error() -> None:
    """(6) circle_zero_force, 10 s: with the exact model y moves by < 1 mm after t = 1 s; with the controller's
    masses +10 % it drifts away from the wall by > 2 cm, with -10 % toward it by > 2 cm; no contact in any."""
    src = copy.deepcopy(load_scenario('circle_zero_force').source)
    src['duration_s'] = 10.0
    sc = scenario_from_dict(src, 'circle_zero_force')
    assert isinstance(sc.robot, RobotConfig)  # the thesis's DH arm
    for factor, direction in ((None, 0), (1.1, -1), (0.9, 1)):
        model = None if factor is None else scaled_mass_model(sc.robot, factor)
        ts = HeadlessSimulation(sc, controller_model=model).run()
        t, y = ts[:, 0], ts[:, COL['y']]
        late = y[t >= 1.0]
        assert np.all(ts[:, COL['fy']] == 0.0)
        if direction == 0:
            assert np.ptp(late) < 1e-3
        else:
            assert direction * (late[-1] - late[0]) > 0.02, factor


def test_repulsive_field_makes_a_short_position_reference_press() -> None:
    """(7) position_wall_closer (reference 4 mm short of the wall) on the shipped repulsive field, 5 s: contact
    within the first second and more than 10 N over the last second, where the spring_damper wall it ships with
    is never touched."""
    for model, touches in (('spring_damper', False), ('repulsive', True)):
        src = copy.deepcopy(load_scenario('position_wall_closer').source)
        src['wall']['model'] = model
        src['duration_s'] = 5.0
        ts = HeadlessSimulation(scenario_from_dict(src, 'position_wall_closer')).run()
        t, fy = ts[:, 0], ts[:, COL['fy']]
        if touches:
            assert fy[t < 1.0].max() > 0.0 and fy[t >= 4.0].min() > 10.0
        else:
            assert fy.max() == 0.0


# ---------------------------------------------------------------------------------------------
# (8) docs/stability.md §6: what the analysis proves about hybrid_robust's extensions
# ---------------------------------------------------------------------------------------------
def robust_section() -> dict[str, Any]:
    """config/controllers.yaml's ``hybrid_robust`` section (the law's configured values)."""
    from hybrid_follower.controller_params import load_controllers_file

    return load_controllers_file()['hybrid_robust']


def test_robust_approach_speed_bounds_the_first_period_impact() -> None:
    """(8, R.1) At the law's contact speed v_c = β |F_d| / p(k_max), p the largest over the schedule's box (its
    smallest w = w0 / 1.25 and d ∈ {0, d}), the tool's first-period impact stays <= β |F_d| on every wall up to
    k_max over the whole box and equals it at the box's worst corner; sized at w0 only (the former rule) it
    exceeds β |F_d| at w0 / 1.25 on the k_max wall."""
    from hybrid_follower.robust_law import RobustParams, contact_speed_per_newton, impact_force_per_speed

    p = robust_section()
    params = RobustParams.from_params(p)
    w0, d, k_max, beta = p['schedule_mobility'], p['schedule_damping'], p['stiffness_max_N_m'], p['impact_fraction']
    force = 10.0
    v_c = force * contact_speed_per_newton(params, T)
    for w in (w0 / 1.25, w0, 1.25 * w0):
        for dd in (0.0, d):
            for k in np.geomspace(1e2, k_max, 13):
                assert st.impact_first_sample_force(w, v_c, k, dd, T) <= beta * force * (1 + 1e-3), (w, dd, k)
    worst = max(st.impact_first_sample_force(w0 / 1.25, v_c, k_max, dd, T) for dd in (0.0, d))
    assert worst == pytest.approx(beta * force, rel=1e-3)
    v_w0 = beta * force / impact_force_per_speed(w0, k_max, d, T)
    assert st.impact_first_sample_force(w0 / 1.25, v_w0, k_max, d, T) > 1.05 * beta * force


def test_schedule_margin_over_its_box() -> None:
    """(8, R.2) The schedule's stated margin (its worst spectral radius over the densely sampled box, which covers
    every stiffness a bin serves) is < 1 for 1e3 <= k <= 1.78e5 with D = 0, 1, 2. For 3.16e5 <= k <= 1e6 the box's
    undamped corner (d = 0) reaches radius >= 0.999 for the chosen gains (outside the guaranteed region); over the
    damped walls (d = 50 only) the chosen gains stay below 1 up to 1e6 N/m with every delay."""
    import dataclasses

    from hybrid_follower.gain_schedule import ScheduleSpec, build_schedule, worst_radius

    p = robust_section()
    spec = ScheduleSpec(mobility=p['schedule_mobility'], damping=p['schedule_damping'])
    assert spec.stiffness_spread >= spec.bin_coverage
    table = build_schedule(spec)
    damped = dataclasses.replace(spec, damping_min=spec.damping)
    for delay in (0, 1, 2):
        for c, k in enumerate(table.stiffness):
            if not 0.99e3 <= k <= 1.01e6:
                continue
            gains = tuple(np.array([a[delay, c]]) for a in (table.kfp, table.kfd, table.kfi))
            if k <= 1.8e5:
                assert table.radius[delay, c] < 1.0, (delay, k)
            assert worst_radius(damped, float(k), delay, *gains, dense=True)[0] < 1.0, (delay, k)
            centre = force_axis_integral_matrix(spec.mobility, *(g[0] for g in gains), k, spec.damping, T, delay)
            assert st.spectral_radius(centre) <= table.radius[delay, c] + 1e-12
        stiff = (table.stiffness >= 3e5) & (table.stiffness <= 1.01e6)
        assert table.radius[delay, stiff].max() > 0.999, delay  # the undamped stiff corner: not guaranteed


def test_force_integral_removes_a_constant_disturbance() -> None:
    """(8, R.3) Table A.3 gains with K_fi = 5 1/s at k = 1e4: with a constant disturbance acceleration r the loop
    without the integral settles r / (w K_fp) above F_d; with the integral (augmented matrix Schur) it settles at
    F_d, more slowly (larger spectral radius)."""
    w, k, d, fd, r, kfi = 0.1763, 1e4, WALL_D, 10.0, 0.75, 5.0
    _, gamma = st.plant_discretisation(w, k, d, T)
    plain = st.force_axis_discrete_matrix(w, KFP, KFD, k, d, T)
    augmented = force_axis_integral_matrix(w, KFP, KFD, kfi, k, d, T)
    assert st.spectral_radius(plain) < st.spectral_radius(augmented) < 1.0
    drive = gamma * (w * KFP * fd + r)
    x = np.zeros(2)
    z = np.zeros(3)
    for _ in range(3000):
        x = plain @ x + drive
        z = augmented @ z + np.concatenate([drive, [T * fd]])
    assert k * x[0] + d * x[1] - fd == pytest.approx(r / (w * KFP), rel=1e-9)
    assert k * z[0] + d * z[1] == pytest.approx(fd, abs=1e-9)


def test_rotation_error_angle_rate() -> None:
    """(8, R.6) For R_e = R_l R^T = exp(θ [u]x) along smooth random paths, θ̇ = u^T (ω_l - ω) (finite differences,
    world-frame ω), the identity behind V = ½ |ω_e|² + ½ K_pp θ² and V̇ = -K_pd |ω_e|²."""
    import pinocchio as pin

    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(20):
        a_l, a, w_l, w = (rng.standard_normal(3) for _ in range(4))
        a_l *= 0.8
        a *= 0.8

        def error_angle(t: float, a_l=a_l, a=a, w_l=w_l, w=w) -> np.ndarray:
            r_l, r = pin.exp3(w_l * t) @ pin.exp3(a_l), pin.exp3(w * t) @ pin.exp3(a)
            return pin.log3(r_l @ r.T)  # θ u of R_e, world-frame angular velocities w_l, w

        log = error_angle(0.0)
        theta = float(np.linalg.norm(log))
        if not 0.1 < theta < math.pi - 0.1:
            continue
        rate = (np.linalg.norm(error_angle(h)) - np.linalg.norm(error_angle(-h))) / (2 * h)
        assert rate == pytest.approx(float(log / theta @ (w_l - w)), abs=1e-6)
