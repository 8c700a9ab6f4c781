"""What ``hybrid_robust`` estimates about the contact: in/out of contact, stiffness, force delay, sensor tare.

Pure numpy (no rclpy); each class is one extension's state, reset by the law's ``reset()``.

* :class:`ContactDetector` (R.1): in contact when the normal force exceeds ``f_on``, out of contact after it
  stayed below ``f_off`` < ``f_on`` for ``loss_time`` (hysteresis and debounce: a stiff wall's bounce
  lasts less than one period).
* :class:`ForceRamp` (R.1): the force reference F_ref moves toward F_d at most ``rate`` N/s, starting from the
  force measured at contact: the ramp-in after contact, and every F_d step becomes a ramp.
* :class:`StiffnessEstimator` (R.2): recursive least squares with forgetting λ on F_n = k y + d ẏ + c
  (θ = [k, d, c], φ = [y, ẏ, 1], y and ẏ taken D̂ periods before the force sample, to match its age);
  the covariance is bounded (trace ≤ ``p_max``) so it cannot wind up while nothing excites it.
* :class:`DelayEstimator` (R.2): D̂ = round(max age over the last ``window`` ages / T).
* :class:`SensorTare` (R.5): the tool's static weight [R_s^T m g; c × R_s^T m g] removed from the reading
  (the convention of :func:`arm_sim.payload.tool_gravity_wrench`), then the bias b, the mean of the
  compensated reading over ``window`` samples taken in free space before contact, and σ̂ its standard
  deviation (the law raises its contact thresholds to 5 σ̂ / 3 σ̂: noise alone must not mean contact).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class ContactDetector:
    """Hysteresis contact detection on the normal force (R.1)."""

    def __init__(self, f_on: float, f_off: float, loss_time: float, period: float) -> None:
        if not 0.0 <= f_off < f_on:
            raise ValueError(f'contact detection: expected 0 <= f_off < f_on, got f_off={f_off}, f_on={f_on}')
        self.f_on, self.f_off = f_on, f_off
        self.loss_steps = max(1, int(round(loss_time / period)))
        self.in_contact = False
        self.ever = False
        self._below = 0

    def reset(self) -> None:
        self.in_contact, self.ever, self._below = False, False, 0

    def update(self, force_normal: float) -> bool:
        """Advance with the normal force |F_n| of this sample; True while in contact."""
        f = abs(force_normal)
        if not self.in_contact:
            if f > self.f_on:
                self.in_contact, self.ever, self._below = True, True, 0
        elif f < self.f_off:
            self._below += 1
            if self._below >= self.loss_steps:
                self.in_contact = False
        else:
            self._below = 0
        return self.in_contact


class ForceRamp:
    """F_ref_{k+1} = F_ref_k + clip(F_d - F_ref_k, ±rate T) (R.1)."""

    def __init__(self, rate: float, period: float) -> None:
        self.step = rate * period
        self.value = 0.0

    def start(self, value: float) -> None:
        self.value = float(value)

    def update(self, target: float) -> float:
        self.value += min(max(target - self.value, -self.step), self.step)
        return self.value


class StiffnessEstimator:
    """RLS with forgetting on F_n = k y + d ẏ + c (R.2)."""

    def __init__(self, prior: float, forgetting: float, p0: float, p_max: float) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f'stiffness estimator: forgetting factor must be in (0, 1], got {forgetting}')
        self.prior, self.forgetting, self.p0, self.p_max = prior, forgetting, p0, p_max
        self.reset()

    def reset(self) -> None:
        self.theta = np.array([self.prior, 0.0, 0.0])
        self.cov = np.diag([self.p0, self.p0, self.p0])
        self._scale = np.array([1.0, 1.0, 1.0])
        self.samples = 0

    def start(self, y: float, force: float) -> None:
        """Contact began at position ``y`` with force ``force``: c = F - k y for the current k."""
        self.theta[2] = force - self.theta[0] * y

    @property
    def stiffness(self) -> float:
        return float(self.theta[0])

    def update(self, y: float, yd: float, force: float) -> float:
        """One RLS step with the regressor [y, ẏ, 1] and the measured normal force; returns k̂."""
        phi = np.array([y, yd, 1.0])
        p_phi = self.cov @ phi
        gain = p_phi / (self.forgetting + phi @ p_phi)
        self.theta = self.theta + gain * (force - phi @ self.theta)
        self.cov = (self.cov - np.outer(gain, p_phi)) / self.forgetting
        trace = float(np.trace(self.cov))
        if trace > self.p_max:
            self.cov *= self.p_max / trace
        self.samples += 1
        return self.stiffness


class DelayEstimator:
    """D̂ from the readings' ages (``observe(age_s)`` once per step)."""

    def __init__(self, period: float, window: int, initial: int = 0) -> None:
        self.period, self.initial = period, initial
        self._ages: deque[float] = deque(maxlen=max(1, window))

    def reset(self) -> None:
        self._ages.clear()

    def observe(self, age_s: float) -> None:
        if not (math.isfinite(age_s) and age_s >= 0.0):
            raise ValueError(f'observe_wrench_age: expected a finite age >= 0 s, got {age_s!r}')
        self._ages.append(float(age_s))

    @property
    def steps(self) -> int:
        """D̂ [periods]: the initial value until an age was observed."""
        if not self._ages:
            return self.initial
        return int(round(max(self._ages) / self.period))


