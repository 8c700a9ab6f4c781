#!/usr/bin/env python3
"""Compare the follower control laws: controllers x scenarios x perturbations, report/comparison.md.

  python scripts/compare.py                      # full matrix, headless (~2-4 min on one core)
  python scripts/compare.py --quick              # 7 controllers x 2 short cases (used by the tests)
  python scripts/compare.py --controllers hybrid_thesis,parallel --cases circle_step,wall_k1e5

Every run is cached as JSON in --cache (default runs/compare_cache/), keyed by a SHA-256 of
everything that determines it: the perturbed scenario, the controller and its resolved gains, the
headless options and the source of the pure simulation/control modules. Re-running only
simulates what changed. Writes <out>/comparison.md with tables and <out>/img/*.png (default
out: report/). Progress goes to stderr as plain text.

Cases (all on the default scenario circle_step unless named; wall 'sd' = spring_damper, d = 50 N s/m):
the nominal scenarios const_step, circle_step, circle_sine; wall stiffness 1e3/1e4/1e5 N/m (sd);
wall position error +-0.5 % and +-5 mm (sd, k = 1e4; + = wall farther than the leader's reference);
F/T noise sigma 0.1 and 1 N on the force channels, without and with the sensor's 20 Hz low-pass;
controller model link masses +-10 % (plant unchanged); leader acceleration estimated by backward
difference instead of measured; wall friction mu = 0.3 (sd); a leader lagging its own reference
(leader gains / 4 and its own controller model 20 % light: with an exact model and acceleration
feed-forward a computed-torque leader would track perfectly whatever its gains).

--mode lockstep runs each case through the ROS node graph (hybrid_analysis.pipeline.run_graph)
where that is possible: only when the follower node builds its law with make_controller() (else
only hybrid_thesis/position), and not for the headless-only perturbations (model mismatch,
estimated acceleration) - those are reported as not available.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import inspect
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')

import numpy as np
from arm_sim.euler import EulerSingularityError, wrap_angle
from arm_sim.ik import UnreachablePoseError
from arm_sim.model import ArmModel
from arm_sim.plant import PlantDivergedError
from hybrid_analysis.analysis import COL, STEP_EXCLUSION_S, compute_metrics
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario, load_scenario, scenario_from_dict
from hybrid_common.config import ConfigError
from hybrid_follower.controllers import controller_parameters, controllers_file
from hybrid_follower.hybrid import ALL_CONTROLLERS
from hybrid_leader.tracking import TrackingController

ROOT = Path(__file__).resolve().parents[1]
CACHE_VERSION = 1
SETTLE_S = 5.0  # metrics after settling: t >= 5 s (as analysis.compute_metrics)
FORCE_BAND = 0.05  # settling band: +-5 % of F_d
IMPACT_WINDOW_S = 1.0
CONTACT_FRACTION_OF_FD = 0.1  # "first contact" for the overshoot: F_n >= 10 % of F_d
STABLE_MAX_TANGENTIAL_M = 0.05
STABLE_MAX_FORCE_N = 500.0
CONTACT_LOSS_MARK = 0.01  # ↯: bounded, but out of contact > 1 % of the time after 5 s (bouncing)
LPF_HZ = 20.0
CONTROLLER_ORDER = ('hybrid_thesis', 'raibert_craig', 'yoshikawa', 'parallel', 'impedance', 'admittance', 'position')
ROS_ONLY = ('_node.py', 'qos.py', 'stamps.py', 'conversions.py', 'inputs.py', 'parameters.py',
            'loop_timing_publisher.py', 'node_runner.py', 'recorder.py', 'graph_runner.py', 'bag_analysis.py',
            'bag_repair.py')
SOURCE_MODULES = sorted(  # the pure code a headless run depends on (ROS glue excluded), for the cache key
    str(p.relative_to(ROOT)) for p in (ROOT / 'src').glob('*/*/*.py') if not p.name.endswith(ROS_ONLY))
# (the wall, sensor, leader and follower configuration enter the key through the merged scenario source)


# --- cases --------------------------------------------------------------------------------------
def _set(source: dict, dotted: str, value: Any) -> None:
    node = source
    *path, last = dotted.split('.')
    for key in path:
        node = node.setdefault(key, {})
    node[last] = value


def _spring_damper(k: float) -> Callable[[dict], None]:
    def apply(src: dict) -> None:
        _set(src, 'wall.model', 'spring_damper')
        _set(src, 'wall.spring_damper', {'stiffness': k, 'damping': 50.0})
    return apply


def _wall_shift(delta: float | None = None, percent: float | None = None) -> Callable[[dict], None]:
    def apply(src: dict) -> None:
        _spring_damper(1e4)(src)
        y = float(src['wall']['position'])
        _set(src, 'wall.position', y * (1 + percent / 100.0) if percent is not None else y + delta)
    return apply


def _noise(sigma: float, lpf: bool) -> Callable[[dict], None]:
    def apply(src: dict) -> None:
        _set(src, 'sensor.noise_std', [sigma, sigma, sigma, 0.0, 0.0, 0.0])
        _set(src, 'sensor.cutoff_hz', LPF_HZ if lpf else 0.0)
        _set(src, 'sensor.seed', 7)
    return apply


def _friction(mu: float) -> Callable[[dict], None]:
    def apply(src: dict) -> None:
        _spring_damper(1e4)(src)
        _set(src, 'wall.friction', mu)
    return apply


def _leader_lag(factor: float) -> Callable[[dict], None]:
    def apply(src: dict) -> None:
        gains = src['leader']['gains']
        gains['K_p'] = [float(v) / factor for v in gains['K_p']]
        gains['K_d'] = [float(v) / factor for v in gains['K_d']]
    return apply


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    family: str
    label: str
    scenario: str = 'circle_step'
    modify: Callable[[dict], None] | None = None
    mass_scale: float = 1.0  # controller model's link masses / plant's
    leader_acceleration: str = 'measured'
    leader_model_scale: float = 1.0  # the leader's own controller model masses / its plant's

    @property
    def headless_only(self) -> bool:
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
    Case('leader_acc_estimated', 'leader acceleration', 'leader q̈ estimated (backward difference)',
         leader_acceleration='estimated'),
    Case('friction_0.3', 'friction', 'wall friction μ = 0.3 (k = 1e4)', modify=_friction(0.3)),
    Case('leader_lag', 'leader lag', 'leader gains / 4, its model 20 % light (lags its reference)',
         modify=_leader_lag(4.0), leader_model_scale=0.8),
]
QUICK_CASES = ('circle_step', 'wall_far_5mm')
QUICK_DURATION_S = 8.0


def case_scenario(case: Case, controller: str, duration: float | None) -> Scenario:
    source = copy.deepcopy(load_scenario(case.scenario).source)
    source['follower']['controller'] = controller
    if case.modify is not None:
        case.modify(source)
    if duration is not None:
        source['duration_s'] = duration
    return scenario_from_dict(source, case.scenario)


def scaled_model(scenario: Scenario, scale: float) -> ArmModel:
    robot = scenario.robot
    links = tuple(dataclasses.replace(link, mass=link.mass * scale) for link in robot.links)
    return ArmModel(dataclasses.replace(robot, links=links))


# --- metrics ------------------------------------------------------------------------------------
def _rms(x: np.ndarray) -> float | None:
    x = np.atleast_2d(np.asarray(x, dtype=float).T).T
    return None if x.size == 0 else float(np.sqrt(np.mean(np.sum(x * x, axis=1))))


def comparison_metrics(ts: np.ndarray, scenario: Scenario) -> dict[str, Any]:
    """analysis.compute_metrics plus the comparison's figures of merit (module docstring of the report)."""
    base = compute_metrics(ts, scenario, mode='headless', wall_time_s=0.0)
    t = ts[:, COL['t']]
    n = int(np.argmax(np.abs(scenario.wall.normal)))
    tangential = [i for i in range(3) if i != n]
    f_n = ts[:, COL['fx'] + n]
    f_dn = ts[:, COL['fdx'] + n]
    err = ts[:, COL['xl']:COL['xl'] + 6] - ts[:, COL['x']:COL['x'] + 6]
    err[:, 3:] = wrap_angle(err[:, 3:])
    late = t >= SETTLE_S - 1e-9
    keep = late.copy()
    steps = list(scenario.follower.force_reference.step_times)
    for ts_step in steps:
        keep &= ~((t >= ts_step - 1e-9) & (t < ts_step + STEP_EXCLUSION_S - 1e-9))
    f_err = (f_dn - f_n)[keep]
    tan = err[:, tangential]
    tan_norm = np.linalg.norm(tan, axis=1)
    out: dict[str, Any] = {k: base[k] for k in ('first_contact_time_s', 'peak_impact_force_N', 'peak_force_N',
                                                'contact_fraction_after_first_contact', 'rms_position_error_m',
                                                'force_error_rms_N')}
    out['normal_force_rms_error_N'] = _rms(f_err)
    out['normal_force_max_error_N'] = float(np.max(np.abs(f_err))) if f_err.size else None
    out['tangential_sync_rms_m'] = _rms(tan[late])
    out['tangential_sync_max_m'] = float(tan_norm[late].max()) if late.any() else None
    out['orientation_rms_rad'] = _rms(err[late][:, 3:])
    # leader lag: the leader's measured pose against its own desired trajectory (tangential axes)
    xd = np.array([scenario.leader.trajectory.sample(float(tk))[0][:3] for tk in t])
    out['leader_lag_rms_m'] = _rms((xd - ts[:, COL['xl']:COL['xl'] + 3])[late][:, tangential])
    # first contact (F_n >= 10 % of F_d), overshoot and settling to +-5 % of F_d
    overshoot = settling = None
    positive = f_dn > 0
    touch = positive & (f_n >= CONTACT_FRACTION_OF_FD * np.where(positive, f_dn, 1.0))
    if touch.any():
        k0 = int(np.argmax(touch))
        t0 = t[k0]
        window = (t >= t0) & (t <= t0 + IMPACT_WINDOW_S)
        f_ref = f_dn[window].max()
        overshoot = float(max(0.0, f_n[window].max() - f_ref) / f_ref * 100.0)
        later_steps = [s for s in steps if s > t0 + 1e-9]
        end = min(later_steps) if later_steps else t[-1] + scenario.control_period
        segment = (t >= t0) & (t < end - 1e-9)
        inside = np.abs(f_n - f_dn) <= FORCE_BAND * np.abs(f_dn)
        seg_idx = np.flatnonzero(segment)
        outside = seg_idx[~inside[seg_idx]]
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] < seg_idx[-1]:
            settling = float(t[outside[-1] + 1] - t0)
        out['force_contact_time_s'] = float(t0)
    else:
        out['force_contact_time_s'] = None
    out['first_contact_overshoot_pct'] = overshoot
    out['force_settling_time_s'] = settling  # None: never settled before the next step / the end
    out['contact_loss_fraction'] = float(np.mean(f_n[late & positive] < 0.1)) if (late & positive).any() else None
    finite = bool(np.all(np.isfinite(ts)))
    peak_late = float(np.max(np.abs(f_n[late]))) if late.any() else 0.0
    out['finite'] = finite
    out['stable'] = bool(finite and (out['tangential_sync_max_m'] or 0.0) < STABLE_MAX_TANGENTIAL_M
                         and peak_late < STABLE_MAX_FORCE_N)
    out['unstable_reason'] = None if out['stable'] else (
        'non-finite' if not finite else f'bounds exceeded after {SETTLE_S:g} s (tangential max '
        f'{out["tangential_sync_max_m"]:.3g} m, |F_n| max {peak_late:.3g} N)')
    return out


