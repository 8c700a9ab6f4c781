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

BASE_ORDER = (
    'hybrid_thesis',
    'raibert_craig',
    'yoshikawa',
    'parallel',
    'parallel_selected',
    'impedance',
    'admittance',
    'position',
)
"""The report's columns before the extended law: ``follower.controller`` names or :data:`VARIANTS`."""

VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    'parallel_selected': ('parallel', {'force_axes': 'selection_force'}),
}
"""Labelled variants of a law: column name -> (``follower.controller``, ``follower.controller_params``).
``parallel`` is the textbook Chiaverini-Sciavicco form (no selection matrix); ``parallel_selected`` applies
its force PI on the S_f axes only (the form compared before issue 14)."""


def _with_extended_law(order: tuple[str, ...]) -> tuple[str, ...]:
    """``order`` with ``hybrid_robust`` second once that law is registered (it is being written alongside)."""
    from hybrid_follower.hybrid import ALL_CONTROLLERS

    return (order[0], 'hybrid_robust', *order[1:]) if 'hybrid_robust' in ALL_CONTROLLERS else order


CONTROLLER_ORDER = _with_extended_law(BASE_ORDER)
"""The laws compared, in the order of the report's columns (``follower.controller`` names or :data:`VARIANTS`)."""


def law_of(column: str) -> str:
    """The ``follower.controller`` name of a report column (a law or one of :data:`VARIANTS`)."""
    return VARIANTS[column][0] if column in VARIANTS else column


LPF_HZ = 20.0
"""Cut-off of the sensor low-pass in the filtered-noise cases and the margin table's low-pass row [Hz]."""

NOISE_SEED = 7
"""Seed of the sensor noise in the F/T-noise cases (the same noise for every law)."""

DELAYS = (0, 1, 2)
"""Force-measurement delays of the stiffness cases [control periods] (``sensor.delay_steps``)."""

STIFFNESSES = (1e3, 1e4, 1e5, 1e6)
"""Spring-damper wall stiffnesses of the stiffness cases [N/m] (damping ``DEFAULT_DAMPING``)."""

TOOL = {'mass': 1.0, 'center_of_mass': [0.0, 0.1, 0.0]}
"""The tool case's tool on the sensor: 1 kg, its centre of mass 0.1 m along the sensor's y axis. At the
scenarios' orientation [0, 0, -π] the sensor's z axis points down, so an offset along z would put the
centre of mass on the gravity line (no moment); along y (horizontal, the wall normal) the weight gives
0.98 N m about the world x axis on top of its 9.81 N."""

BIAS = [2.0, 2.0, 2.0, 0.2, 0.2, 0.2]
"""The tool case's sensor bias, sensor frame [N, N, N, N m, N m, N m]."""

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


def _stiff_delayed(k: float, delay: int) -> Callable[[dict[str, Any]], None]:
    def apply(src: dict[str, Any]) -> None:
        _spring_damper(k)(src)
        if delay:
            _set(src, 'sensor.delay_steps', delay)

    return apply


def _tool_bias(src: dict[str, Any]) -> None:
    """The tool on the sensor and the bias; a law that can compensate a tool (``hybrid_robust``) is told its
    mass and centre of mass, as a user configures it (the bias it must find itself, by taring)."""
    _set(src, 'sensor.tool', copy.deepcopy(TOOL))
    _set(src, 'sensor.bias', list(BIAS))
    if src['follower'].get('controller') == 'hybrid_robust':
        _set(src, 'follower.controller_params.tool', copy.deepcopy(TOOL))


def _repulsive(src: dict[str, Any]) -> None:
    """The thesis's repulsive field instead of the position scenarios' spring wall. The position scenarios
    have no F_d (position control ignores it); the other laws get 10 N so that they build (S_f stays 0)."""
    _set(src, 'wall.model', 'repulsive')
    src['follower'].setdefault('force_reference', {'axis': 'y', 'terms': [{'type': 'constant', 'value': 10.0}]})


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


def stiffness_case_name(k: float, delay: int) -> str:
    """``wall_k1e4`` (no delay) or ``wall_k1e4_delay2``."""
    return f'wall_k{k:.0e}'.replace('+0', '') + (f'_delay{delay}' if delay else '')


def _stiffness_cases() -> list[Case]:
    """Every stiffness of :data:`STIFFNESSES` with every delay of :data:`DELAYS`."""
    return [
        Case(
            stiffness_case_name(k, n),
            'wall stiffness x delay',
            f'spring-damper wall k = {k:.0e} N/m'.replace('+0', '')
            + (f', force {n} period{"s" * (n > 1)} old' if n else ''),
            modify=_stiff_delayed(k, n),
        )
        for k in STIFFNESSES
        for n in DELAYS
    ]


CASES: list[Case] = [
    Case('const_step', 'nominal', 'const_step (thesis Fig. 5.3)', 'const_step'),
    Case('circle_step', 'nominal', 'circle_step (default, Fig. 5.6)', 'circle_step'),
    Case('circle_sine', 'nominal', 'circle_sine (Fig. 5.8)', 'circle_sine'),
    *_stiffness_cases(),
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
    Case('mass_plus20', 'model mismatch', 'controller model masses +20 %', mass_scale=1.2),
    Case('mass_minus20', 'model mismatch', 'controller model masses −20 %', mass_scale=0.8),
    Case('tool_bias', 'tool and bias', '1 kg tool, COM 0.1 m off (sensor y), bias 2 N / 0.2 N m', modify=_tool_bias),
    Case(
        'leader_acc_estimated',
        'leader acceleration',
        'leader q̈ estimated (backward difference)',
        leader_acceleration='estimated',
    ),
    Case('friction_0.3', 'friction', 'wall friction μ = 0.3 (k = 1e4)', modify=_friction(0.3)),
    Case('circle_zero_force', 'thesis observations', 'circle_zero_force (F_d = 0, Fig. 5.9)', 'circle_zero_force'),
    Case(
        'position_farther_repulsive',
        'thesis observations',
        "position_wall_farther on the thesis's repulsive field",
        'position_wall_farther',
        modify=_repulsive,
    ),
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
    """The case's scenario with ``controller`` (a law or one of :data:`VARIANTS`) as the follower's law (and
    ``duration`` if given)."""
    source = copy.deepcopy(load_scenario(case.scenario).source)
    source['follower']['controller'] = law_of(controller)
    if controller in VARIANTS:
        source['follower']['controller_params'] = copy.deepcopy(VARIANTS[controller][1])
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
