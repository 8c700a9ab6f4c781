"""The simulated stability map of the force axis: one short headless run per (law, K_fp, k, delay).

Each case is const_step turned into a constant-force contact test: the follower starts on the leader's
constant pose, :data:`APPROACH_GAP_M` in front of a spring–damper wall of stiffness k (d =
:data:`~hybrid_analysis.stability.wall.DEFAULT_DAMPING`), F_d is a constant :data:`MAP_FORCE_N`, K_fp on the
wall normal (y) is the case's (``follower.gains.K_fp[1]``), the F/T reading is ``sensor.delay_steps``
periods old, and the run lasts :data:`MAP_DURATION_S`. The impact is the only excitation.

Simulation verdict (:func:`classify_force`, on the force the controller measured): *stable* iff the run
stayed finite, the contact was never lost in the last :data:`VERDICT_WINDOW_S` (F > 0 at every sample), and
the force-error envelope E = max |F - F_d| over the last half of that window is below :data:`DECAY_RATIO` ×
the one over its first half (a decaying error), or below :data:`CONVERGED_TOLERANCE` × F_d (converged).

Prediction (:func:`predicted_radius`): the stability tool's sampled-data force axis
(:func:`hybrid_analysis.stability.force_axis_discrete_matrix`, force ``delay_steps`` periods old, the state
current) at the case's operating point: w = n^T W n at the contact configuration of F_d on that wall,
the case's K_fp, k, d and the scenario's K_fd and period; stable iff its spectral radius is < 1.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from arm_sim.euler import EulerSingularityError
from arm_sim.model import ArmModel
from arm_sim.plant import PlantDivergedError
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario, scenario_from_dict

from hybrid_analysis.analysis import COL
from hybrid_analysis.stability import (
    ContactSpec,
    contact_configuration,
    force_axis_discrete_matrix,
    mobility_along_normal,
    spectral_radius,
)
from hybrid_analysis.stability.wall import DEFAULT_DAMPING

BASE_SCENARIO = 'const_step'
"""The scenario every map case is derived from (constant leader pose on the wall y = 0.8 m)."""

MAP_FORCE_N = 10.0
"""Constant F_d of every map case [N] (const_step's first level, eq. 5.3)."""

MAP_DURATION_S = 1.5
"""Simulated time of one map case [s]: first contact after ~0.05 s, verdict over the last 0.75 s."""

LAW_DURATION_S = {'hybrid_robust': 5.0}
"""Laws that need longer: hybrid_robust tares for 0.3 s and approaches the last 15 mm at its impact-bounded
contact speed (about 4 mm/s for its k_max = 1e6 N/m), first contact near t = 2.8 s."""

VERDICT_WINDOW_S = 1.0
"""The verdict looks at the last this many seconds of a run (split into two halves)."""

APPROACH_GAP_M = 0.01
"""Distance of the follower's start from the wall along the normal [m]."""

NORMAL_AXIS = 1
"""Task axis of the wall normal (y) in const_step: the index of K_fp that a case sets."""

DECAY_RATIO = 0.9
"""Stable if the error envelope of the last quarter is below this fraction of the quarter before it."""

CONVERGED_TOLERANCE = 1e-3
"""... or below this fraction of F_d (an error already decayed to round-off needs no further decay)."""

MAP_VERSION = 1
"""Bumped when the layout of a map record changes (its cache keys change with it)."""


@dataclass(frozen=True)
class MapCase:
    """One point of the map: the law, K_fp on the normal, the wall's k [N/m] and d [N s/m], the force delay."""

    controller: str
    kfp: float
    stiffness: float
    delay_steps: int
    damping: float = DEFAULT_DAMPING
    force: float = MAP_FORCE_N
    duration: float = MAP_DURATION_S  # law_duration(controller) for a grid's cases

    def __post_init__(self) -> None:
        for name in ('kfp', 'stiffness', 'force', 'duration'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'MapCase.{name}: expected a finite number > 0, got {value!r}')
        if not (isinstance(self.damping, (int, float)) and math.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f'MapCase.damping: expected a finite number >= 0, got {self.damping!r}')
        if isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, int) or self.delay_steps < 0:
            raise ValueError(f'MapCase.delay_steps: expected an integer >= 0, got {self.delay_steps!r}')

    @property
    def label(self) -> str:
        """A short name for the progress bar."""
        return f'{self.controller} K_fp={self.kfp:.3g} k={self.stiffness:.3g} D={self.delay_steps}'

    def to_dict(self) -> dict[str, Any]:
        """The case's fields (for the cache key and the record)."""
        return asdict(self)


def law_duration(controller: str) -> float:
    """The simulated time of a map case of ``controller`` [s] (:data:`LAW_DURATION_S`, else the default)."""
    return LAW_DURATION_S.get(controller, MAP_DURATION_S)