class SensorTare:
    """Tool gravity compensation and free-space bias estimate of the wrist reading (R.5), sensor frame."""

    def __init__(
        self, mass: float, center_of_mass: np.ndarray, gravity: np.ndarray, window: int, max_force: float = math.inf
    ) -> None:
        if not max_force > 0.0:
            raise ValueError(f'sensor tare: tare_max_force_N must be > 0, got {max_force}')
        self.mass = float(mass)
        self.max_force = float(max_force)
        self.center_of_mass = np.asarray(center_of_mass, dtype=float)
        self.gravity = np.asarray(gravity, dtype=float)
        self.window = int(window)
        self.reset()

    def reset(self) -> None:
        self.bias = np.zeros(6)
        self.noise = np.zeros(6)
        self._sum = np.zeros(6)
        self._sum_sq = np.zeros(6)
        self._count = 0
        self.refused = 0  # readings not averaged in: compensated |f| > max_force (contact, or a wrong tool)
        self._closed = False

    @property
    def tared(self) -> bool:
        """True once the bias window is complete or was closed by a refused reading (always with a zero window)."""
        return self._closed or self._count >= self.window

    def tool_wrench(self, sensor_rotation: np.ndarray) -> np.ndarray:
        """[R_s^T m g; c × R_s^T m g]: the tool's weight as the sensor reads it."""
        f = sensor_rotation.T @ (self.mass * self.gravity)
        return np.concatenate([f, np.cross(self.center_of_mass, f)])

    def compensate(self, reading: np.ndarray, sensor_rotation: np.ndarray, free_space: bool) -> np.ndarray:
        """The reading without the tool's weight and the bias; in free space before the window is full
        the sample enters the bias mean. A sample whose compensated force exceeds ``max_force`` is not free space
        (contact, or the tool's configuration is wrong): it is refused (counted in ``refused``) and ends the window,
        the bias staying the mean of the samples before it (zero if none)."""
        out = reading - self.tool_wrench(sensor_rotation) if self.mass > 0.0 else np.array(reading, dtype=float)
        if not self.tared and free_space and float(np.linalg.norm(out[:3])) > self.max_force:
            self.refused += 1
            self._closed = True
        elif not self.tared and free_space:
            self._sum += out
            self._sum_sq += out * out
            self._count += 1
            self.bias = self._sum / self._count
            self.noise = np.sqrt(np.maximum(0.0, self._sum_sq / self._count - self.bias * self.bias))
        return out - self.bias

    def hold_torque(self, jacobian: np.ndarray, sensor_rotation: np.ndarray, offset_world: np.ndarray) -> np.ndarray:
        """τ holding the tool against gravity: -J^T [m g; r × m g], r = the COM from the flange origin (world).
        ``offset_world`` is the sensor origin from the flange origin (world)."""
        weight = self.mass * self.gravity
        r = offset_world + sensor_rotation @ self.center_of_mass
        return -(jacobian.T @ np.concatenate([weight, np.cross(r, weight)]))