def _series(ts: np.ndarray, scenario: Scenario, every: int = 2) -> dict[str, list[float]]:
    n = int(np.argmax(np.abs(scenario.wall.normal)))
    tangential = [i for i in range(3) if i != n]
    err = ts[:, COL['xl']:COL['xl'] + 3] - ts[:, COL['x']:COL['x'] + 3]
    sl = slice(None, None, every)

    def r(a):
        return [float(f'{v:.6g}') if math.isfinite(v) else None for v in a[sl]]
    return {'t': r(ts[:, COL['t']]), 'f_n': r(ts[:, COL['fx'] + n]), 'f_d': r(ts[:, COL['fdx'] + n]),
            'e_tan': r(np.linalg.norm(err[:, tangential], axis=1))}


# --- running and caching ------------------------------------------------------------------------
def code_fingerprint() -> str:
    """Hash of the simulation/control source and of this script's run and metric functions."""
    h = hashlib.sha256()
    for rel in SOURCE_MODULES:
        path = ROOT / rel
        h.update(rel.encode())
        h.update(path.read_bytes() if path.exists() else b'<missing>')
    for fn in (comparison_metrics, _series, simulate, scaled_model, case_scenario):
        h.update(inspect.getsource(fn).encode())
    return h.hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def run_key(case: Case, controller: str, duration: float | None, mode: str, fingerprint: str) -> tuple[str, dict]:
    scenario = case_scenario(case, controller, duration)
    config = {
        'version': CACHE_VERSION, 'mode': mode, 'case': case.name, 'controller': controller,
        'scenario': scenario.source, 'robot': Path(scenario.robot_file).read_text(),
        'params': controller_parameters(scenario.follower.control),
        'mass_scale': case.mass_scale, 'leader_acceleration': case.leader_acceleration,
        'leader_model_scale': case.leader_model_scale, 'code': fingerprint,
    }
    blob = json.dumps(_jsonable(config), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:24], config


