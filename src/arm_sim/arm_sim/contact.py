"""The wall and its contact physics (DESIGN section 6).

Sign convention (used everywhere in this project): F is the wrench the end-effector applies *to*
the environment, in the world frame (the thesis's F in 2.3). Pressing on the wall y = 0.8 from
the robot side gives F_y > 0. The plant applies it as M q̈ + C q̇ + g + J^T F = τ.

Models, acting along the wall normal at the flange origin (the thesis's end-effector point):

* ``repulsive`` (thesis, from Spong): F = η (1/ρ - 1/ρ0) / ρ² for ρ <= ρ0, else 0, where ρ is the
  distance from the flange to the wall plane. Below ``rho_min`` the field is continued by its
  tangent (value and slope at rho_min), so ρ -> 0 and penetration give large but finite forces.
* ``spring_damper``: F = max(0, k δ + d δ̇) on penetration δ > 0 (a unilateral Kelvin-Voigt wall).

Optional tangential Coulomb friction μ F_n opposes the sliding velocity, regularised by tanh(v/v_eps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybrid_common.config import (
    ConfigError,
    as_float,
    as_mapping,
    as_positive,
    as_vector,
    check_keys,
    choice,
)

CONTACT_MODELS = ('repulsive', 'spring_damper')


@dataclass(frozen=True)
class WallConfig:
    """A plane {x : n·x = offset}; the robot lives on the side n·x < offset."""

    normal: np.ndarray  # unit normal pointing from the robot into the wall
    offset: float  # wall position along the normal [m]
    model: str
    eta: float = 2.0e-3  # repulsive gain [N m^3] (config/scenarios/_common.yaml explains the choice)
    rho0: float = 0.05  # repulsive distance of influence [m]
    rho_min: float = 1e-3  # below this the repulsive field is continued linearly [m]
    stiffness: float = 1e4  # spring_damper k [N/m]
    damping: float = 50.0  # spring_damper d [N s/m]
    friction: float = 0.0  # Coulomb coefficient μ (0: frictionless, as the thesis)
    friction_velocity: float = 1e-3  # tanh regularisation speed [m/s]

    def __post_init__(self) -> None:
        if self.model not in CONTACT_MODELS:
            raise ConfigError(f'wall.model: expected one of {list(CONTACT_MODELS)}, got {self.model!r}')
        if not 0 < self.rho_min < self.rho0:
            raise ConfigError(f'wall.repulsive.rho_min: expected 0 < rho_min < rho0 = {self.rho0}, got {self.rho_min}')

    @classmethod
    def from_dict(cls, data: object, key: str = 'wall') -> WallConfig:
        data = as_mapping(data, key)
        check_keys(data, key, {'normal', 'position', 'model'}, {'repulsive', 'spring_damper', 'friction', 'note'})
        normal = np.array(as_vector(data['normal'], f'{key}.normal', 3))
        norm = np.linalg.norm(normal)
        if norm < 1e-9:
            raise ConfigError(f'{key}.normal: expected a non-zero vector')
        normal /= norm
        normal.setflags(write=False)
        model = choice(data['model'], f'{key}.model', CONTACT_MODELS)
        kwargs: dict[str, float] = {}
        rep = as_mapping(data.get('repulsive', {}), f'{key}.repulsive')
        check_keys(rep, f'{key}.repulsive', set(), {'eta', 'rho0', 'rho_min', 'note'})
        for name in ('eta', 'rho0', 'rho_min'):
            if name in rep:
                kwargs[name] = as_positive(rep[name], f'{key}.repulsive.{name}')
        sd = as_mapping(data.get('spring_damper', {}), f'{key}.spring_damper')
        check_keys(sd, f'{key}.spring_damper', set(), {'stiffness', 'damping'})
        if 'stiffness' in sd:
            kwargs['stiffness'] = as_positive(sd['stiffness'], f'{key}.spring_damper.stiffness')
        if 'damping' in sd:
            kwargs['damping'] = as_positive(sd['damping'], f'{key}.spring_damper.damping', allow_zero=True)
        if 'friction' in data:
            kwargs['friction'] = as_positive(data['friction'], f'{key}.friction', allow_zero=True)
        return cls(normal, as_float(data['position'], f'{key}.position'), model, **kwargs)


def repulsive_force(rho: float, eta: float, rho0: float, rho_min: float) -> float:
    """Spong's repulsive field magnitude, tangent-continued below rho_min (finite for all ρ)."""
    if rho >= rho0:
        return 0.0
    if rho >= rho_min:
        return eta * (1.0 / rho - 1.0 / rho0) / (rho * rho)
    f_min = eta * (1.0 / rho_min - 1.0 / rho0) / rho_min**2
    slope = eta * (3.0 / rho_min**4 - 2.0 / (rho0 * rho_min**3))  # -dF/dρ at rho_min, > 0
    return f_min + slope * (rho_min - rho)


