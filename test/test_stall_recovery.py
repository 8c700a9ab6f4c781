"""What the controllers do after a stall, without ROS (docs/stalls.md): the leader's reference pauses for a
gap in its states (hybrid_leader.reference_clock), the follower blends back to the leader
(hybrid_follower.safety.Resynchronization). test_stalls.py checks both through the realtime graph."""

from __future__ import annotations

import numpy as np
import pytest
from arm_sim.hold import joint_hold_torque
from arm_sim.plant import saturate
from conftest import ROOT
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario
from hybrid_follower.hybrid import LeaderMotion, LeaderObserver
from hybrid_follower.safety import FLAG, MODE_HYBRID, MODE_SAFE, Resynchronization, SafeController, SafetyParams
from hybrid_leader.reference_clock import ReferenceClock

PERIOD = 0.01
COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}
SCENARIO = ROOT / 'config' / 'scenarios' / 'extra' / 'stall_contact.yaml'


def test_reference_clock_is_the_step_time_without_gaps_and_pauses_for_a_long_one():
    clock = ReferenceClock(PERIOD, 10)
    assert [clock.time(k) for k in range(5)] == [k * PERIOD for k in range(5)]
    assert clock.time(4 + 10) == 14 * PERIOD  # 10 periods on: a late state, not a hold
    assert clock.time(14 + 200) == 15 * PERIOD  # 200: X_d goes on from the step after the last one answered
    assert clock.time(215) == 16 * PERIOD and (clock.pauses, clock.paused_periods) == (1, 199)
    never = ReferenceClock(PERIOD, 0)
    assert [never.time(k) for k in (0, 300)] == [0.0, 300 * PERIOD]


@pytest.mark.parametrize('bad', [(0.0, 10), (PERIOD, -1), (PERIOD, 1.5), (PERIOD, True)])
def test_reference_clock_refuses_bad_arguments(bad):
    with pytest.raises(ValueError, match=r'^(period|pause_after_periods):'):
        ReferenceClock(*bad)


def leader_after_a_hold(pause: bool, hold_steps: int = 200, before: int = 150, after: int = 100) -> np.ndarray:
    """The leader plant and its tracking controller (stall_contact): ``before`` steps, the plant's own hold
    for ``hold_steps`` (no state answered), then ``after`` steps; the peak |q̇| before, |q̇| at the end of
    the hold, the peak |q̇| after."""
    sim = HeadlessSimulation(load_scenario(SCENARIO))
    plant, controller = sim.leader_plant, sim.leader_controller
    clock = ReferenceClock(PERIOD, 10 if pause else 0)
    peaks = np.zeros(3)
    for k in range(before):
        plant.step(saturate(controller.compute(clock.time(k), plant.q, plant.qd), sim.leader_limits)[0], PERIOD)
        peaks[0] = max(peaks[0], np.abs(plant.qd).max())
    q_hold = plant.q.copy()
    for _ in range(hold_steps):
        plant.step(joint_hold_torque(sim.leader_model, sim.leader_model.new_data(), plant.q, plant.qd, q_hold), PERIOD)
    peaks[1] = np.abs(plant.qd).max()  # at the end of the hold
    for k in range(before + hold_steps, before + hold_steps + after):
        plant.step(saturate(controller.compute(clock.time(k), plant.q, plant.qd), sim.leader_limits)[0], PERIOD)
        peaks[2] = max(peaks[2], np.abs(plant.qd).max())
    return peaks


def test_a_paused_reference_resumes_the_leader_as_it_moved_before_the_hold():
    """Paused: the leader moves on no faster than before its hold. Sampled at t_k: it is thrown at a
    pose 2 s further along the circle (the measured 47 rad/s of the CI run that diverged)."""
    paused, unpaused = leader_after_a_hold(True), leader_after_a_hold(False)
    assert paused[1] < 0.1 * paused[0]  # held
    assert paused[2] < 1.5 * paused[0], paused
    assert unpaused[2] > 5 * paused[2], (paused, unpaused)