def _follower_node_uses_factory() -> bool:
    """Does the follower node (or the safety wrapper it builds its law with) call make_controller()?"""
    pkg = ROOT / 'src' / 'hybrid_follower' / 'hybrid_follower'
    return any(p.exists() and 'make_controller' in p.read_text() for p in (pkg / 'follower_node.py', pkg / 'safety.py'))


def simulate(case_name: str, controller: str, duration: float | None, mode: str, work_dir: str) -> dict[str, Any]:
    """One run; never raises for a diverging closed loop (that is a result: stable = False)."""
    case = next(c for c in CASES if c.name == case_name)
    scenario = case_scenario(case, controller, duration)
    record: dict[str, Any] = {'case': case.name, 'controller': controller, 'mode': mode}
    t0 = time.perf_counter()
    try:
        if mode == 'headless':
            model = scaled_model(scenario, case.mass_scale) if case.mass_scale != 1.0 else None
            sim = HeadlessSimulation(scenario, controller_model=model, leader_acceleration=case.leader_acceleration)
            if case.leader_model_scale != 1.0:  # a computed-torque leader with an exact model never lags
                sim.leader_controller = TrackingController(scaled_model(scenario, case.leader_model_scale),
                                                           scenario.leader.trajectory, scenario.leader.gains)
            ts = sim.run()
        else:
            if case.headless_only:
                return {**record, 'status': 'not_available', 'reason': 'headless-only perturbation'}
            if controller not in ('hybrid_thesis', 'position') and not _follower_node_uses_factory():
                return {**record, 'status': 'not_available',
                        'reason': 'follower node does not build comparison laws (no make_controller) yet'}
            from hybrid_analysis.analysis import read_timeseries_csv
            from hybrid_analysis.pipeline import run_graph
            out = Path(work_dir) / f'{case.name}-{controller}'
            run_graph(scenario, out, mode=mode, plots=False)
            ts = read_timeseries_csv(out / 'timeseries.csv')
    except (PlantDivergedError, EulerSingularityError, FloatingPointError) as exc:
        return {**record, 'status': 'unstable', 'wall_time_s': time.perf_counter() - t0,
                'metrics': {'stable': False, 'finite': False,
                            'unstable_reason': f'{type(exc).__name__}: {exc}'}}
    record['wall_time_s'] = time.perf_counter() - t0
    metrics = comparison_metrics(ts, scenario)
    record.update(status='ok' if metrics['stable'] else 'unstable', metrics=metrics, series=_series(ts, scenario))
    return record