def repulsive_stiffness(rho: float, eta: float, rho0: float, rho_min: float) -> float:
    """Local stiffness -dF/dρ of the repulsive field (for the stability analysis)."""
    if rho >= rho0:
        return 0.0
    r = max(rho, rho_min)
    return eta * (3.0 / r**4 - 2.0 / (rho0 * r**3))


def repulsive_distance_for_force(force: float, eta: float, rho0: float) -> float:
    """ρ at which the repulsive field gives ``force`` (bisection; F is monotone on (0, ρ0])."""
    if force <= 0:
        return rho0
    lo, hi = 1e-9, rho0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if eta * (1.0 / mid - 1.0 / rho0) / mid**2 > force:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


class Wall:
    """Evaluates the contact wrench for a flange point state."""

    def __init__(self, config: WallConfig) -> None:
        self.config = config
        self._n = np.asarray(config.normal, dtype=float)
        axis = np.flatnonzero(self._n)
        aligned = len(axis) == 1 and abs(float(self._n[axis[0]])) == 1.0
        self.axis: int | None = int(axis[0]) if aligned else None
        """The world axis the normal lies along (``normal`` = ±e_axis), else None. Then n·x is ±x[axis]
        exactly (the other products are zeros), whatever order a dot product sums in."""
        self.sign = float(self._n[axis[0]]) if aligned else 1.0
        """n[axis] (±1) when :attr:`axis` is set."""
        self.needs_velocity = config.model == 'spring_damper' or config.friction > 0.0
        """The force depends on the flange velocity (damping, friction), not only on its position."""

    def penetration(self, position: np.ndarray) -> float:
        """δ = n·p - offset (> 0 inside the wall); the repulsive model's ρ is -δ."""
        return float(self._n @ position) - self.config.offset

    def normal_force(self, position: np.ndarray, velocity: np.ndarray) -> float:
        c = self.config
        delta = self.penetration(position)
        if c.model == 'repulsive':
            return repulsive_force(-delta, c.eta, c.rho0, c.rho_min)
        if delta <= 0.0:
            return 0.0
        return max(0.0, c.stiffness * delta + c.damping * float(self._n @ velocity))

    def in_range(self, position: np.ndarray) -> bool:
        """Cheap test: can this point feel any force?"""
        delta = self.penetration(position)
        return -delta < self.config.rho0 if self.config.model == 'repulsive' else delta > 0.0

    def wrench(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """F (6): force applied by the flange to the wall, world frame, zero moment about the flange."""
        fn = self.normal_force(position, velocity)
        if fn == 0.0:
            return np.zeros(6)
        return self.wrench_of(fn, velocity)

    def normal_force_in_range(self, position: np.ndarray, velocity: np.ndarray | None) -> float:
        """:meth:`normal_force` where :meth:`in_range` holds, else 0 (a NaN position too, as ``in_range`` says):
        the plant's per-stage query, the penetration computed once (n·p as ±p[axis] for an axis-aligned
        wall: the same value). ``velocity`` may be None unless :attr:`needs_velocity`."""
        c = self.config
        axis = self.axis
        n_p = self.sign * float(position[axis]) if axis is not None else float(self._n @ position)
        delta = n_p - c.offset  # penetration
        if c.model == 'repulsive':
            if not -delta < c.rho0:
                return 0.0
            return repulsive_force(-delta, c.eta, c.rho0, c.rho_min)
        if not delta > 0.0:
            return 0.0
        assert velocity is not None  # needs_velocity
        n_v = self.sign * float(velocity[axis]) if axis is not None else float(self._n @ velocity)
        return max(0.0, c.stiffness * delta + c.damping * n_v)

    def wrench_of(self, fn: float, velocity: np.ndarray | None) -> np.ndarray:
        """The wrench of normal force ``fn`` (> 0) and, with μ > 0, the tangential Coulomb friction
        (``velocity`` may be None without friction)."""
        out = np.zeros(6)
        out[:3] = fn * self._n
        mu = self.config.friction
        if mu > 0.0:
            assert velocity is not None  # needs_velocity
            v_t = velocity - (self._n @ velocity) * self._n
            speed = float(np.linalg.norm(v_t))
            if speed > 0.0:
                # Friction on the robot opposes sliding; the force *applied to the wall* is along v_t.
                out[:3] += mu * fn * math.tanh(speed / self.config.friction_velocity) * v_t / speed
        return out


def world_to_sensor(wrench_world: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Applied-to-environment wrench (world) -> wrench on the sensor in the sensor frame."""
    return -np.concatenate([rotation.T @ wrench_world[:3], rotation.T @ wrench_world[3:]])


def sensor_to_world(wrench_sensor: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_sensor`: the thesis's F in the world frame."""
    return -np.concatenate([rotation @ wrench_sensor[:3], rotation @ wrench_sensor[3:]])
