"""The joint-space safe hold shared by the follower's fault handling and the plant's command watchdog.

    τ_hold = M(q) (k_p (q_ref - q) - k_d q̇) + C(q, q̇) q̇ + g(q)       (RNEA with q̈ = k_p e - k_d q̇)

Computed-torque joint PD: gravity and Coriolis compensation plus a mass-scaled spring-damper that
pulls the arm to ``q_ref`` (``stiffness`` k_p = 0: pure damping). It needs no Jacobian inverse and
no Euler angles, so it is defined at every configuration, including kinematic and representation
singularities. The mass scaling makes each joint a unit-mass oscillator q̈ = -k_p e - k_d q̇, which
the 100 Hz zero-order-hold loop keeps stable for k_d T < 2 and k_p T² < 1 (defaults: k_d = 20 /s,
k_p = 100 /s², critically damped). A contact force is not compensated: the wall pushes the arm
away from it (the safe direction).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from arm_sim.model import ArmModel

DEFAULT_STIFFNESS = 100.0
"""k_p of the joint hold [1/s²] (the plant watchdog's and the follower's ``hold_stiffness``): each joint
a unit-mass spring of ω_n = 10 rad/s; k_p T² = 0.01 < 1 at the 10 ms period."""
DEFAULT_DAMPING = 20.0
"""k_d of the joint hold [1/s] (``hold_damping``): 2 √k_p, critically damped with :data:`DEFAULT_STIFFNESS`;
k_d T = 0.2 < 2 at the 10 ms period."""


def joint_hold_torque(
    model: ArmModel,
    data: pin.Data,
    q: np.ndarray,
    qd: np.ndarray,
    q_ref: np.ndarray | None = None,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
) -> np.ndarray:
    """τ_hold (see the module docstring); ``q_ref`` None = hold where it is (pure damping)."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    error = np.zeros_like(q) if q_ref is None else np.asarray(q_ref, dtype=float) - q
    return model.inverse_dynamics(data, q, qd, stiffness * error - damping * qd)