class Progress:
    """A plain-text progress bar on stderr (one line per update when stderr is not a terminal)."""

    def __init__(self, total: int, stream=sys.stderr) -> None:
        self.total, self.done, self.stream = total, 0, stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()

    def update(self, label: str, note: str = '') -> None:
        self.done += 1
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        bar = '#' * filled + '-' * (width - filled)
        elapsed = time.perf_counter() - self.t0
        line = f'[{bar}] {self.done:3d}/{self.total} {elapsed:6.1f} s  {label} {note}'
        if self.tty:
            self.stream.write('\r' + line[:150].ljust(150))
            if self.done == self.total:
                self.stream.write('\n')
        else:
            self.stream.write(line + '\n')
        self.stream.flush()


def run_matrix(cases: list[Case], controllers: list[str], duration: float | None, mode: str, cache_dir: Path,
               jobs: int, force: bool = False) -> list[dict[str, Any]]:
    cache_dir.mkdir(parents=True, exist_ok=True)
    fingerprint = code_fingerprint()
    todo, results = [], {}
    for case in cases:
        for c in controllers:
            key, config = run_key(case, c, duration, mode, fingerprint)
            path = cache_dir / f'{key}.json'
            todo.append((case, c, key, config, path))
    progress = Progress(len(todo))
    pending = []
    for case, c, key, config, path in todo:
        if path.exists() and not force:
            try:
                results[key] = json.loads(path.read_text())
                progress.update(f'{case.name}/{c}', '(cached)')
                continue
            except (OSError, json.JSONDecodeError):
                pass
        pending.append((case, c, key, config, path))

    def store(key, config, path, record):
        record['key'] = key
        record['config'] = _jsonable({k: v for k, v in config.items() if k != 'robot'})
        tmp = path.with_suffix('.tmp')
        tmp.write_text(json.dumps(record))
        tmp.replace(path)
        results[key] = record

    work_dir = str(cache_dir / 'graph_runs')
    if jobs > 1 and mode == 'headless' and len(pending) > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(simulate, case.name, c, duration, mode, work_dir): (case, c, key, config, path)
                       for case, c, key, config, path in pending}
            for fut in as_completed(futures):
                case, c, key, config, path = futures[fut]
                store(key, config, path, _safe_result(fut.result, case, c, mode))
                progress.update(f'{case.name}/{c}', results[key]['status'])
    else:
        for case, c, key, config, path in pending:
            store(key, config, path, _safe_result(lambda: simulate(case.name, c, duration, mode, work_dir),  # noqa: B023
                                                  case, c, mode))
            progress.update(f'{case.name}/{c}', results[key]['status'])
    return [results[key] for _, _, key, _, _ in todo]


def _safe_result(call, case: Case, controller: str, mode: str) -> dict[str, Any]:
    try:
        return call()
    except (ConfigError, UnreachablePoseError) as exc:
        return {'case': case.name, 'controller': controller, 'mode': mode, 'status': 'error', 'reason': str(exc)}
    except Exception as exc:  # a bug, not a result: keep the matrix going but say so loudly
        traceback.print_exc()
        return {'case': case.name, 'controller': controller, 'mode': mode, 'status': 'error',
                'reason': f'{type(exc).__name__}: {exc}'}


