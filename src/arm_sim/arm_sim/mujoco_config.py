"""``plant.mujoco``: the MuJoCo plant's time step, integrator and tool/wall contact parameters.

Parsed strictly (every error a ConfigError naming the dotted key); used by :mod:`arm_sim.mujoco_model` (the build)
and :mod:`arm_sim.mujoco_plant` (the plant, and the equivalent stiffness and damping of the contact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys, choice

INTEGRATORS = {
    'Euler': mujoco.mjtIntegrator.mjINT_EULER,
    'RK4': mujoco.mjtIntegrator.mjINT_RK4,
    'implicit': mujoco.mjtIntegrator.mjINT_IMPLICIT,
    'implicitfast': mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
"""``plant.mujoco.integrator``: MuJoCo's integrators by their MJCF names."""
CONES = {'pyramidal': mujoco.mjtCone.mjCONE_PYRAMIDAL, 'elliptic': mujoco.mjtCone.mjCONE_ELLIPTIC}
"""``plant.mujoco.cone``: MuJoCo's friction cones by their MJCF names."""
DEFAULT_SOLREF = (0.02, 1.0)
"""MuJoCo's default contact ``solref`` (time constant 0.02 s, damping ratio 1): the MJCF reference's value."""
DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
"""MuJoCo's default ``solimp`` (d0, d_width, width [m], midpoint, power): the MJCF reference's value."""
MUJOCO_KEYS = {'timestep', 'integrator', 'solref', 'solimp', 'friction', 'tool_radius', 'cone', 'keep_joint_dynamics'}
"""The keys of ``plant.mujoco`` (all optional)."""


@dataclass(frozen=True)
class MujocoConfig:
    """``plant.mujoco``: MuJoCo's step, integrator and the tool/wall contact (see the module docstring).

    ``cone`` is ``elliptic`` by default (MuJoCo's default is pyramidal) because with a pyramidal cone MuJoCo scales
    the regulariser of the normal direction with μ² (``mj_makeImpedance``), so the normal stiffness of the wall would
    depend on the friction coefficient; with the elliptic cone it is that of a frictionless contact.
    """

    timestep: float = 1e-3  # one MuJoCo physics step [s]; a control period is round(T / timestep) of them
    integrator: str = 'implicitfast'
    solref: tuple[float, float] = DEFAULT_SOLREF  # (timeconst, dampratio) or direct (-stiffness, -damping)
    solimp: tuple[float, float, float, float, float] = DEFAULT_SOLIMP
    friction: float = 0.0  # sliding μ of the tool/wall contact; 0: frictionless (condim 1), else condim 3
    tool_radius: float = 0.005  # radius of the tool sphere [m]
    cone: str = 'elliptic'
    keep_joint_dynamics: bool = False  # keep the URDF's joint damping/friction (default: zeroed, as pinocchio)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'solref', tuple(float(v) for v in self.solref))
        object.__setattr__(self, 'solimp', tuple(float(v) for v in self.solimp))
        check_mujoco_values(self.__dict__, 'plant.mujoco')

    @classmethod
    def from_dict(cls, data: object, key: str = 'plant.mujoco') -> MujocoConfig:
        """Parse ``plant.mujoco`` (every key optional); errors name the dotted key."""
        data = as_mapping(data, key)
        check_keys(data, key, set(), MUJOCO_KEYS)
        d = cls()
        kwargs: dict[str, Any] = {}
        if 'timestep' in data:
            kwargs['timestep'] = as_positive(data['timestep'], f'{key}.timestep')
        if 'integrator' in data:
            kwargs['integrator'] = choice(data['integrator'], f'{key}.integrator', tuple(INTEGRATORS))
        if 'cone' in data:
            kwargs['cone'] = choice(data['cone'], f'{key}.cone', tuple(CONES))
        if 'solref' in data:
            kwargs['solref'] = tuple(float(v) for v in as_vector(data['solref'], f'{key}.solref', 2))
        if 'solimp' in data:
            kwargs['solimp'] = tuple(float(v) for v in as_vector(data['solimp'], f'{key}.solimp', 5))
        if 'friction' in data:
            kwargs['friction'] = as_positive(data['friction'], f'{key}.friction', allow_zero=True)
        if 'tool_radius' in data:
            kwargs['tool_radius'] = as_positive(data['tool_radius'], f'{key}.tool_radius')
        if 'keep_joint_dynamics' in data:
            kwargs['keep_joint_dynamics'] = data['keep_joint_dynamics']
        values = {**d.__dict__, **kwargs}
        check_mujoco_values(values, key)
        return cls(**values)


def check_mujoco_values(values: dict[str, Any], key: str) -> None:
    """Raise ConfigError naming ``key.<field>`` for the first invalid :class:`MujocoConfig` field."""
    timestep, friction, radius = values['timestep'], values['friction'], values['tool_radius']
    if not (isinstance(timestep, (int, float)) and math.isfinite(timestep) and timestep > 0):
        raise ConfigError(f'{key}.timestep: expected a positive number, got {timestep!r}')
    if values['integrator'] not in INTEGRATORS:
        raise ConfigError(f'{key}.integrator: expected one of {list(INTEGRATORS)}, got {values["integrator"]!r}')
    if values['cone'] not in CONES:
        raise ConfigError(f'{key}.cone: expected one of {list(CONES)}, got {values["cone"]!r}')
    ref = tuple(values['solref'])
    if len(ref) != 2 or not all(math.isfinite(v) and v != 0 for v in ref) or (ref[0] > 0) != (ref[1] > 0):
        raise ConfigError(
            f'{key}.solref: expected (timeconst, dampratio) > 0 or direct (-stiffness, -damping) < 0, got {list(ref)}'
        )
    imp = tuple(values['solimp'])
    if len(imp) != 5 or not all(math.isfinite(v) for v in imp):
        raise ConfigError(f'{key}.solimp: expected 5 numbers (d0, d_width, width, midpoint, power), got {list(imp)}')
    if not (0 < imp[0] < 1 and 0 < imp[1] < 1 and imp[2] >= 0 and 0 < imp[3] < 1 and imp[4] >= 1):
        raise ConfigError(
            f'{key}.solimp: expected 0 < d0, d_width < 1, width >= 0, 0 < midpoint < 1, power >= 1, got {list(imp)}'
        )
    if not (math.isfinite(friction) and friction >= 0):
        raise ConfigError(f'{key}.friction: expected a non-negative number, got {friction!r}')
    if not (math.isfinite(radius) and radius > 0):
        raise ConfigError(f'{key}.tool_radius: expected a positive number, got {radius!r}')
    if not isinstance(values['keep_joint_dynamics'], bool):
        raise ConfigError(f'{key}.keep_joint_dynamics: expected true or false, got {values["keep_joint_dynamics"]!r}')


DEFAULT_CONFIG = MujocoConfig()
"""``plant.mujoco`` with every key at its default."""
