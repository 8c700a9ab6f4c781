"""The comparison laws' gains: ``config/controllers.yaml`` parsed and validated, and the tuning rule behind it.

Each law of :mod:`hybrid_follower.controllers` takes its gains from one section of
``config/controllers.yaml`` (:func:`controller_parameters`), optionally overridden per scenario by
``follower.controller_params``. The numbers of that file come from one rule applied once to the
default scenario (:func:`tuning_rule`, inputs in its ``tuning:`` section), not from per-scenario tuning.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.contact import WallConfig, repulsive_distance_for_force, repulsive_stiffness
from arm_sim.ik import solve_ik
from arm_sim.model import ArmModel
from arm_sim.task_space import (
    mobility_tensor,
    task_state,
)
from hybrid_common.config import ConfigError, as_mapping, as_positive, as_vector, check_keys, load_yaml
from hybrid_common.resources import config_dir

from hybrid_follower.hybrid import (
    CONTROLLERS,
    HybridConfig,
)


def controllers_file() -> Path:
    """``config/controllers.yaml``: the comparison laws' gains and tuning rule inputs."""
    return config_dir() / 'controllers.yaml'


# Parameter kinds: 'gain' = 6 positive numbers, 'gain0' = 6 numbers >= 0, 'pose' = 6 numbers (expressions ok),
# 'pos' = one positive number, 'pos0' = one number >= 0, 'bool', 'axes' = 6 x 0|1 or the string 'selection_force',
# 'choice:a|b' = one of the strings a, b, 'tool' = {mass, center_of_mass} (hybrid_robust).
PARAMETERS: dict[str, dict[str, str]] = {
    'raibert_craig': {
        'K_pp': 'gain',
        'K_pd': 'gain',
        'gain_pose': 'pose',
        'gain_pose_guess': 'pose',
        'K_fP': 'gain0',
        'K_fI': 'gain0',
        'D_f': 'gain0',
        'force_integral_limit_N': 'pos',
        'integrate_above_N': 'pos0',
    },
    'yoshikawa': {
        'K_pp': 'gain',
        'K_pd': 'gain',
        'K_fd': 'gain0',
        'K_fP': 'gain0',
        'K_fI': 'gain0',
        'force_integral_limit_N': 'pos',
        'integrate_above_N': 'pos0',
    },
    'parallel': {
        'K_P': 'gain',
        'K_D': 'gain',
        'C_P': 'gain0',
        'C_I': 'gain0',
        'position_offset_limit_m': 'pos',
        'integrate_above_N': 'pos0',
        'force_axes': 'axes',
    },
    'impedance': {'M_d': 'gain', 'D_d': 'gain', 'K_d': 'gain0', 'force_reference': 'bool'},
    'admittance': {
        'M_a': 'gain',
        'D_a': 'gain',
        'K_a': 'gain0',
        'selected_axes': 'axes',
        'K_pp': 'gain',
        'K_pd': 'gain',
        'offset_limit_m': 'pos',
        'inner_loop': 'choice:joint_pd|ideal',
        'inner_omega': 'pos',
        'inner_zeta': 'pos',
        'ik_gain': 'pos',
        'gain_pose': 'pose',
        'gain_pose_guess': 'pose',
    },
    'hybrid_robust': {  # hybrid_follower.robust_law (R.1-R.6 of its docstring)
        'contact_transition': 'bool',
        'gain_schedule': 'bool',
        'force_integral': 'bool',
        'select_force_error': 'bool',
        'tool_compensation': 'bool',
        'rotation_error': 'bool',
        'approach_speed_m_s': 'pos',
        'guard_distance_m': 'pos0',
        'guard_gain_per_s': 'pos',
        'impact_fraction': 'pos',
        'stiffness_max_N_m': 'pos',
        'contact_on_N': 'pos',
        'contact_off_N': 'pos0',
        'contact_loss_s': 'pos',
        'force_rate_N_s': 'pos',
        'stiffness_prior_N_m': 'pos',
        'forgetting': 'pos',
        'delay_window': 'pos',
        'integral_gain_per_s': 'pos0',
        'integral_limit_N': 'pos',
        'tool': 'tool',
        'tare_time_s': 'pos0',
        'tare_max_force_N': 'pos',
        'schedule_mobility': 'pos',
        'schedule_damping': 'pos0',
    },
}


# --- configuration --------------------------------------------------------------------------------
_FILE_CACHE: dict[tuple[str, float], dict[str, Any]] = {}


def load_controllers_file(path: str | Path | None = None) -> dict[str, Any]:
    """The ``controllers:`` mapping of ``config/controllers.yaml`` (cached per path and mtime)."""
    path = Path(path or controllers_file())
    try:
        stamp = path.stat().st_mtime
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read ({exc.strerror})') from None
    key = (str(path), stamp)
    if key not in _FILE_CACHE:
        data = load_yaml(path)
        check_keys(data, path.name, {'controllers'}, {'tuning', 'note'})
        sections = as_mapping(data['controllers'], f'{path.name}: controllers')
        check_keys(sections, f'{path.name}: controllers', set(), set(PARAMETERS))
        _FILE_CACHE[key] = {k: dict(as_mapping(v, f'{path.name}: controllers.{k}')) for k, v in sections.items()}
    return _FILE_CACHE[key]