# --- linear sampled-data check of the normal axis -------------------------------------------------
def normal_axis_spectral_radius(law: str, p: dict[str, Any], w: float, k: float, d: float, period: float,
                                model_scale: float = 1.0, alpha: float = 1.0) -> float:
    """Spectral radius of the normal-axis loop linearised at a contact equilibrium (< 1: stable).

    Plant between samples (continuous, RK4): ÿ = u_k - w (k y + d ẏ), y = penetration deviation,
    w = e_n^T J_a M^-1 J^T e_n; the sensor samples F_k = k y_k + d ẏ_k through a first-order filter
    f_k = f_(k-1) + alpha (F_k - f_(k-1)); integrators z_(k+1) = z_k - T f_k are used at k+1 as in
    BoundedIntegrator. u_k is each law's normal-axis command (the part through the controller's
    inverse dynamics scaled by model_scale = M_hat / M), with the measured-force cancellation
    J^T F giving + w f_k where a law has it. Admittance = impedance here (ideal inner loop).
    """
    s, n = model_scale, 1

    def command(y, v, f, z):
        if law == 'hybrid_thesis':
            return -w * 10.0 * f - s * 40.0 * v + w * f  # Table A.3 K_fp = 10, K_fd = 40 (4.32)
        if law == 'yoshikawa':
            return -s * p['K_fd'][n] * v + w * (-p['K_fP'][n] * f + p['K_fI'][n] * z)
        if law == 'raibert_craig':
            return w * (-p['D_f'][n] * v - p['K_fP'][n] * f + p['K_fI'][n] * z)
        if law == 'parallel':
            return s * (-p['K_D'][n] * v - p['K_P'][n] * y + p['K_P'][n] * (-p['C_P'][n] * f + p['C_I'][n] * z)) + w * f
        if law in ('impedance', 'admittance'):
            m, dd, kk = (p['M_d'], p['D_d'], p['K_d']) if law == 'impedance' else (p['M_a'], p['D_a'], p['K_a'])
            return s * (-dd[n] * v - kk[n] * y - f) / m[n] + w * f
        raise ValueError(law)

    def step(x):
        y, v, f_prev, z = x
        f = f_prev + alpha * (k * y + d * v - f_prev)
        z_next = z - period * f
        u = command(y, v, f, z_next)
        h = period / 40
        state = np.array([y, v])
        for _ in range(40):
            def deriv(q):
                return np.array([q[1], u - w * (k * q[0] + d * q[1])])
            k1 = deriv(state)
            k2 = deriv(state + h / 2 * k1)
            k3 = deriv(state + h / 2 * k2)
            k4 = deriv(state + h * k3)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.array([state[0], state[1], f, z_next])

    a = np.column_stack([step(e) for e in np.eye(4)])
    keep = [0, 1, 2] + ([3] if law in ('yoshikawa', 'raibert_craig', 'parallel') else [])
    return float(max(abs(np.linalg.eigvals(a[np.ix_(keep, keep)]))))


def margin_table(controllers: list[str]) -> list[str]:
    """Report lines: the linear check at the tuning pose for the default wall and the spring walls."""
    from hybrid_follower.controllers import tuning_inputs, tuning_rule, wall_stiffness_at
    tune = tuning_inputs()
    sc = load_scenario(tune['scenario'])
    rule = tuning_rule(ArmModel(sc.robot), sc, np.array(tune['contact_pose_guess'], dtype=float),
                       float(tune['integral_fraction']))
    w, period, wall = rule['w'], sc.control_period, sc.wall
    alpha = 1.0 - math.exp(-2 * math.pi * LPF_HZ * period)
    laws = [c for c in controllers if c != 'position']
    params = {c: controller_parameters(case_scenario(CASES[1], c, None).follower.control) for c in laws}

    def equilibrium_force(law, f_d):
        """Impedance/admittance press harder: F = F_d + K (y_l - y) with y_l on the wall plane, y_l - y = ρ(F)."""
        if law not in ('impedance', 'admittance'):
            return f_d
        kk = params[law]['K_d' if law == 'impedance' else 'K_a'][1]
        lo, hi = f_d, f_d + kk * wall.rho0
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if mid < f_d + kk * wall_stiffness_at(wall, mid)[0] else (lo, mid)
        return 0.5 * (lo + hi)

    rows = [('default wall, F = 10 N', None, 10.0, 1.0, 1.0), ('default wall, F = 20 N', None, 20.0, 1.0, 1.0),
            ('default wall, 20 N, model masses −10 %', None, 20.0, 0.9, 1.0),
            (f'default wall, 20 N, {LPF_HZ:g} Hz low-pass', None, 20.0, 1.0, alpha),
            ('spring wall k = 1e3, d = 50', 1e3, 20.0, 1.0, 1.0), ('spring wall k = 1e4, d = 50', 1e4, 20.0, 1.0, 1.0),
            ('spring wall k = 1e5, d = 50', 1e5, 20.0, 1.0, 1.0)]
    lines = ['## Linear sampled-data check of the normal axis', '',
             'Spectral radius of the normal-axis loop linearised at the contact equilibrium (T = 10 ms, w = '
             f'{w:.4f} 1/kg at the tuning pose; < 1 stable; model in `normal_axis_spectral_radius`). Impedance and '
             'admittance are evaluated at their own equilibrium force (they press harder than F_d on the default '
             'wall).', '', '| condition | ' + ' | '.join(laws) + ' |', '|---|' + '---|' * len(laws)]
    for label, k_sd, f_d, scale, alph in rows:
        cells = []
        for law in laws:
            if k_sd is None:
                k, d = wall_stiffness_at(wall, equilibrium_force(law, f_d))[1], 0.0
            else:
                k, d = k_sd, 50.0
            r = normal_axis_spectral_radius(law, params[law], w, k, d, period, scale, alph)
            cells.append(f'**{r:.3f}**' if r >= 1.0 else f'{r:.3f}')
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return lines + ['']


