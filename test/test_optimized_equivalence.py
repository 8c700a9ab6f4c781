"""The fast kernel (HybridController, LeaderObserver) against the readable thesis law of 4.29-4.32.

:mod:`hybrid_follower.thesis_law` forms every matrix the thesis writes (W = J_a M^-1 J^T with a dense
solve, J_a = diag(I, B^-1) J, C q̇ + g + M J_a^-1 (...) with the damped pseudo-inverse, the leader's
Ẍ_l = J_a q̈_l + J̇_a q̇_l from a full model pass), so it shares none of the shortcuts of the production
code (M^-1 through pinocchio's Cholesky factor without forming W, M y + C q̇ + g as one RNEA pass, one
reused LLT for the damped inverse, scalar Euler algebra, the leader's single forward-kinematics
pass); its building blocks (B^-1, J_a, J̇_a q̇, W) are checked against finite differences in
test_model.py. Tolerance: 1e-12 rad on joint positions and 1e-9 N on the contact force over 3 s,
i.e. round-off only (measured: <= 6e-15 rad, <= 6e-12 N on circle_step, const_sine, position_exact,
position_wall_farther).
"""

from dataclasses import replace

import numpy as np
import pytest
from arm_sim.model import ArmModel
from hybrid_bringup.headless import TIMESERIES_COLUMNS, HeadlessSimulation
from hybrid_bringup.scenario import load_scenario
from hybrid_follower.hybrid import HybridController, LeaderObserver
from hybrid_follower.thesis_law import ThesisLaw, ThesisLeaderObserver

COL = {n: i for i, n in enumerate(TIMESERIES_COLUMNS)}


@pytest.mark.parametrize('name', ['circle_step', 'position_wall_farther'])
def test_optimised_loop_equals_reference_loop(name):
    """Hybrid law (force axis in contact) and pure position mode (F ignored) over 3 s."""
    sc = load_scenario(name).with_duration(3.0)
    fast = HeadlessSimulation(sc).run()
    ref_sim = HeadlessSimulation(sc)
    ref_sim.controller = ThesisLaw(ref_sim.model, sc.follower.control)
    ref_sim.observer = ThesisLeaderObserver(ref_sim.model)
    ref = ref_sim.run()
    q = slice(COL['q1'], COL['q1'] + 6)
    assert np.max(np.abs(fast[:, q] - ref[:, q])) < 1e-12
    f = COL['fy']
    assert np.max(np.abs(fast[:, f])) > 1.0  # the comparison includes contact
    assert np.max(np.abs(fast[:, f] - ref[:, f])) < 1e-9  # N; the stiff contact amplifies round-off


def test_one_step_every_output_matches_reference_with_world_frame_wrench():
    sc = load_scenario('circle_step')
    model = ArmModel(sc.robot)
    rng = np.random.default_rng(3)
    q, qd = np.array([0.3, -1.2, 1.4, 0.2, 0.9, -0.4]), rng.normal(0, 0.5, 6)
    ql, qdl, qddl = q + 0.02, rng.normal(0, 0.5, 6), rng.normal(0, 2.0, 6)
    leader, leader_ref = LeaderObserver(model).motion(ql, qdl, qddl), ThesisLeaderObserver(model).motion(ql, qdl, qddl)
    for a, b in zip(
        (leader.pose, leader.velocity, leader.acceleration),
        (leader_ref.pose, leader_ref.velocity, leader_ref.acceleration),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    wrench, f_d = rng.normal(0, 5.0, 6), np.array([0.0, -10.0, 0.0, 0.0, 0.0, 0.0])
    out = HybridController(model, sc.follower.control).compute(q, qd, leader, wrench, f_d, wrench_frame='world')
    ref = ThesisLaw(model, sc.follower.control).compute(q, qd, leader, wrench, f_d, wrench_frame='world')
    for name in ('torque', 'pose', 'velocity', 'pose_error', 'velocity_error', 'force_error', 'u', 'force'):
        np.testing.assert_allclose(getattr(out, name), getattr(ref, name), rtol=1e-11, atol=1e-11, err_msg=name)


@pytest.mark.parametrize(
    'controller, wrench_frame, damping',
    [('hybrid_thesis', 'sensor', 1e-6), ('position', 'world', 1e-6), ('hybrid_thesis', 'world', 0.0)],
)
def test_one_step_every_output_matches_the_thesis_law(controller, wrench_frame, damping):
    """The sensor-frame wrench, pure position mode (F not fed forward) and the undamped J_a^-1."""
    sc = load_scenario('circle_step')
    config = replace(sc.follower.control, controller=controller, jacobian_damping=damping)
    model = ArmModel(sc.robot)
    rng = np.random.default_rng(4)
    q, qd = np.array([0.3, -1.2, 1.4, 0.2, 0.9, -0.4]), rng.normal(0, 0.5, 6)
    leader = ThesisLeaderObserver(model).motion(q + 0.02, rng.normal(0, 0.5, 6), rng.normal(0, 2.0, 6))
    wrench, f_d = rng.normal(0, 5.0, 6), np.array([0.0, -10.0, 0.0, 0.0, 0.0, 0.0])
    out = HybridController(model, config).compute(q, qd, leader, wrench, f_d, wrench_frame=wrench_frame)
    ref = ThesisLaw(model, config).compute(q, qd, leader, wrench, f_d, wrench_frame=wrench_frame)
    for name in ('torque', 'pose', 'velocity', 'pose_error', 'velocity_error', 'force_error', 'u', 'force'):
        np.testing.assert_allclose(getattr(out, name), getattr(ref, name), rtol=1e-11, atol=1e-11, err_msg=name)
    # the force measurement moves τ only through the force law and J^T F, which position mode drops
    other = ThesisLaw(model, config).compute(q, qd, leader, 2.0 * wrench, f_d, wrench_frame=wrench_frame)
    assert np.array_equal(other.torque, ref.torque) == (controller == 'position')
