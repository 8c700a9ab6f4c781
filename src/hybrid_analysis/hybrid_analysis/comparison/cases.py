"""The comparison's cases (nominal scenarios and perturbations of the default scenario, described in the
command line's help, :mod:`hybrid_analysis.comparison.cli`) and the laws compared.

A case is a scenario plus an edit of its merged source (wall, sensor, leader) and, for the
perturbations the node graph cannot express, headless-only changes (model masses, estimated q̈).
Every spring-damper wall has the shipped damping (``DEFAULT_DAMPING``); the wall-position and friction
cases also the shipped stiffness (``DEFAULT_STIFFNESS``, config/scenarios/_common.yaml).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import Any

from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotConfig
from hybrid_bringup.scenario import Scenario, load_scenario, scenario_from_dict

from hybrid_analysis.stability.wall import DEFAULT_DAMPING, DEFAULT_STIFFNESS

CONTROLLER_ORDER = ('hybrid_thesis', 'raibert_craig', 'yoshikawa', 'parallel', 'impedance', 'admittance', 'position')
"""The laws compared, in the order of the report's columns (``follower.controller`` names)."""

LPF_HZ = 20.0
"""Cut-off of the sensor low-pass in the filtered-noise cases and the margin table's low-pass row [Hz]."""

NOISE_SEED = 7
"""Seed of the sensor noise in the F/T-noise cases (the same noise for every law)."""

QUICK_CASES = ('circle_step', 'wall_far_5mm')
"""The cases of ``--quick`` (the tests' smoke run)."""

QUICK_DURATION_S = 8.0
"""Duration of every ``--quick`` run [s]."""


def _set(source: dict[str, Any], dotted: str, value: Any) -> None:
    node = source
    *path, last = dotted.split('.')
    for key in path:
        node = node.setdefault(key, {})
    node[last] = value


def _spring_damper(k: float) -> Callable[[dict[str, Any]], None]:
    def apply(src: dict[str, Any]) -> None:
        _set(src, 'wall.model', 'spring_damper')
        _set(src, 'wall.spring_damper', {'stiffness': k, 'damping': DEFAULT_DAMPING})

    return apply


def _wall_shift(delta: float | None = None, percent: float | None = None) -> Callable[[dict[str, Any]], None]:
    def apply(src: dict[str, Any]) -> None:
        _spring_damper(DEFAULT_STIFFNESS)(src)
        y = float(src['wall']['position'])
        if percent is not None:
            _set(src, 'wall.position', y * (1 + percent / 100.0))
        elif delta is not None:
            _set(src, 'wall.position', y + delta)
        else:
            raise ValueError('_wall_shift: give delta [m] or percent')

    return apply


def _noise(sigma: float, lpf: bool) -> Callable[[dict[str, Any]], None]:
    def apply(src: dict[str, Any]) -> None:
        _set(src, 'sensor.noise_std', [sigma, sigma, sigma, 0.0, 0.0, 0.0])
        _set(src, 'sensor.cutoff_hz', LPF_HZ if lpf else 0.0)
        _set(src, 'sensor.seed', NOISE_SEED)

    return apply


def _friction(mu: float) -> Callable[[dict[str, Any]], None]:
    def apply(src: dict[str, Any]) -> None:
        _spring_damper(DEFAULT_STIFFNESS)(src)
        _set(src, 'wall.friction', mu)

    return apply


def _leader_lag(factor: float) -> Callable[[dict[str, Any]], None]:
    def apply(src: dict[str, Any]) -> None:
        gains = src['leader']['gains']
        gains['K_p'] = [float(v) / factor for v in gains['K_p']]
        gains['K_d'] = [float(v) / factor for v in gains['K_d']]

    return apply


@dataclasses.dataclass(frozen=True)
class Case:
    """One column of perturbation: a scenario, an edit of its source and the headless-only changes."""

    name: str
    family: str
    label: str
    scenario: str = 'circle_step'
    modify: Callable[[dict[str, Any]], None] | None = None
    mass_scale: float = 1.0  # controller model's link masses / plant's
    leader_acceleration: str = 'measured'
    leader_model_scale: float = 1.0  # the leader's own controller model masses / its plant's

    @property
    def headless_only(self) -> bool:
        """True for the perturbations the node graph cannot express (model mismatch, estimated q̈)."""
        return self.mass_scale != 1.0 or self.leader_acceleration != 'measured' or self.leader_model_scale != 1.0