# --- report ---------------------------------------------------------------------------------------
def _fmt(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    if v is None:
        return '–'
    if isinstance(v, bool):
        return 'yes' if v else 'NO'
    v = float(v) * scale
    if not math.isfinite(v):
        return '–'
    if v != 0 and (abs(v) >= 10 ** digits or abs(v) < 10 ** -(digits - 1)):
        return f'{v:.2g}'
    return f'{v:.{digits}g}'


def _cell(rec: dict[str, Any], key: str, scale: float = 1.0, digits: int = 3) -> str:
    status = rec.get('status')
    if status in ('error', 'not_available'):
        return 'n/a'
    m = rec.get('metrics', {})
    if not m.get('finite', False):
        return '✗ diverged'
    text = _fmt(m.get(key), scale, digits)
    if not m.get('stable'):
        return f'✗ {text}'
    loss = m.get('contact_loss_fraction')
    return f'{text} ↯' if loss is not None and loss > CONTACT_LOSS_MARK else text


def _plots(records: list[dict[str, Any]], controllers: list[str], img_dir: Path, cases: list[Case]) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.lines
    import matplotlib.pyplot as plt

    img_dir.mkdir(parents=True, exist_ok=True)
    by = {(r['case'], r['controller']): r for r in records}
    names: list[str] = []
    case_names = [c.name for c in cases]
    nominal = 'circle_step' if 'circle_step' in case_names else case_names[0]

    def series(case, c):
        r = by.get((case, c))
        return None if r is None or 'series' not in r else r['series']

    palette = plt.get_cmap('tab10')
    color = {c: palette(CONTROLLER_ORDER.index(c) if c in CONTROLLER_ORDER else 9) for c in controllers}
    handles = [matplotlib.lines.Line2D([], [], color=color[c], label=c) for c in controllers]
    handles.append(matplotlib.lines.Line2D([], [], color='k', ls='--', label='$F_d$'))

    # 1. normal force and tangential error on the default scenario
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for c in controllers:
        s = series(nominal, c)
        if s is None:
            continue
        t = np.array(s['t'], dtype=float)
        axes[0].plot(t, np.array(s['f_n'], dtype=float), lw=0.9, color=color[c])
        axes[1].semilogy(t, np.maximum(np.array(s['e_tan'], dtype=float), 1e-7), lw=0.9, color=color[c])
    s = series(nominal, controllers[0])
    if s is not None:
        axes[0].plot(s['t'], s['f_d'], 'k--', lw=1.0)
    axes[0].set_ylim(-2, 60)
    axes[0].set_ylabel('normal force $F_y$ [N]')
    axes[1].set_ylabel('tangential sync error\n$|X_l - X|_{xz}$ [m]')
    axes[1].set_xlabel('t [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(handles=handles, fontsize=7, ncol=4, loc='upper left')
    fig.suptitle(f'{nominal}: all controllers')
    fig.tight_layout()
    name = f'force_sync_{nominal}.png'
    fig.savefig(img_dir / name, dpi=72)
    plt.close(fig)
    names.append(name)

    # 2. normal force in the perturbation families that change the contact most
    picks = [c for c in ('wall_k1e5', 'wall_far_5mm', 'noise_1N_lpf', 'friction_0.3') if c in case_names]
    if picks:
        fig, axes = plt.subplots(len(picks), 1, figsize=(8, 2.2 * len(picks)), sharex=True, squeeze=False)
        for ax, case in zip(axes[:, 0], picks, strict=True):
            for c in controllers:
                s = series(case, c)
                if s is not None:
                    ax.plot(s['t'], np.array(s['f_n'], dtype=float), lw=0.8, color=color[c])
            s = series(case, controllers[0])
            if s is not None:
                ax.plot(s['t'], s['f_d'], 'k--', lw=1.0)
            ax.set_ylim(-2, 60)
            ax.set_ylabel('$F_y$ [N]')
            missing = [c for c in controllers if series(case, c) is None]
            ax.set_title(next(cs.label for cs in cases if cs.name == case)
                         + (f' (diverged: {", ".join(missing)})' if missing else ''), fontsize=9)
            ax.grid(True, alpha=0.3)
        axes[0, 0].legend(handles=handles, fontsize=7, ncol=4, loc='upper left')
        axes[-1, 0].set_xlabel('t [s]')
        fig.tight_layout()
        name = 'force_perturbations.png'
        fig.savefig(img_dir / name, dpi=72)
        plt.close(fig)
        names.append(name)

    # 3. heat map: normal-force RMS error, all cases x controllers (grey = unstable)
    if len(cases) > 2:
        data = np.full((len(cases), len(controllers)), np.nan)
        for i, case in enumerate(cases):
            for j, c in enumerate(controllers):
                r = by.get((case.name, c))
                m = (r or {}).get('metrics', {})
                if m.get('stable') and m.get('normal_force_rms_error_N') is not None:
                    data[i, j] = m['normal_force_rms_error_N']
        fig, ax = plt.subplots(figsize=(8, 0.32 * len(cases) + 1.5))
        cmap = plt.get_cmap('viridis').copy()
        cmap.set_bad('0.75')
        im = ax.imshow(np.log10(np.maximum(data, 1e-3)), aspect='auto', cmap=cmap, vmin=-2, vmax=1.5)
        ax.set_xticks(range(len(controllers)), controllers, rotation=30, ha='right', fontsize=8)
        ax.set_yticks(range(len(cases)), [c.name for c in cases], fontsize=8)
        for i in range(len(cases)):
            for j in range(len(controllers)):
                txt = '✗' if np.isnan(data[i, j]) else f'{data[i, j]:.2g}'
                ax.text(j, i, txt, ha='center', va='center', fontsize=6, color='w' if not np.isnan(data[i, j]) else 'k')
        fig.colorbar(im, ax=ax, label='log10 normal-force RMS error [N]')
        ax.set_title('normal-force RMS error after 5 s (grey ✗: unstable)', fontsize=9)
        fig.tight_layout()
        name = 'force_error_map.png'
        fig.savefig(img_dir / name, dpi=72)
        plt.close(fig)
        names.append(name)
    return names


def write_report(records: list[dict[str, Any]], cases: list[Case], controllers: list[str], out_dir: Path,
                 argv: list[str], quick: bool, duration: float | None, mode: str) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    img_dir = out_dir / 'img'
    for old in img_dir.glob('*.png') if img_dir.exists() else []:
        old.unlink()
    images = _plots(records, controllers, img_dir, cases)
    by = {(r['case'], r['controller']): r for r in records}
    lines = [
        '# Controller comparison (generated)',
        '',
        f'Generated by `{" ".join(["python scripts/compare.py", *argv])}`' + f' ({mode}'
        + (f', duration {duration:g} s' if duration else '') + (', quick subset' if quick else '') + ').',
        'Do not edit: re-run the script. Discussion: [docs/comparison.md](../docs/comparison.md).',
        '',
        'Gains: `config/controllers.yaml`, tuned once on the default scenario by the rule stated there',
        '(Table A.3 position loops everywhere; the thesis\'s force loop matched in damping and contact',
        'bandwidth at 10 N on the default wall; integral corners at 5 rad/s). `hybrid_thesis` and',
        '`position` use Table A.3 itself.',
        '',
        'Metrics (t ≥ 5 s unless stated; the 1 s after a step in F_d excluded from force errors):',
        '*F rms / F max*: normal-force error F_d − F_y; *overshoot*: largest F_y within 1 s of first',
        'contact (F_y ≥ 10 % of F_d) above F_d, in % of F_d; *settle*: time from first contact until',
        'F_y stays within ±5 % of F_d (up to the next step of F_d; – = never); *sync*: RMS of the',
        'tangential (x, z) error against the leader\'s *measured* pose; *orient*: RMS orientation error;',
        f'*stable*: finite, no divergence, tangential error < {STABLE_MAX_TANGENTIAL_M * 1e3:g} mm and',
        f'|F_y| < {STABLE_MAX_FORCE_N:g} N after 5 s. ✗ marks an unstable run (its number is shown when finite);',
        f'↯ a bounded run that loses contact > {CONTACT_LOSS_MARK * 100:g} % of the time after 5 s (a limit cycle:',
        'bouncing on the wall); *loss*: that share of time.',
        '',
    ]
    nominal_cases = [c for c in cases if c.family == 'nominal'] or cases[:1]
    for case in nominal_cases:
        lines += [f'## {case.label}', '',
                  '| controller | F rms [N] | F max [N] | overshoot [%] | settle [s] | sync rms [mm] | '
                  'sync max [mm] | orient [mrad] | peak F [N] | loss [%] | stable |',
                  '|---|---|---|---|---|---|---|---|---|---|---|']
        for c in controllers:
            r = by.get((case.name, c), {})
            if r.get('status') in ('error', 'not_available', None):
                lines.append(f'| {c} | n/a ({r.get("reason", "not run")}) ||||||||||')
                continue
            m = r['metrics']
            lines.append('| ' + ' | '.join([
                c, _fmt(m.get('normal_force_rms_error_N')), _fmt(m.get('normal_force_max_error_N')),
                _fmt(m.get('first_contact_overshoot_pct'), digits=3), _fmt(m.get('force_settling_time_s')),
                _fmt(m.get('tangential_sync_rms_m'), 1e3), _fmt(m.get('tangential_sync_max_m'), 1e3),
                _fmt(m.get('orientation_rms_rad'), 1e3), _fmt(m.get('peak_force_N')),
                _fmt(m.get('contact_loss_fraction'), 100.0),
                'yes' if m.get('stable') else f'NO ({m.get("unstable_reason")})']) + ' |')
        lines.append('')
    others = [c for c in cases if c not in nominal_cases]
    for title, key, scale in (('Normal-force RMS error [N] (t ≥ 5 s)', 'normal_force_rms_error_N', 1.0),
                              ('Tangential synchronization RMS error against the leader [mm] (t ≥ 5 s)',
                               'tangential_sync_rms_m', 1e3),
                              ('First-contact overshoot [% of F_d]', 'first_contact_overshoot_pct', 1.0)):
        lines += [f'## {title}', '', '| case | ' + ' | '.join(controllers) + ' |',
                  '|---|' + '---|' * len(controllers)]
        for case in nominal_cases + others:
            lines.append(f'| {case.label} | ' + ' | '.join(_cell(by.get((case.name, c), {}), key, scale)
                                                           for c in controllers) + ' |')
        lines.append('')
    lag = [c for c in cases if c.name == 'leader_lag']
    if lag:
        r0 = next((by[(lag[0].name, c)] for c in controllers if (lag[0].name, c) in by
                   and by[(lag[0].name, c)].get('metrics', {}).get('leader_lag_rms_m') is not None), None)
        if r0:
            lines += [f'Leader lag case: the leader itself is {r0["metrics"]["leader_lag_rms_m"] * 1e3:.3g} mm RMS '
                      'off its own reference; the sync errors above are measured against the leader, not X_d.', '']
    if len(cases) > 2:
        lines += margin_table(controllers)
    for img in images:
        lines += [f'![{img}](img/{img})', '']
    unstable = [r for r in records if r.get('status') == 'unstable']
    if unstable:
        lines += ['## Unstable runs', '']
        for r in unstable:
            lines.append(f'- {r["case"]} / {r["controller"]}: {r.get("metrics", {}).get("unstable_reason")}')
        lines.append('')
    path = out_dir / 'comparison.md'
    path.write_text('\n'.join(lines))
    return path


# --- command line -------------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--mode', choices=('headless', 'lockstep'), default='headless',
                   help='headless (default): in-process loop; lockstep: the ROS node graph where possible')
    p.add_argument('--quick', action='store_true',
                   help=f'small subset: every controller on {", ".join(QUICK_CASES)}, {QUICK_DURATION_S:g} s')
    p.add_argument('--controllers', default=None, help=f'comma-separated subset of {", ".join(CONTROLLER_ORDER)}')
    p.add_argument('--cases', default=None, help='comma-separated subset of: ' + ', '.join(c.name for c in CASES))
    p.add_argument('--duration', type=float, default=None, help='override every scenario duration [s]')
    p.add_argument('--out', type=Path, default=None,
                   help='report folder (default: report/; with --quick: runs/compare-quick/, so a smoke run '
                        'never overwrites the committed report)')
    p.add_argument('--cache', type=Path, default=ROOT / 'runs' / 'compare_cache',
                   help='per-run JSON cache folder (default: runs/compare_cache/)')
    p.add_argument('--jobs', type=int, default=1, help='parallel worker processes for headless runs (default 1)')
    p.add_argument('--force', action='store_true', help='ignore the cache and re-run everything')
    p.add_argument('--list', action='store_true', help='list cases and controllers and exit')
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(raw)
    if args.list:
        for c in CASES:
            print(f'{c.name:22s} {c.family:20s} {c.label}')
        print('controllers:', ', '.join(CONTROLLER_ORDER))
        return 0
    controllers = list(CONTROLLER_ORDER)
    if args.controllers:
        controllers = [c.strip() for c in args.controllers.split(',') if c.strip()]
        bad = [c for c in controllers if c not in ALL_CONTROLLERS]
        if bad:
            print(f'error: unknown controller {bad[0]!r} (choose from {", ".join(CONTROLLER_ORDER)})', file=sys.stderr)
            return 2
    names = [c.name for c in CASES]
    selected = list(QUICK_CASES) if args.quick else names
    if args.cases:
        selected = [c.strip() for c in args.cases.split(',') if c.strip()]
        bad = [c for c in selected if c not in names]
        if bad:
            print(f'error: unknown case {bad[0]!r} (see --list)', file=sys.stderr)
            return 2
    cases = [c for c in CASES if c.name in selected]
    duration = args.duration if args.duration is not None else (QUICK_DURATION_S if args.quick else None)
    if args.mode == 'lockstep' and args.jobs > 1:
        print('note: lockstep runs one graph at a time (--jobs ignored)', file=sys.stderr)
    print(f'{len(cases)} cases x {len(controllers)} controllers = {len(cases) * len(controllers)} runs '
          f'({args.mode}); cache {args.cache}; gains {controllers_file()}', file=sys.stderr)
    records = run_matrix(cases, controllers, duration, args.mode, args.cache, max(1, args.jobs), args.force)
    out = args.out or (ROOT / 'runs' / 'compare-quick' if args.quick else ROOT / 'report')
    report = write_report(records, cases, controllers, out, raw, args.quick, duration, args.mode)
    summary = args.cache / ('summary-quick.json' if args.quick else 'summary.json')
    summary.write_text(json.dumps([{k: v for k, v in r.items() if k not in ('series', 'config')} for r in records],
                                  indent=1, default=str) + '\n')
    errors = [r for r in records if r.get('status') == 'error']
    n_unstable = sum(r.get('status') == 'unstable' for r in records)
    print(f'report: {report} ({n_unstable} unstable runs); per-run metrics: {summary}', file=sys.stderr)
    if errors:
        for r in errors:
            print(f'error: {r["case"]}/{r["controller"]}: {r.get("reason")}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
