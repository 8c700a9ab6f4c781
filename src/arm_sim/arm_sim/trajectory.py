"""Desired task-space trajectories X_d(t) (thesis 5.2 and 5.6-5.8): what the leader tracks.

Pure math in arm_sim (not hybrid_leader) because the simulated world needs them too: the leader
arm starts on its trajectory (pose and velocity at t = 0)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from hybrid_common.config import ConfigError, as_float, as_mapping, as_vector, check_keys, choice

TRAJECTORY_TYPES = ('constant', 'circle', 'line')
_AXES = {'x': 0, 'y': 1, 'z': 2}


class Trajectory(Protocol):
    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X_d, Ẋ_d, Ẍ_d) at time t."""


@dataclass(frozen=True)
class ConstantPose:
    """A constant reference, e.g. X_l = [0, 0.8, 1, 0, 0, -π] (5.2)."""

    pose: np.ndarray

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.pose), np.zeros(6), np.zeros(6)


@dataclass(frozen=True)
class Circle:
    """A circle in the plane of two world axes at constant orientation (5.6-5.8).

    X = centre + r [cos(ωt + φ0) e_a + sin(ωt + φ0) e_b], Θ = orientation.
    """

    center: np.ndarray
    radius: float
    angular_velocity: float
    orientation: np.ndarray
    axes: tuple[int, int] = (0, 2)
    phase: float = 0.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b = self.axes
        arg = self.angular_velocity * t + self.phase
        c, s = math.cos(arg), math.sin(arg)
        r, w = self.radius, self.angular_velocity
        pose, vel, acc = np.zeros(6), np.zeros(6), np.zeros(6)
        pose[:3] = self.center
        pose[3:] = self.orientation
        pose[a] += r * c
        pose[b] += r * s
        vel[a], vel[b] = -r * w * s, r * w * c
        acc[a], acc[b] = -r * w * w * c, -r * w * w * s
        return pose, vel, acc


@dataclass(frozen=True)
class Line:
    """A straight stroke back and forth at constant orientation (a wiping or sanding pass).

    X = centre + A sin(ωt + φ0) d, Θ = orientation; d is a unit direction, A the half stroke [m].
    """

    center: np.ndarray
    direction: np.ndarray
    amplitude: float
    angular_velocity: float
    orientation: np.ndarray
    phase: float = 0.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = self.angular_velocity * t + self.phase
        a, w = self.amplitude, self.angular_velocity
        pose, vel, acc = np.zeros(6), np.zeros(6), np.zeros(6)
        pose[:3] = self.center + a * math.sin(arg) * self.direction
        pose[3:] = self.orientation
        vel[:3] = a * w * math.cos(arg) * self.direction
        acc[:3] = -a * w * w * math.sin(arg) * self.direction
        return pose, vel, acc


def _line_from_dict(data: Mapping[str, Any], key: str) -> Line:
    check_keys(data, key, {'type', 'center', 'direction', 'amplitude', 'angular_velocity', 'orientation'}, {'phase'})
    direction = np.array(as_vector(data['direction'], f'{key}.direction', 3))
    norm = float(np.linalg.norm(direction))
    if norm < 1e-9:
        raise ConfigError(f'{key}.direction: expected a non-zero vector')
    amplitude = as_float(data['amplitude'], f'{key}.amplitude')
    if amplitude <= 0:
        raise ConfigError(f'{key}.amplitude: expected a positive number (half the stroke, m), got {amplitude}')
    return Line(
        as_vector(data['center'], f'{key}.center', 3),
        direction / norm,
        amplitude,
        as_float(data['angular_velocity'], f'{key}.angular_velocity'),
        as_vector(data['orientation'], f'{key}.orientation', 3),
        as_float(data.get('phase', 0.0), f'{key}.phase'),
    )


def trajectory_from_dict(data: object, key: str) -> ConstantPose | Circle | Line:
    data = as_mapping(data, key)
    kind = choice(data.get('type'), f'{key}.type', TRAJECTORY_TYPES)
    if kind == 'constant':
        check_keys(data, key, {'type', 'pose'})
        return ConstantPose(as_vector(data['pose'], f'{key}.pose', 6))
    if kind == 'line':
        return _line_from_dict(data, key)
    check_keys(data, key, {'type', 'center', 'radius', 'angular_velocity', 'orientation'}, {'plane', 'phase'})
    plane = data.get('plane', 'xz')
    if not isinstance(plane, str) or len(plane) != 2 or plane[0] == plane[1] or any(c not in _AXES for c in plane):
        raise ConfigError(f"{key}.plane: expected two distinct axes of 'xyz' such as 'xz', got {plane!r}")
    radius = as_float(data['radius'], f'{key}.radius')
    if radius <= 0:
        raise ConfigError(f'{key}.radius: expected a positive number, got {radius}')
    return Circle(
        as_vector(data['center'], f'{key}.center', 3),
        radius,
        as_float(data['angular_velocity'], f'{key}.angular_velocity'),
        as_vector(data['orientation'], f'{key}.orientation', 3),
        (_AXES[plane[0]], _AXES[plane[1]]),
        as_float(data.get('phase', 0.0), f'{key}.phase'),
    )
