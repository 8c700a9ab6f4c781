"""A wrist force/torque sensor on the follower's flange, as a real one reports.

The contact model gives F, the wrench the flange applies to the wall (world frame, about the
flange origin). A real sensor measures the wrench the environment exerts *on the sensor*,
expressed in the sensor frame (= the flange frame for the thesis arm): w_s = -[R^T f; R^T m]. The
controller converts back with :func:`sensor_to_world` (F = -[R f_s; R m_s]). A URDF arm may name a
sensor frame offset from the tool point (``robot.sensor_frame``): the reading is then about the sensor
origin, in the sensor frame (:meth:`arm_sim.model.ArmModel.tool_wrench_in_sensor_frame`).

On the MuJoCo plant the raw reading is MuJoCo's own force/torque sensor (the plant node publishes it);
:meth:`ForceTorqueSensor.condition` applies the same noise, bias and filter to it.

Options (all off by default, for thesis reproduction): Gaussian noise σ per axis, a constant bias
and a first-order low-pass filter with cut-off f_c (discretised exactly for the sample period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from arm_sim.contact import Wall, WallConfig
from arm_sim.contact import sensor_to_world as sensor_to_world  # re-exported: the sensor's frame conventions
from arm_sim.contact import world_to_sensor as world_to_sensor
from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotDescription
from arm_sim.world import load_world
from hybrid_common.config import ConfigError, as_int, as_mapping, as_positive, as_vector, check_keys
from hybrid_common.validation import SENSOR_FRAME_ID


@dataclass(frozen=True)
class SensorConfig:
    frame_id: str = SENSOR_FRAME_ID
    noise_std: np.ndarray = field(default_factory=lambda: np.zeros(6))  # [N, N, N, N m, N m, N m]
    bias: np.ndarray = field(default_factory=lambda: np.zeros(6))
    cutoff_hz: float = 0.0  # 0: no filter
    seed: int = 0

    @classmethod
    def from_dict(cls, data: object, key: str = 'sensor') -> SensorConfig:
        data = as_mapping(data, key)
        check_keys(data, key, set(), {'frame_id', 'noise_std', 'bias', 'cutoff_hz', 'seed'})
        frame_id = data.get('frame_id', SENSOR_FRAME_ID)
        if not isinstance(frame_id, str) or not frame_id:
            raise ConfigError(f'{key}.frame_id: expected a non-empty string, got {frame_id!r}')
        return cls(
            frame_id,
            as_vector(data.get('noise_std', [0.0] * 6), f'{key}.noise_std', 6, positive=True, allow_zero=True),
            as_vector(data.get('bias', [0.0] * 6), f'{key}.bias', 6),
            as_positive(data.get('cutoff_hz', 0.0), f'{key}.cutoff_hz', allow_zero=True),
            as_int(data.get('seed', 0), f'{key}.seed', 0),
        )


class ForceTorqueSensor:
    """Samples the follower's contact wrench at the flange, in the sensor frame."""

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

    def measure(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The 6-vector [force; torque] the sensor reports for this state."""
        p, v = self.model.flange_point_state(self.data, q, qd)
        rotation = self.data.oMf[self.model.flange_frame_id].rotation
        wrench = self.model.tool_wrench_in_sensor_frame(world_to_sensor(self.wall.wrench(p, v), rotation))
        return self.condition(wrench)

    def condition(self, wrench: np.ndarray) -> np.ndarray:
        """Noise, bias and low-pass filter (the configured options) applied to a raw sensor-frame reading."""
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