def test_resynchronization_derivatives_are_those_of_its_pose_and_it_ends_on_the_leader():
    """Ẋ_r and Ẍ_r against central differences of X_r, for a leader on a parabola X_l = a + b t + c t²."""
    a, b, c = np.linspace(0.1, 0.6, 6), np.linspace(-0.3, 0.2, 6), np.linspace(0.5, -0.5, 6)
    start, steps, dt = np.zeros(6), 500, 1e-3
    blend = Resynchronization(start, steps, dt)
    refs = []
    for i in range(1, steps + 1):
        t = i * dt
        refs.append(blend.reference(LeaderMotion(a + b * t + c * t * t, b + 2 * c * t, 2 * c)))
    assert blend.done
    pose = np.array([r.pose for r in refs])
    velocity, acceleration = np.array([r.velocity for r in refs]), np.array([r.acceleration for r in refs])
    np.testing.assert_allclose((pose[2:] - pose[:-2]) / (2 * dt), velocity[1:-1], atol=2e-3 * np.abs(velocity).max())
    fd_acc = (pose[2:] - 2 * pose[1:-1] + pose[:-2]) / dt**2
    np.testing.assert_allclose(fd_acc, acceleration[1:-1], atol=2e-3 * np.abs(acceleration).max())
    t_end = steps * dt
    end = refs[-1]
    np.testing.assert_allclose(end.pose, a + b * t_end + c * t_end**2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(end.velocity, b + 2 * c * t_end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(end.acceleration, 2 * c, rtol=0, atol=1e-9)


@pytest.fixture(scope='module')
def contact_run():
    scenario = load_scenario(SCENARIO)
    return scenario, HeadlessSimulation(scenario).run(160)


def safe_controller(scenario, params=None):
    model = HeadlessSimulation(scenario).model
    observer = LeaderObserver(model, scenario.leader.transform, scenario.follower.control.min_cos_theta)
    limits = scenario.robot.torque_limits
    return SafeController(model, scenario.follower.control, observer, limits, params or SafetyParams(), PERIOD)


def replay(safe, scenario, ts, steps=None, leader_missing=range(0), leader_from=None):
    """SafeController.step on the headless run's states ``steps`` (default all; follower and wrench from the
    run); the leader is missing in ``leader_missing`` and taken from step ``leader_from(k)`` if given."""
    from arm_sim.contact import Wall
    from wall_sensor.sensor import ForceTorqueSensor

    model = safe.model
    sensor = ForceTorqueSensor(model, Wall(scenario.wall), scenario.sensor, PERIOD)
    outs = []
    for k in range(len(ts)) if steps is None else steps:
        j = k if leader_from is None else leader_from(k)
        leader = None if k in leader_missing else tuple(ts[j, COL[c] : COL[c] + 6] for c in ('ql1', 'qdl1', 'qddl1'))
        q, qd = ts[k, COL['q1'] : COL['q1'] + 6], ts[k, COL['qd1'] : COL['qd1'] + 6]
        f_d = scenario.follower.force_reference.wrench(k * PERIOD)
        outs.append(safe.step(q, qd, leader, sensor.measure(q, qd), f_d))
    return outs


def test_a_long_leader_hold_resynchronizes_for_resync_time_then_the_law_is_nominal_again(contact_run):
    scenario, ts = contact_run
    safe = safe_controller(scenario)
    outs = replay(safe, scenario, ts, leader_missing=range(60, 75))  # 15 steps > resync_after_periods
    blended = [o for o in outs[75:] if o.flags & FLAG['resync']]
    assert len(blended) == 50 and all(o.mode == MODE_SAFE and not o.nominal for o in blended)  # 0.5 s
    assert outs[75 + 50].mode == MODE_HYBRID and outs[75 + 50].nominal and safe.resyncs == 1
    short = safe_controller(scenario)
    outs = replay(short, scenario, ts, leader_missing=range(60, 70))  # 10: a hiccup, no blend
    assert short.resyncs == 0 and not any(o.flags & FLAG['resync'] for o in outs)


def test_after_a_gap_the_blend_starts_at_the_last_synchronized_pose_not_at_the_leader(contact_run):
    """The leader 1 s ahead after step 80 (as if the follower had stalled): with the blend the pose error
    of the first step after it is the one before the gap; without, the law sees the whole 1 s of motion."""
    scenario, ts = contact_run
    ahead = lambda k: k if k < 80 else min(k + 60, len(ts) - 1)  # noqa: E731
    errors = {}
    for name, params in (('blend', SafetyParams()), ('none', SafetyParams(resync_time_s=0.0))):
        safe = safe_controller(scenario, params)
        outs = replay(safe, scenario, ts, range(80), leader_from=ahead)
        safe.resynchronize()  # what the node does on a gap in its steps
        out = replay(safe, scenario, ts, range(80, 81), leader_from=ahead)[0]
        errors[name] = (np.linalg.norm(outs[-1].pose_error[:3]), np.linalg.norm(out.pose_error[:3]))
    before, after = errors['blend']
    assert abs(after - before) < 0.01 * errors['none'][1] + 1e-4, errors
    assert errors['none'][1] > 10 * max(before, 1e-4), errors
