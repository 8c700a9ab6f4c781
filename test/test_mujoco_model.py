"""Pinocchio's model of a URDF against MuJoCo's model of the same text (:mod:`arm_sim.mujoco_model`).

For the thesis arm (exported to URDF), UR5 and Panda (fingers locked), at random states within the joint limits:
mass matrix (``mj_fullM`` vs ``crba``), bias forces (``qfrc_bias`` vs ``nonLinearEffects``), forward dynamics
(``qacc`` under ``qfrc_applied = τ`` vs ``aba``) and the tool and sensor frame placements (MuJoCo sites vs
pinocchio frames).

Tolerance: both sides run exact recursive rigid-body algorithms on the same inertias, so they differ by round-off
only (measured ~1e-14 relative; MuJoCo stores each inertia in principal axes, an eigen-decomposition at compile
time, pinocchio the full tensor). :data:`REL_TOL` = 1e-9 of the quantity's magnitude leaves room for the condition
number of M in q̈ = M⁻¹(τ - b) and still catches any modelling difference (a wrong inertia or axis is >= 1e-6).
"""

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from arm_sim.mujoco_config import MujocoConfig
from arm_sim.mujoco_model import build_model
from mujoco_robots import ROBOTS, robot

N_STATES = 20
REL_TOL = 1e-9
"""Relative tolerance of the dynamics cross-check (module docstring)."""
POSE_TOL = 1e-12
"""Frame placements [m, and rotation-matrix entries]: forward kinematics of the same origins, round-off only."""


def mujoco_terms(r, built, data, q, qd, tau):
    """M, bias, q̈ and the tool/sensor site poses from MuJoCo, in the order of ``r.arm.joint_names``."""
    data.qpos[built.qpos_index] = q
    data.qvel[built.dof_index] = qd
    data.qfrc_applied[:] = 0.0
    data.qfrc_applied[built.dof_index] = tau
    mujoco.mj_forward(built.model, data)
    full = np.zeros((built.model.nv, built.model.nv))
    mujoco.mj_fullM(built.model, data, full)
    v = built.dof_index
    poses = {
        name: (data.site_xmat[site].reshape(3, 3).copy(), data.site_xpos[site].copy())
        for name, site in (('tool', built.tool_site), ('sensor', built.sensor_site))
    }
    return full[np.ix_(v, v)], data.qfrc_bias[v].copy(), data.qacc[v].copy(), poses


def pinocchio_terms(r, pdata, q, qd, tau):
    model = r.model
    mass = pin.crba(model, pdata, q)
    mass = np.triu(mass) + np.triu(mass, 1).T  # crba fills the upper triangle
    bias = pin.nonLinearEffects(model, pdata, q, qd).copy()
    qdd = pin.aba(model, pdata, q, qd, tau).copy()
    pin.framesForwardKinematics(model, pdata, q)
    poses = {
        name: (pdata.oMf[fid].rotation.copy(), pdata.oMf[fid].translation.copy())
        for name, fid in (('tool', r.tool_frame), ('sensor', r.sensor_frame))
    }
    return mass, bias, qdd, poses


def cross_check(name, locked_value=0.0, seed=0):
    """Worst (absolute, relative) difference per quantity over N_STATES random states."""
    r = robot(name, locked_value)
    built = build_model(r.arm, None, MujocoConfig())
    data, pdata = mujoco.MjData(built.model), r.model.createData()
    rng = np.random.default_rng(seed)
    worst = {}
    for _ in range(N_STATES):
        q, qd, tau = r.sample(rng)
        mj, pn = mujoco_terms(r, built, data, q, qd, tau), pinocchio_terms(r, pdata, q, qd, tau)
        pairs = {'mass_matrix': (mj[0], pn[0]), 'bias': (mj[1], pn[1]), 'forward_dynamics': (mj[2], pn[2])}
        for frame in ('tool', 'sensor'):
            pairs[f'{frame}_rotation'] = (mj[3][frame][0], pn[3][frame][0])
            pairs[f'{frame}_position'] = (mj[3][frame][1], pn[3][frame][1])
        for key, (a, b) in pairs.items():
            err = float(np.max(np.abs(a - b)))
            rel = err / max(float(np.max(np.abs(b))), 1e-300)
            old = worst.get(key, (0.0, 0.0))
            worst[key] = (max(old[0], err), max(old[1], rel))
    return worst, built


