"""Damped least-squares inverse kinematics: place the arm at a task pose X = [p; Θ]."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from arm_sim.euler import rotation_zyx
from arm_sim.model import ArmModel


class UnreachablePoseError(ValueError):
    """IK did not converge: the task pose is out of reach from the given initial guess."""


def solve_ik(
    model: ArmModel,
    pose: np.ndarray,
    initial_guess: np.ndarray,
    *,
    damping: float = 1e-4,
    tolerance: float = 1e-10,
    max_iterations: int = 500,
    max_step: float = 0.2,
) -> np.ndarray:
    """q with flange pose = ``pose`` (position error and rotation log below ``tolerance``).

    Levenberg-Marquardt steps q += J^T (J J^T + λ I)^-1 e on e = [p_d - p; log3(R_d R^T)]
    (world-frame rotation error, so J is the world-frame geometric Jacobian).
    Raises :class:`UnreachablePoseError` naming the residual if it does not converge.
    """
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f'IK target must be 6 finite numbers [x, y, z, phi, theta, psi], got {pose}')
    data = model.new_data()
    p_des, r_des = pose[:3], rotation_zyx(pose[3:])
    q = np.array(initial_guess, dtype=float)
    err = np.full(6, np.inf)
    for _ in range(max_iterations):
        rot, pos = model.flange_pose(data, q)
        err = np.concatenate([p_des - pos, pin.log3(r_des @ rot.T)])
        if np.linalg.norm(err) < tolerance:
            return q
        jac = model.jacobian(data, q)
        dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
        step = np.max(np.abs(dq))
        if step > max_step:
            dq *= max_step / step
        q = q + dq
    raise UnreachablePoseError(
        f'task pose {np.round(pose, 4).tolist()} unreachable from initial guess {np.round(initial_guess, 3).tolist()}: '
        f'IK residual {np.linalg.norm(err):.3e} after {max_iterations} iterations'
    )