def _parse(kind: str, value: Any, key: str) -> Any:
    if kind in ('gain', 'gain0'):
        return as_vector(value, key, 6, positive=True, allow_zero=kind == 'gain0')
    if kind == 'pose':
        return as_vector(value, key, 6)
    if kind in ('pos', 'pos0'):
        return as_positive(value, key, allow_zero=kind == 'pos0')
    if kind == 'bool':
        if not isinstance(value, bool):
            raise ConfigError(f'{key}: expected true or false, got {value!r}')
        return value
    if kind == 'tool':  # hybrid_robust's tool: {mass: kg, center_of_mass: [x, y, z] m, sensor frame}
        data = as_mapping(value, key)
        check_keys(data, key, {'mass', 'center_of_mass'}, {'note'})
        return {
            'mass': as_positive(data['mass'], f'{key}.mass', allow_zero=True),
            'center_of_mass': as_vector(data['center_of_mass'], f'{key}.center_of_mass', 3),
        }
    if kind.startswith('choice:'):
        allowed = kind.split(':', 1)[1].split('|')
        if value not in allowed:
            raise ConfigError(f'{key}: expected one of {", ".join(allowed)}, got {value!r}')
        return value
    if kind == 'axes':
        if value == 'selection_force':
            return value
        v = as_vector(value, key, 6)
        if not np.all((v == 0) | (v == 1)):
            raise ConfigError(f"{key}: expected 6 entries each 0 or 1, or 'selection_force', got {v.tolist()}")
        return v
    raise AssertionError(kind)


def controller_parameters(
    config: HybridConfig, path: str | Path | None = None, key: str = 'follower.controller_params'
) -> dict[str, Any]:
    """The validated gains of ``config.controller``: its ``controllers.yaml`` section with
    ``config.controller_params`` merged over it. Empty for the two HybridController laws."""
    name = config.controller
    overrides = dict(config.controller_params or {})
    if name in CONTROLLERS:
        if overrides:
            raise ConfigError(f'{key}: controller {name!r} takes its gains from follower.gains, not controller_params')
        return {}
    spec = PARAMETERS[name]
    check_keys(overrides, key, set(), set(spec))
    file_path = Path(path or controllers_file())
    section = load_controllers_file(file_path).get(name)
    if section is None:
        raise ConfigError(f'{file_path.name}: controllers.{name}: missing (needed by follower.controller {name!r})')
    check_keys(section, f'{file_path.name}: controllers.{name}', set(spec) - set(overrides), set(spec) | {'note'})
    out: dict[str, Any] = {}
    for pname, kind in spec.items():
        if pname in overrides:
            out[pname] = _parse(kind, overrides[pname], f'{key}.{pname}')
        else:
            out[pname] = _parse(kind, section[pname], f'{file_path.name}: controllers.{name}.{pname}')
    return out


# --- the tuning rule ------------------------------------------------------------------------------
def wall_stiffness_at(wall: WallConfig, force: float) -> tuple[float, float]:
    """(distance from the wall plane to the contact equilibrium, local stiffness dF/dδ) at ``force``."""
    if wall.model == 'repulsive':
        rho = repulsive_distance_for_force(force, wall.eta, wall.rho0)
        return rho, repulsive_stiffness(rho, wall.eta, wall.rho0, wall.rho_min)
    return -force / wall.stiffness, wall.stiffness


def tuning_rule(model: ArmModel, scenario: Any, guess: np.ndarray, integral_fraction: float = 1.0 / 8.0) -> dict:
    """The numbers of ``config/controllers.yaml`` from the default scenario (one rule, not per scenario).

    * Position axes: the Table A.3 closed loop in every law, ω_n = sqrt(K_pp) (20 rad/s
      translational, 10 rad/s rotational), ζ = K_pd / (2 ω_n) = 1.
    * Force axis n (the wall normal): the thesis's force loop ÿ = w K_fp F_e - K_fd ẏ is matched at
      the tuning point - the default scenario's contact equilibrium at F_d(0) (the leader's pose moved
      off the wall to where the wall gives F_d(0); arm at rest), where w = e_n^T J_a M^-1 J^T e_n and
      the wall's local stiffness is k0. Matched means the same damping K_fd and the same contact
      bandwidth ω_f² = w K_fp k0, *including* any spring a law keeps on the normal: parallel
      K_P (1 + C_P k0) = ω_f², impedance/admittance (K + k0) / M = ω_f² with K / M = K_pp (one target
      impedance on all translational axes). Raibert-Craig and Yoshikawa have no normal spring: their
      proportional force gain 1 + K_fP = K_fp matches at every wall stiffness.
    * Integral action (laws that have one): corner ω_i = integral_fraction · K_fd (5 rad/s), an
      eighth of the continuous Routh limit of the matched loops on a rigid wall.
    * The admittance's joint servo (its inner position loop): the Table A.3 translational loop in joint
      space, τ = M_c (ω² (q_c - q) + 2 ζ ω (q̇_c - q̇)) + g with ω = √K_pp = 20 rad/s, ζ = K_pd / (2 ω) = 1,
      M_c = M at the tuning configuration; its differential IK closes at λ = ω.
    """
    control = scenario.follower.control
    n = int(np.flatnonzero(np.asarray(control.selection_force))[0])
    if n > 2:
        raise ConfigError('tuning rule: the default scenario must force-control a translational axis')
    point = tuning_point(model, scenario, guess, n)
    gains = control.gains
    k_fp, k_fd, k_pp = float(gains.K_fp[n]), float(gains.K_fd[n]), float(gains.K_pp[n])
    w, k0 = point['w'], point['wall_stiffness']
    omega_f2 = w * k_fp * k0
    omega_i = integral_fraction * k_fd
    mass = k0 / (omega_f2 - k_pp)
    c_p = (omega_f2 - k_pp) / (k_pp * k0)
    return {
        **point,
        'omega_f2': omega_f2,
        'omega_i': omega_i,
        'mass': mass,
        **_matched_gains(gains, point['contact_pose'], w, k_fp, k_fd, omega_i, mass, c_p),
    }