@pytest.mark.parametrize('name', ROBOTS)
def test_mujoco_and_pinocchio_models_of_the_same_urdf_agree(name):
    worst, built = cross_check(name)
    print(f'\n{name} (nv={built.model.nv}): ' + ', '.join(f'{k} {a:.1e}/{r:.1e}' for k, (a, r) in worst.items()))
    for key in ('mass_matrix', 'bias', 'forward_dynamics'):
        assert worst[key][1] <= REL_TOL, (name, key, worst[key])
    for key in ('tool_rotation', 'tool_position', 'sensor_rotation', 'sensor_position'):
        assert worst[key][0] <= POSE_TOL, (name, key, worst[key])


def test_joint_order_and_counts_follow_the_spec():
    for name, n in (('thesis', 6), ('ur5', 6), ('panda', 7)):
        r = robot(name)
        built = build_model(r.arm, None, MujocoConfig())
        assert built.model.nv == n and built.model.nq == n  # locked fingers are gone, no free joint
        for i, joint in enumerate(r.arm.joint_names):
            assert built.qpos_index[i] == built.model.jnt_qposadr[built.model.joint(joint).id]


def test_locked_joints_are_fixed_at_their_value():
    """Locking at a non-zero value moves the child body as pinocchio's buildReducedModel does (prismatic fingers,
    and a revolute wrist whose angle moves the tool frame), and the value matters (not a lock at 0 in disguise)."""
    for name, value in (('panda', 0.02), ('ur5_locked', 0.7)):
        worst, _ = cross_check(name, value)
        for key in ('mass_matrix', 'bias', 'forward_dynamics'):
            assert worst[key][1] <= REL_TOL, (name, key, worst[key])
        for key in ('tool_rotation', 'tool_position'):
            assert worst[key][0] <= POSE_TOL, (name, key, worst[key])
    q = np.array([0.1, -0.5, 0.2, -2.0, 0.3, 1.8, 0.5])
    masses = []
    for value in (0.0, 0.02):
        r = robot('panda', value)
        built = build_model(r.arm, None, MujocoConfig())
        data = mujoco.MjData(built.model)
        masses.append(mujoco_terms(r, built, data, q, np.zeros(7), np.zeros(7))[0])
    assert np.max(np.abs(masses[1] - masses[0])) > 1e3 * REL_TOL * np.max(np.abs(masses[0]))


def test_joint_dynamics_of_the_urdf_are_zeroed_unless_kept():
    r = robot('panda')  # its URDF has <dynamics damping="0.003"> on the arm, 0.3 on the fingers
    zeroed = build_model(r.arm, None, MujocoConfig()).model
    kept = build_model(r.arm, None, MujocoConfig(keep_joint_dynamics=True)).model
    assert not zeroed.dof_damping.any() and not zeroed.dof_frictionloss.any() and not zeroed.dof_armature.any()
    assert np.allclose(kept.dof_damping, 0.003)


def test_ranges_come_from_the_given_limits_only():
    r = robot('ur5')
    assert not build_model(r.arm, None, MujocoConfig()).model.jnt_limited.any()  # the URDF's ranges are not used
    limited = build_model(r.with_limits(), None, MujocoConfig()).model
    assert limited.jnt_limited.all()
    idx = [limited.joint(j).id for j in r.arm.joint_names]
    assert np.array_equal(limited.jnt_range[idx], np.c_[r.limits.lower, r.limits.upper])