def case_source(base_source: dict[str, Any], case: MapCase) -> dict[str, Any]:
    """The merged scenario mapping of ``case``: ``base_source`` (const_step's, merged) with the edits of the
    module docstring. Cheap (no scenario is built), so the cache keys hash it directly."""
    src = copy.deepcopy(base_source)
    wall = src['wall']
    if [float(v) for v in wall['normal']] != [0.0, 1.0, 0.0]:
        raise ValueError(f'stability map: the base scenario wall normal must be +y, got {wall["normal"]}')
    src['name'] = f'stability_map_{case.controller}'
    src['duration_s'] = case.duration
    wall['model'] = 'spring_damper'
    wall['spring_damper'] = {'stiffness': case.stiffness, 'damping': case.damping}
    follower = src['follower']
    follower['controller'] = case.controller
    follower['force_reference'] = {'axis': 'y', 'terms': [{'type': 'constant', 'value': case.force}]}
    kfp = list(follower['gains']['K_fp'])
    kfp[NORMAL_AXIS] = case.kfp
    follower['gains'] = {**follower['gains'], 'K_fp': kfp}
    pose = list(src['leader']['trajectory']['pose'])  # raw entries: '-pi' stays an expression
    pose[NORMAL_AXIS] = float(wall['position']) - APPROACH_GAP_M
    src['initial_pose'] = pose
    if case.delay_steps:
        src['sensor'] = {**src.get('sensor', {}), 'delay_steps': case.delay_steps}
    return src


def classify_force(t: np.ndarray, force: np.ndarray, force_desired: float) -> dict[str, Any]:
    """The simulation verdict of the module docstring on a force record (pure numpy)."""
    t, force = np.asarray(t, dtype=float), np.asarray(force, dtype=float)
    if t.shape != force.shape or t.ndim != 1 or t.size < 8:
        raise ValueError(f'classify_force: expected two equal 1-D series of >= 8 samples, got {t.shape}, {force.shape}')
    out: dict[str, Any] = {'finite': bool(np.all(np.isfinite(force)))}
    if not out['finite']:
        return {**out, 'stable': False, 'verdict': 'non-finite force'}
    t_end = float(t[-1])
    window = min(VERDICT_WINDOW_S, 0.5 * (t_end - float(t[0])))
    half = t >= t_end - window
    early, late = half & (t < t_end - 0.5 * window), t >= t_end - 0.5 * window
    error = np.abs(force - force_desired)
    e_early, e_late = float(error[early].max()), float(error[late].max())
    lost = bool(np.any(force[half] <= 0.0))
    converged = e_late <= CONVERGED_TOLERANCE * abs(force_desired)
    decaying = e_late < DECAY_RATIO * e_early
    stable = not lost and (converged or decaying)
    if lost:
        verdict = 'contact lost at the end' if np.any(force > 0) else 'no contact'
    else:
        verdict = 'converged' if converged else ('error decays' if decaying else 'error does not decay')
    return {
        **out,
        'stable': bool(stable),
        'verdict': verdict,
        'error_envelope_early_N': e_early,
        'error_envelope_late_N': e_late,
        'contact_lost': lost,
        'force_min_last_half_N': float(force[half].min()),
        'force_max_N': float(force.max()),
    }


def operating_mobility(scenario: Scenario, case: MapCase, model: ArmModel | None = None) -> float:
    """w = n^T W n at the contact configuration of F_d on the case's wall (the tool's operating point)."""
    contact = ContactSpec('spring_damper', case.stiffness, case.damping)
    q, _, axis = contact_configuration(scenario, contact, case.force)
    return mobility_along_normal(model or ArmModel(scenario.robot), q, axis)


def predicted_radius(case: MapCase, w: float, kfd: float, period: float) -> float:
    """Spectral radius of the stability tool's sampled force axis at the case's operating point."""
    matrix = force_axis_discrete_matrix(
        w, case.kfp, kfd, case.stiffness, case.damping, period, case.delay_steps, delay_state=False
    )
    return spectral_radius(matrix)


def run_map_case(source: dict[str, Any], case: MapCase) -> dict[str, Any]:
    """One map case: the headless run, its verdict and the prediction (``source``: :func:`case_source`)."""
    scenario = scenario_from_dict(source, source.get('name', 'stability_map'))
    sim = HeadlessSimulation(scenario)
    w = operating_mobility(scenario, case, sim.model)
    kfd = float(scenario.follower.control.gains.K_fd[NORMAL_AXIS])
    rho = predicted_radius(case, w, kfd, scenario.control_period)
    record: dict[str, Any] = {
        **case.to_dict(),
        'w': w,
        'kfd': kfd,
        'period': scenario.control_period,
        'predicted_radius': rho,
        'predicted_stable': rho < 1.0,
    }
    try:
        ts = sim.run()
    except (PlantDivergedError, EulerSingularityError, FloatingPointError) as exc:
        verdict = {'finite': False, 'stable': False, 'verdict': f'{type(exc).__name__}: {exc}'}
        return {**record, 'status': 'ok', 'simulated': verdict, 'simulated_stable': False}
    verdict = classify_force(ts[:, COL['t']], ts[:, COL['fy']], case.force)
    return {**record, 'status': 'ok', 'simulated': verdict, 'simulated_stable': verdict['stable']}
