"""Joint limits of an arm (position, velocity, torque), as a URDF states them, and how a plant enforces them.

Pure numpy, no rclpy. The thesis arm has none (every bound infinite, the plant unchanged); a URDF
robot's ``<limit lower upper velocity effort>`` fill them (:meth:`arm_sim.model.ArmModel.from_urdf`).

Enforcement by the plants (:class:`arm_sim.plant.ArmPlant`, :class:`arm_sim.mujoco_plant.MujocoPlant`):

* torque: the commanded τ is clipped to ±effort before it is held (a drive's current limit);
* velocity: after each integration step |q̇_i| is clipped to the velocity limit (a drive's speed limit);
* position: a joint that passed a bound is put back on it and its velocity into the bound is zeroed
  (a hard, inelastic end stop; MuJoCo's own plant uses its soft joint-range constraint instead).

Every enforcement is counted per kind in :class:`LimitCounts` (steps on which it acted).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LIMIT_KINDS = ('position', 'velocity', 'torque')
"""The kinds of joint limit, in the order of :class:`LimitCounts` and of the diagnostics keys."""


@dataclass(frozen=True)
class JointLimits:
    """Bounds per joint: lower ≤ q ≤ upper [rad or m], |q̇| ≤ velocity, |τ| ≤ effort (inf = none)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.lower)
        for name in ('lower', 'upper', 'velocity', 'effort'):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,):
                raise ValueError(f'joint limits: {name} must have {n} entries, got shape {value.shape}')
            if np.isnan(value).any():
                raise ValueError(f'joint limits: {name} has NaN entries')
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if (self.lower > self.upper).any():
            bad = int(np.argmax(self.lower > self.upper))
            raise ValueError(f'joint limits: joint {bad + 1} has lower {self.lower[bad]} > upper {self.upper[bad]}')
        if (self.velocity <= 0).any() or (self.effort <= 0).any():
            raise ValueError('joint limits: velocity and effort limits must be positive')

    @classmethod
    def unlimited(cls, n: int, effort: np.ndarray | None = None) -> JointLimits:
        """No bound on anything (the thesis arm); ``effort`` optional torque limits."""
        inf = np.full(n, np.inf)
        return cls(-inf, inf.copy(), inf.copy(), inf.copy() if effort is None else np.asarray(effort, dtype=float))

    @property
    def n_joints(self) -> int:
        return len(self.lower)

    @property
    def has_position(self) -> bool:
        return bool(np.isfinite(self.lower).any() or np.isfinite(self.upper).any())

    @property
    def has_velocity(self) -> bool:
        return bool(np.isfinite(self.velocity).any())

    @property
    def has_effort(self) -> bool:
        return bool(np.isfinite(self.effort).any())

    def torque_limits(self) -> np.ndarray | None:
        """±effort for :func:`arm_sim.plant.saturate`, or None when no joint has one."""
        return self.effort if self.has_effort else None

    def contains(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """Whether every joint lies within [lower + margin, upper - margin]."""
        return bool(((q >= self.lower + margin) & (q <= self.upper - margin)).all())


@dataclass
class LimitCounts:
    """Steps on which a plant enforced each kind of limit (see the module docstring)."""

    position: int = 0
    velocity: int = 0
    torque: int = 0
    joints: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict[str, int]:
        return {kind: getattr(self, kind) for kind in LIMIT_KINDS}


def enforce_state_limits(
    limits: JointLimits, q: np.ndarray, qd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """(q, q̇, position_hit, velocity_hit) after the end stops and speed limits of the module docstring.

    Returns the inputs themselves (no copy) when nothing is violated, the usual case.
    """
    velocity_hit = bool((np.abs(qd) > limits.velocity).any())
    if velocity_hit:
        qd = np.clip(qd, -limits.velocity, limits.velocity)
    below, above = q < limits.lower, q > limits.upper
    position_hit = bool(below.any() or above.any())
    if position_hit:
        q = np.clip(q, limits.lower, limits.upper)
        qd = qd.copy()
        qd[below & (qd < 0)] = 0.0
        qd[above & (qd > 0)] = 0.0
    return q, qd, position_hit, velocity_hit