def tuning_point(model: ArmModel, scenario: Any, guess: np.ndarray, n: int) -> dict[str, Any]:
    """The tuning point of :func:`tuning_rule`: the default scenario's contact equilibrium at F_d(0).

    The leader's pose (the circle's centre for a circle) is moved along the wall normal to where the
    wall gives F_d(0); the arm is at rest there (IK from ``guess``). Returns the pose, the joint
    configuration, the mobility w = W[n, n] (4.17) along the force axis ``n`` and the wall's local
    stiffness k0.
    """
    f0 = float(np.linalg.norm(scenario.follower.force_reference.wrench(0.0)[:3]))
    rho, k0 = wall_stiffness_at(scenario.wall, f0)
    pose = np.array(scenario.leader.trajectory.sample(0.0)[0], dtype=float)
    if hasattr(scenario.leader.trajectory, 'center'):
        pose[:3] = scenario.leader.trajectory.center
    normal = np.asarray(scenario.wall.normal, dtype=float)
    pose[:3] += (scenario.wall.offset - rho - normal @ pose[:3]) * normal
    q_c = solve_ik(model, pose, guess)
    zero = np.zeros_like(q_c)
    terms = model.terms(model.new_data(), q_c, zero)
    st = task_state(terms, zero)
    w = float(mobility_tensor(st.analytical_jacobian, terms.mass_matrix, terms.jacobian)[n, n])
    return {'contact_pose': pose, 'gain_configuration': q_c, 'w': w, 'wall_stiffness': k0}


def _matched_gains(
    gains: Any, pose: np.ndarray, w: float, k_fp: float, k_fd: float, omega_i: float, mass: float, c_p: float
) -> dict[str, dict[str, np.ndarray]]:
    """Each comparison law's section of ``controllers.yaml`` under the matching rule of :func:`tuning_rule`."""
    trans = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # force-loop gains: translational axes (isotropic)
    omega_n = float(np.sqrt(gains.K_pp[0]))  # Table A.3 translational bandwidth, 20 rad/s
    return {
        'raibert_craig': {
            'K_pp': gains.K_pp,
            'K_pd': gains.K_pd,
            'gain_pose': pose,
            'K_fP': (k_fp - 1.0) * trans,
            'K_fI': k_fp * omega_i * trans,
            'D_f': k_fd / w * trans,
        },
        'yoshikawa': {
            'K_pp': gains.K_pp,
            'K_pd': gains.K_pd,
            'K_fd': gains.K_fd,
            'K_fP': (k_fp - 1.0) * trans,
            'K_fI': k_fp * omega_i * trans,
        },
        'parallel': {'K_P': gains.K_pp, 'K_D': gains.K_pd, 'C_P': c_p * trans, 'C_I': c_p * omega_i * trans},
        'impedance': {'M_d': np.full(6, mass), 'D_d': mass * gains.K_pd, 'K_d': mass * gains.K_pp},
        'admittance': {
            'M_a': np.full(6, mass),
            'D_a': mass * gains.K_pd,
            'K_a': mass * gains.K_pp,
            'K_pp': gains.K_pp,
            'K_pd': gains.K_pd,
            # joint servo: the Table A.3 translational closed loop in joint space at the gain pose
            'inner_omega': omega_n,
            'inner_zeta': float(gains.K_pd[0]) / (2.0 * omega_n),
            'ik_gain': omega_n,
            'gain_pose': pose,
        },
        'hybrid_robust': {'schedule_mobility': w},  # the gain schedule's w0: w at the tuning point
    }


def tuning_inputs(path: str | Path | None = None) -> Mapping[str, Any]:
    """The ``tuning:`` section of ``controllers.yaml`` (scenario, IK guess, integral fraction)."""
    path = Path(path or controllers_file())
    return as_mapping(load_yaml(path).get('tuning', {}), f'{path.name}: tuning')