CASES: list[Case] = [
    Case('const_step', 'nominal', 'const_step (thesis Fig. 5.3)', 'const_step'),
    Case('circle_step', 'nominal', 'circle_step (default, Fig. 5.6)', 'circle_step'),
    Case('circle_sine', 'nominal', 'circle_sine (Fig. 5.8)', 'circle_sine'),
    Case('wall_k1e3', 'wall stiffness', 'spring-damper wall k = 1e3 N/m', modify=_spring_damper(1e3)),
    Case('wall_k1e4', 'wall stiffness', 'spring-damper wall k = 1e4 N/m', modify=_spring_damper(1e4)),
    Case('wall_k1e5', 'wall stiffness', 'spring-damper wall k = 1e5 N/m', modify=_spring_damper(1e5)),
    Case('wall_far_0.5pct', 'wall position', 'wall 0.5 % farther (k = 1e4)', modify=_wall_shift(percent=0.5)),
    Case('wall_near_0.5pct', 'wall position', 'wall 0.5 % closer (k = 1e4)', modify=_wall_shift(percent=-0.5)),
    Case('wall_far_5mm', 'wall position', 'wall 5 mm farther (k = 1e4)', modify=_wall_shift(delta=0.005)),
    Case('wall_near_5mm', 'wall position', 'wall 5 mm closer (k = 1e4)', modify=_wall_shift(delta=-0.005)),
    Case('noise_0.1N', 'F/T noise', 'F/T noise σ = 0.1 N', modify=_noise(0.1, False)),
    Case('noise_1N', 'F/T noise', 'F/T noise σ = 1 N', modify=_noise(1.0, False)),
    Case('noise_0.1N_lpf', 'F/T noise', f'F/T noise σ = 0.1 N, {LPF_HZ:g} Hz low-pass', modify=_noise(0.1, True)),
    Case('noise_1N_lpf', 'F/T noise', f'F/T noise σ = 1 N, {LPF_HZ:g} Hz low-pass', modify=_noise(1.0, True)),
    Case('mass_plus10', 'model mismatch', 'controller model masses +10 %', mass_scale=1.1),
    Case('mass_minus10', 'model mismatch', 'controller model masses −10 %', mass_scale=0.9),
    Case(
        'leader_acc_estimated',
        'leader acceleration',
        'leader q̈ estimated (backward difference)',
        leader_acceleration='estimated',
    ),
    Case('friction_0.3', 'friction', 'wall friction μ = 0.3 (k = 1e4)', modify=_friction(0.3)),
    Case(
        'leader_lag',
        'leader lag',
        'leader gains / 4, its model 20 % light (lags its reference)',
        modify=_leader_lag(4.0),
        leader_model_scale=0.8,
    ),
]
"""Every case, in the order of the report's rows."""


def case_by_name(name: str) -> Case:
    """The case called ``name`` (StopIteration if there is none)."""
    return next(c for c in CASES if c.name == name)


def case_scenario(case: Case, controller: str, duration: float | None) -> Scenario:
    """The case's scenario with ``controller`` as the follower's law (and ``duration`` if given)."""
    source = copy.deepcopy(load_scenario(case.scenario).source)
    source['follower']['controller'] = controller
    if case.modify is not None:
        case.modify(source)
    if duration is not None:
        source['duration_s'] = duration
    return scenario_from_dict(source, case.scenario)


def scaled_model(scenario: Scenario, scale: float) -> ArmModel:
    """The scenario's arm with every link mass multiplied by ``scale`` (a controller's wrong model)."""
    robot = scenario.robot
    if not isinstance(robot, RobotConfig):
        raise ValueError(f'{scenario.name}: mass scaling needs the DH arm (robot.links), not a URDF arm')
    links = tuple(dataclasses.replace(link, mass=link.mass * scale) for link in robot.links)
    return ArmModel(dataclasses.replace(robot, links=links))
