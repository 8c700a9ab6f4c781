"""The mobility w = n^T W n (4.17) along the wall normal, at a scenario's contact configuration or along
its leader reference. Needs the robot model (pinocchio); everything else in the tool is pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from hybrid_analysis.stability.model import check_positive
from hybrid_analysis.stability.wall import DEFAULT_FORCE, ContactSpec


def mobility_along_normal(model: Any, q: np.ndarray, axis: int | Sequence[float] = 1) -> float:
    """w = n^T W n with W = J_a M^-1 J^T (4.17) at configuration q.

    ``axis`` is a task-axis index (0..5; 1 = y, the thesis's wall normal) or a unit 3-vector for a
    general wall normal (then w = n^T J_v M^-1 J_v^T n, J_v the linear rows). ``model`` is an
    :class:`arm_sim.model.ArmModel`.
    """
    from arm_sim.task_space import mobility_tensor, task_state

    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f'q: expected 6 finite joint angles, got {q}')
    data = model.new_data()
    zero = np.zeros(6)
    terms = model.terms(data, q, zero)
    if isinstance(axis, (int, np.integer)) and not isinstance(axis, bool):
        if not 0 <= axis < 6:
            raise ValueError(f'axis: expected a task-axis index 0..5, got {axis}')
        st = task_state(terms, zero)
        w_mat = mobility_tensor(st.analytical_jacobian, terms.mass_matrix, terms.jacobian)
        return float(w_mat[axis, axis])
    n = np.asarray(axis, dtype=float)
    if n.shape != (3,) or not np.isclose(np.linalg.norm(n), 1.0):
        raise ValueError(f'axis: expected a task-axis index or a unit 3-vector, got {axis!r}')
    jv = terms.jacobian[:3]
    return float(n @ jv @ np.linalg.solve(terms.mass_matrix, jv.T) @ n)


def contact_configuration(
    scenario: Any, contact: ContactSpec | None = None, operating_force: float = DEFAULT_FORCE
) -> tuple[np.ndarray, np.ndarray, int]:
    """(q, pose, axis): IK of the leader's reference pose at t = 0, moved along the wall normal to the
    equilibrium of the linearised wall at the operating force (δ* = F/k, or ρ* in front for repulsive).

    The wall normal must be a world axis (the thesis's y); ``axis`` is its task index.
    """
    from arm_sim.ik import solve_ik
    from arm_sim.model import ArmModel

    normal = np.asarray(scenario.wall.normal, dtype=float)
    axis = int(np.argmax(np.abs(normal)))
    if not np.isclose(abs(normal[axis]), 1.0):
        raise ValueError(f'scenario {scenario.name}: the wall normal {normal.tolist()} is not a world axis')
    contact = contact or ContactSpec()
    _, _, delta_star = contact.linearise(operating_force)
    pose, _, _ = scenario.leader.trajectory.sample(0.0)
    pose = np.array(pose, dtype=float)
    pose[axis] = scenario.wall.offset * normal[axis] + delta_star * normal[axis]
    model = ArmModel(scenario.robot)
    q = solve_ik(model, pose, scenario.leader.initial_guess)
    return q, pose, axis


def scenario_mobility(
    name: str, contact: ContactSpec | None = None, operating_force: float = DEFAULT_FORCE
) -> tuple[float, np.ndarray, np.ndarray]:
    """(w, q, pose) at the contact configuration of a scenario (see :func:`contact_configuration`)."""
    from arm_sim.model import ArmModel
    from hybrid_bringup.scenario import load_scenario

    scenario = load_scenario(name)
    q, pose, axis = contact_configuration(scenario, contact, operating_force)
    return mobility_along_normal(ArmModel(scenario.robot), q, axis), q, pose


def mobility_along_trajectory(
    name: str,
    duration: float | None = None,
    samples: int = 200,
    contact: ContactSpec | None = None,
    operating_force: float = DEFAULT_FORCE,
) -> dict[str, np.ndarray]:
    """w(t) along a scenario's leader reference, each pose moved to the contact equilibrium along
    the normal and solved by IK (warm-started), plus ẇ by central differences.

    ``duration`` defaults to one period of a circle (2π/ω) or 1 s for a constant reference.
    """
    from arm_sim.ik import solve_ik
    from arm_sim.model import ArmModel
    from hybrid_bringup.scenario import load_scenario

    if samples < 3:
        raise ValueError(f'samples: expected >= 3, got {samples}')
    scenario = load_scenario(name)
    traj = scenario.leader.trajectory
    if duration is None:
        omega = getattr(traj, 'angular_velocity', 0.0)
        duration = 2 * math.pi / abs(omega) if omega else 1.0
    duration = check_positive(duration, 'duration')
    q, _, axis = contact_configuration(scenario, contact, operating_force)
    model = ArmModel(scenario.robot)
    contact = contact or ContactSpec()
    _, _, delta_star = contact.linearise(operating_force)
    normal = np.asarray(scenario.wall.normal, dtype=float)
    t = np.linspace(0.0, duration, samples)
    w = np.empty(samples)
    for i, ti in enumerate(t):
        pose = np.array(traj.sample(float(ti))[0], dtype=float)
        pose[axis] = (scenario.wall.offset + delta_star) * normal[axis]
        q = solve_ik(model, pose, q)
        w[i] = mobility_along_normal(model, q, axis)
    return {'t': t, 'w': w, 'wdot': np.gradient(w, t)}
