"""A wrist force/torque sensor on the follower's flange, as a real one reports.

The contact model gives F, the wrench the flange applies to the wall (world frame, about the
flange origin). A real sensor measures the wrench the environment exerts *on the sensor*,
expressed in the sensor frame (= the flange frame for the thesis arm): w_s = -[R^T f; R^T m]. The
controller converts back with :func:`sensor_to_world` (F = -[R f_s; R m_s]). A URDF arm may name a
sensor frame offset from the tool point (``robot.sensor_frame``): the reading is then about the sensor
origin, in the sensor frame (:meth:`arm_sim.model.ArmModel.tool_wrench_in_sensor_frame`).

On the MuJoCo plant the raw reading is MuJoCo's own force/torque sensor (the plant node publishes it);
:meth:`ForceTorqueSensor.condition` applies the same noise, bias and filter to it.

Options (all off by default, for thesis reproduction), applied in this order:

* ``tool``: a tool of mass m with its centre of mass c in the sensor frame (:mod:`arm_sim.payload`); its
  static weight [R_s^T m g; c x R_s^T m g] adds to the contact reading (inertial forces of the tool are not
  modelled: exact at rest). The plant carries the tool too (:func:`arm_sim.payload.payload_model`).
* ``noise_std``: Gaussian noise σ per axis;
* ``bias``: a constant offset, in the sensor frame (added to the sensor-frame reading, [N, N, N, N m, N m, N m]);
* ``cutoff_hz``: a first-order low-pass filter with cut-off f_c (discretised exactly for the sample period);
* ``delay_steps``: n, transport delay: the reading returned at step k is the conditioned reading of step
  k - n (zeros before n readings exist); :attr:`ForceTorqueSensor.reading_age_s` = n T is its age and
  :attr:`ForceTorqueSensor.measured_at` the stamp it was taken with.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.contact import Wall, WallConfig
from arm_sim.contact import sensor_to_world as sensor_to_world  # re-exported: the sensor's frame conventions
from arm_sim.contact import world_to_sensor as world_to_sensor
from arm_sim.model import ArmModel
from arm_sim.payload import ToolConfig, tool_gravity_wrench
from arm_sim.robot_config import RobotDescription
from arm_sim.world import load_world
from hybrid_common.config import ConfigError, as_int, as_mapping, as_positive, as_vector, check_keys
from hybrid_common.validation import SENSOR_FRAME_ID

MAX_DELAY_STEPS = 50
"""The largest ``sensor.delay_steps``: half a second at 100 Hz, far beyond any stable force loop."""


@dataclass(frozen=True)
class SensorConfig:
    """The ``sensor`` section (module docstring: the options and their order)."""

    frame_id: str = SENSOR_FRAME_ID
    noise_std: np.ndarray = field(default_factory=lambda: np.zeros(6))  # [N, N, N, N m, N m, N m]
    bias: np.ndarray = field(default_factory=lambda: np.zeros(6))  # sensor frame [N, N, N, N m, N m, N m]
    cutoff_hz: float = 0.0  # 0: no filter
    seed: int = 0
    delay_steps: int = 0  # n: the reading of step k - n is returned at step k
    tool: ToolConfig | None = None  # None: no tool on the sensor

    def __post_init__(self) -> None:
        if isinstance(self.delay_steps, bool) or not 0 <= self.delay_steps <= MAX_DELAY_STEPS:
            raise ConfigError(f'sensor.delay_steps: expected an integer 0..{MAX_DELAY_STEPS}, got {self.delay_steps!r}')

    @classmethod
    def from_dict(cls, data: object, key: str = 'sensor') -> SensorConfig:
        """The validated ``sensor`` mapping (an error names the dotted key)."""
        data = as_mapping(data, key)
        check_keys(data, key, set(), {'frame_id', 'noise_std', 'bias', 'cutoff_hz', 'seed', 'delay_steps', 'tool'})
        frame_id = data.get('frame_id', SENSOR_FRAME_ID)
        if not isinstance(frame_id, str) or not frame_id:
            raise ConfigError(f'{key}.frame_id: expected a non-empty string, got {frame_id!r}')
        return cls(
            frame_id,
            as_vector(data.get('noise_std', [0.0] * 6), f'{key}.noise_std', 6, positive=True, allow_zero=True),
            as_vector(data.get('bias', [0.0] * 6), f'{key}.bias', 6),
            as_positive(data.get('cutoff_hz', 0.0), f'{key}.cutoff_hz', allow_zero=True),
            as_int(data.get('seed', 0), f'{key}.seed', 0),
            as_int(data.get('delay_steps', 0), f'{key}.delay_steps', 0),  # range: __post_init__
            ToolConfig.from_dict(data.get('tool'), f'{key}.tool'),
        )


class DelayLine:
    """A transport delay of ``steps`` pushes: push k returns the value (and stamp) pushed at k - steps, zeros
    (and None) while fewer than ``steps`` + 1 values were pushed. ``steps`` = 0 returns the pushed value itself."""

    def __init__(self, steps: int, size: int = 6) -> None:
        self.steps = steps
        self._size = size
        self._queue: deque[tuple[np.ndarray, Any]] = deque()

    def push(self, value: np.ndarray, stamp: Any = None) -> tuple[np.ndarray, Any]:
        """Enter ``value`` taken at ``stamp``; the delayed value and its stamp."""
        if self.steps == 0:
            return value, stamp
        self._queue.append((value, stamp))
        if len(self._queue) > self.steps:
            return self._queue.popleft()
        return np.zeros(self._size), None


class ForceTorqueSensor:
    """Samples the follower's contact wrench at the flange, in the sensor frame.

    One call of :meth:`measure` or :meth:`condition` per control step: the noise, the filter and the delay
    line advance once per call. ``model`` is the arm *without* the tool (only its kinematics are used)."""

    def __init__(
        self, model: ArmModel, wall: Wall, config: SensorConfig = SensorConfig(), sample_period: float = 0.01
    ) -> None:
        self.model = model
        self.data = model.new_data()
        self.wall = wall
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self._alpha = 1.0 if config.cutoff_hz <= 0 else 1.0 - math.exp(-2 * math.pi * config.cutoff_hz * sample_period)
        self._filtered: np.ndarray | None = None
        self._delay = DelayLine(config.delay_steps)
        self._gravity = np.asarray(model.config.gravity, dtype=float)
        self.reading_age_s = config.delay_steps * sample_period
        """n T: how old every returned reading is (the transport delay), [s]."""
        self.measured_at: Any = None
        """The stamp given with the reading last returned (None while the delay line still returns zeros)."""

    def measure(self, q: np.ndarray, qd: np.ndarray, stamp: Any = None) -> np.ndarray:
        """The 6-vector [force; torque] the sensor reports for this state (``stamp``: when it was taken,
        given back as :attr:`measured_at` when the reading comes out of the delay line)."""
        p, v = self.model.flange_point_state(self.data, q, qd)
        rotation = self.data.oMf[self.model.flange_frame_id].rotation
        wrench = self.model.tool_wrench_in_sensor_frame(world_to_sensor(self.wall.wrench(p, v), rotation))
        tool = self.config.tool
        if tool is not None:
            sensor_rotation = self.model.frame_pose(self.data, self.model.sensor_frame_id).rotation
            wrench = wrench + tool_gravity_wrench(tool, self._gravity, sensor_rotation)
        return self.condition(wrench, stamp)

    def condition(self, wrench: np.ndarray, stamp: Any = None) -> np.ndarray:
        """Noise, bias, low-pass filter and delay (the configured options) applied to a raw sensor-frame
        reading taken at ``stamp``."""
        out, self.measured_at = self._delay.push(self._conditioned(wrench), stamp)
        return out

    def _conditioned(self, wrench: np.ndarray) -> np.ndarray:
        c = self.config
        if c.noise_std.any():
            wrench = wrench + self._rng.normal(0.0, 1.0, 6) * c.noise_std
        wrench = wrench + c.bias
        if self._alpha < 1.0:
            prev = wrench if self._filtered is None else self._filtered
            self._filtered = prev + self._alpha * (wrench - prev)
            wrench = self._filtered.copy()
        return wrench


@dataclass(frozen=True)
class SensorSetup:
    """What the sensor node reads from a scenario file: the arm, the wall, the period, the options, the plant
    engine (``mujoco``: the plant reads the wrench itself)."""

    robot: RobotDescription
    wall: WallConfig
    control_period: float
    sensor: SensorConfig
    plant_engine: str = 'builtin'


def load_sensor_setup(name_or_path: str | Path) -> SensorSetup:
    """The sensor's part of a scenario file (no dependency on the controller packages)."""
    world, source = load_world(name_or_path)
    try:
        sensor = SensorConfig.from_dict(source.get('sensor', {}))
    except ConfigError as exc:
        raise ConfigError(f'{Path(str(name_or_path)).name}: {exc}') from None
    return SensorSetup(world.robot, world.wall, world.control_period, sensor, world.plant.engine)
