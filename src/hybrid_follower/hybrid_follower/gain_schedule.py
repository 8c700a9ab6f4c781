"""The force-axis gain schedule of ``hybrid_robust``: (K_fp, K_fd, K_fi) over wall stiffness × force delay.

The scheduled loop is the sampled force axis of :mod:`hybrid_common.force_axis` with a force integral
(:func:`hybrid_common.force_axis.force_axis_integral_matrix`, the law's R.4 on the normal):

    v_k = w K_fp (F_ref - F_{k-D} + K_fi z_k) + w F_{k-D} - K_fd ẏ_k,   z_{k+1} = z_k + T (F_ref - F_{k-D}),

on a Kelvin-Voigt wall (k, d), the arm's mobility w = e_n^T W e_n, period T, the force D periods old.

Rule (stated once, applied to every table entry; never per case): at each grid stiffness k_i and delay D
choose the gains that minimise the *worst* spectral radius over the uncertainty box
w ∈ {w0 / w_spread, w0, w0 · w_spread} × k ∈ {k_i / k_spread, k_i, k_i · k_spread} × d ∈ {d_min, d}, in two
stages: (K_fp, K_fd) on a log grid with the integral off (K_fp = 1, the force not fed back, included;
K_fp ≤ ``kfp_max``, Table A.3's 10: never stiffer than the thesis), then K_fi on its grid with those fixed.
The law looks an entry up by nearest log-stiffness (it serves k within 10^(±1 / (2 points_per_decade)) of
k_i; ``stiffness_spread`` must cover that, the rest of it is the estimate's error) and by delay (delays
beyond the table use its last row). The stated margin (``GainSchedule.radius``) is the worst radius of the
chosen gains over the box sampled densely (:data:`VERIFY_POINTS`), not only at its corners. The table is
built at construction (5 s idle on this 2-core machine, 11 s loaded), cached per parameter set in the process
and on disk (:func:`schedule_cache_dir`): a follower node, a sweep worker or a test process then loads it in
milliseconds. A cached table is the computed one bit for bit; its key covers the spec, this module's and
:mod:`hybrid_common.force_axis`'s source and numpy's version, so a change to the rule never reads an old one.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybrid_common.force_axis import check_delay, check_positive, plant_discretisation


@dataclass(frozen=True)
class ScheduleSpec:
    """What the schedule is designed for (the ``hybrid_robust.schedule`` parameters)."""

    mobility: float = 0.17  # w0 [1/kg]: e_n^T W e_n at the tuning point (0.1763 at circle_step's X_c)
    mobility_spread: float = 1.25  # w in [w0 / s, w0 s]: the workspace and a ±20 % model
    stiffness_spread: float = 1.4  # k in [k_i / s, k_i s]: the bin's 10^(1/8) = 1.334 and 5 % estimate error
    damping: float = 50.0  # wall damping d [N s/m] (the comparison's spring_damper walls)
    damping_min: float = 0.0  # the box's other damping (the repulsive field has none)
    period: float = 0.01  # T [s]
    k_min: float = 1e2  # table range [N/m]
    k_max: float = 1e7
    points_per_decade: int = 4
    max_delay: int = 2  # rows D = 0 .. max_delay
    kfp_max: float = 10.0
    kfd_max: float = 80.0

    def __post_init__(self) -> None:
        for name in ('mobility', 'damping', 'damping_min', 'period', 'k_min', 'k_max', 'kfp_max', 'kfd_max'):
            check_positive(getattr(self, name), f'hybrid_robust.schedule.{name}', allow_zero=name.startswith('damping'))
        for name in ('mobility_spread', 'stiffness_spread'):
            if not getattr(self, name) >= 1.0:
                raise ValueError(f'hybrid_robust.schedule.{name}: expected a factor >= 1, got {getattr(self, name)}')
        if not self.k_min < self.k_max:
            raise ValueError(f'hybrid_robust.schedule: k_min {self.k_min} must be below k_max {self.k_max}')
        if not 1 <= self.points_per_decade <= 20:
            raise ValueError(f'hybrid_robust.schedule.points_per_decade: expected 1..20, got {self.points_per_decade}')
        check_delay(self.max_delay)
        if self.stiffness_spread < self.bin_coverage:
            raise ValueError(
                f'hybrid_robust.schedule.stiffness_spread: {self.stiffness_spread} does not cover the stiffness a '
                f'bin serves (factor {self.bin_coverage:.4g} at {self.points_per_decade} points per decade)'
            )

    @property
    def bin_coverage(self) -> float:
        """The factor 10^(1 / (2 points_per_decade)): a bin serves k̂ in [k_i / factor, k_i · factor]."""
        return 10.0 ** (0.5 / self.points_per_decade)


def loop_matrices(
    w: float, k: float, d: float, period: float, delay: int, kfp: np.ndarray, kfd: np.ndarray, kfi: np.ndarray
) -> np.ndarray:
    """The closed-loop matrices of :func:`hybrid_common.force_axis.force_axis_integral_matrix` for arrays of
    gains (stacked, shape (N, 2 (D + 1) + 1, same)); entry i equals that function at (kfp[i], kfd[i], kfi[i])."""
    phi, gam = plant_discretisation(w, k, d, period)
    kfp, kfd, kfi = (np.asarray(v, dtype=float).ravel() for v in (kfp, kfd, kfi))
    count, n = kfp.size, 2 * (delay + 1) + 1
    a = np.zeros((count, n, n))
    a[:, :2, :2] = phi
    force_row = (w * (1.0 - kfp))[:, None] * np.array([k, d])
    a[:, :2, 2 * delay : 2 * delay + 2] += gam[None, :, None] * force_row[:, None, :]
    a[:, :2, 1] -= gam[None, :] * kfd[:, None]
    for i in range(delay):
        a[:, 2 * (i + 1) : 2 * (i + 2), 2 * i : 2 * i + 2] = np.eye(2)
    a[:, :2, n - 1] = gam[None, :] * (w * kfp * kfi)[:, None]
    a[:, n - 1, n - 1] = 1.0
    a[:, n - 1, 2 * delay] = -period * k
    a[:, n - 1, 2 * delay + 1] = -period * d
    return a


def worst_radius(
    spec: ScheduleSpec, k: float, delay: int, kfp: np.ndarray, kfd: np.ndarray, kfi: np.ndarray, dense: bool = False
) -> np.ndarray:
    """Per gain triple, the largest spectral radius over the uncertainty box of :class:`ScheduleSpec` at ``k``
    (its corners and centre; ``dense``: :data:`VERIFY_POINTS` per axis)."""
    worst = np.zeros(np.size(kfp))
    for w, kk, d in _box(spec, k, dense):
        a = loop_matrices(w, kk, d, spec.period, delay, kfp, kfd, kfi)
        worst = np.maximum(worst, np.abs(np.linalg.eigvals(a)).max(axis=1))
    return worst


VERIFY_POINTS = (5, 9, 3)
"""Samples of w, k and d (log, log, linear over the box) for the stated margin ``GainSchedule.radius``."""


def _box(spec: ScheduleSpec, k: float, dense: bool = False) -> list[tuple[float, float, float]]:
    """The (w, k, d) corners and centre of the uncertainty box at grid stiffness ``k`` (``dense``: a grid)."""
    w0, ws, ks = spec.mobility, spec.mobility_spread, spec.stiffness_spread
    n_w, n_k, n_d = VERIFY_POINTS if dense else (3, 3, 2)
    w_axis = np.geomspace(w0 / ws, w0 * ws, n_w)
    k_axis = np.geomspace(k / ks, k * ks, n_k)
    d_axis = np.linspace(spec.damping_min, spec.damping, n_d)
    return [(float(w), float(kk), float(d)) for w in w_axis for kk in k_axis for d in d_axis]


KFP_GRID = 13
"""Log-spaced K_fp candidates in [0.1, kfp_max], plus K_fp = 1 (with the force feed-forward of 4.29 the
contact force is then not fed back: the arm presses like a passive mass, stable on any damped wall)."""

KFD_RANGE = (0.05, 12)
"""(smallest K_fd [1/s], count): log-spaced K_fd candidates in [0.05, kfd_max]; the stiff walls need K_fd
far below Table A.3's 40 (its sampled term goes unstable near √(wk) T ≈ π, docs/stability.md)."""

KFI_CANDIDATES = (0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 15.0, 20.0, 30.0)
"""K_fi candidates [1/s] (the integral's corner: F_e's integral weighs K_fi F_e per second)."""


@dataclass(frozen=True)
class GainSchedule:
    """The precomputed table: gains and worst-case spectral radius per (log-stiffness bin, delay)."""

    spec: ScheduleSpec
    stiffness: np.ndarray  # grid k_i [N/m]
    kfp: np.ndarray  # (delays, points)
    kfd: np.ndarray
    kfi: np.ndarray
    radius: np.ndarray  # worst spectral radius of the chosen gains over the box, densely sampled (the margin)

    def index(self, stiffness: float, delay: int) -> tuple[int, int]:
        """(delay row, stiffness column) of the entry used for an estimated stiffness and delay."""
        row = min(max(int(delay), 0), self.kfp.shape[0] - 1)
        x = math.log10(max(stiffness, 1e-300) / self.spec.k_min) * self.spec.points_per_decade
        col = min(max(int(round(x)), 0), self.stiffness.size - 1)
        return row, col

    def gains(self, stiffness: float, delay: int) -> tuple[float, float, float]:
        """(K_fp, K_fd, K_fi) for the estimated stiffness [N/m] and delay [periods]."""
        r, c = self.index(stiffness, delay)
        return float(self.kfp[r, c]), float(self.kfd[r, c]), float(self.kfi[r, c])


def _design(spec: ScheduleSpec, k: float, delay: int) -> tuple[float, float, float, float]:
    """(K_fp, K_fd, K_fi, stated worst radius) of one table entry by the module's rule."""
    kfp_c = np.union1d(np.geomspace(0.1, spec.kfp_max, KFP_GRID), [1.0])
    kfd_c = np.geomspace(min(KFD_RANGE[0], spec.kfd_max), spec.kfd_max, KFD_RANGE[1])
    kfp, kfd = (g.ravel() for g in np.meshgrid(kfp_c, kfd_c, indexing='ij'))
    stage1 = _without_integrator(spec, k, delay, kfp, kfd)  # z (eigenvalue 1 without K_fi) left out
    i = int(np.argmin(stage1))
    kfi = np.asarray(KFI_CANDIDATES)
    stage2 = worst_radius(spec, k, delay, np.full(kfi.size, kfp[i]), np.full(kfi.size, kfd[i]), kfi)
    j = int(np.argmin(stage2))
    gains = (np.array([kfp[i]]), np.array([kfd[i]]), np.array([kfi[j]]))
    return float(kfp[i]), float(kfd[i]), float(kfi[j]), float(worst_radius(spec, k, delay, *gains, dense=True)[0])


def _without_integrator(spec: ScheduleSpec, k: float, delay: int, kfp: np.ndarray, kfd: np.ndarray) -> np.ndarray:
    worst = np.zeros(kfp.size)
    n = 2 * (delay + 1)
    for w, kk, d in _box(spec, k):
        a = loop_matrices(w, kk, d, spec.period, delay, kfp, kfd, np.zeros(kfp.size))
        worst = np.maximum(worst, np.abs(np.linalg.eigvals(a[:, :n, :n])).max(axis=1))
    return worst


CACHE_DIR_ENV = 'HYBRID_CACHE_DIR'
"""Where built tables are kept on disk (a folder; empty: no disk cache). Default: ``$XDG_CACHE_HOME`` or
``~/.cache``, then ``hybrid_force_sync/gain_schedule``."""

TABLE_ARRAYS = ('stiffness', 'kfp', 'kfd', 'kfi', 'radius')
"""The arrays of a :class:`GainSchedule`, as one cached ``.npz`` file holds them."""


def schedule_cache_dir() -> Path | None:
    """The disk cache's folder (:data:`CACHE_DIR_ENV`), None when disabled."""
    value = os.environ.get(CACHE_DIR_ENV)
    if value is not None:
        return Path(value) if value.strip() else None
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'hybrid_force_sync' / 'gain_schedule'


def schedule_key(spec: ScheduleSpec) -> str:
    """SHA-256 of what a table depends on: the spec, the rule's source (this module, the force axis) and numpy."""
    from hybrid_common import force_axis

    h = hashlib.sha256(json.dumps(dataclasses.asdict(spec), sort_keys=True).encode())
    for module in (sys.modules[__name__], force_axis):
        h.update(inspect.getsource(module).encode())
    h.update(np.__version__.encode())
    return h.hexdigest()


def _grid(spec: ScheduleSpec) -> np.ndarray:
    decades = math.log10(spec.k_max / spec.k_min)
    count = int(round(decades * spec.points_per_decade)) + 1
    return spec.k_min * 10.0 ** (np.arange(count) / spec.points_per_decade)


def _load_table(path: Path, spec: ScheduleSpec, grid: np.ndarray) -> GainSchedule | None:
    """The cached table at ``path``, or None if it is missing or not a table for ``spec`` (any defect)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: np.array(data[name], dtype=float) for name in TABLE_ARRAYS}
    except (OSError, ValueError, KeyError, EOFError):
        return None
    shape = (spec.max_delay + 1, grid.size)
    if not np.array_equal(arrays['stiffness'], grid):
        return None
    if any(arrays[n].shape != shape or not np.all(np.isfinite(arrays[n])) for n in TABLE_ARRAYS[1:]):
        return None
    return _frozen(spec, arrays)


def _store_table(path: Path, table: GainSchedule) -> None:
    """Write ``table`` to ``path`` atomically (a temporary file, then rename); a folder that cannot be written
    leaves the table uncached (it is only a cache)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix='.tmp')
        try:
            with os.fdopen(fd, 'wb') as out:
                np.savez(out, **{name: getattr(table, name) for name in TABLE_ARRAYS})
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError:
        pass


def _frozen(spec: ScheduleSpec, arrays: dict[str, np.ndarray]) -> GainSchedule:
    for arr in arrays.values():
        arr.setflags(write=False)
    return GainSchedule(spec, arrays['stiffness'], arrays['kfp'], arrays['kfd'], arrays['kfi'], arrays['radius'])


@functools.lru_cache(maxsize=8)
def build_schedule(spec: ScheduleSpec) -> GainSchedule:
    """The table of :class:`GainSchedule` for ``spec`` by the module's rule (cached per ``spec`` in the process
    and on disk, see the module docstring)."""
    grid = _grid(spec)
    folder = schedule_cache_dir()
    path = None if folder is None else folder / f'{schedule_key(spec)}.npz'
    if path is not None and (cached := _load_table(path, spec, grid)) is not None:
        return cached
    table = compute_schedule(spec, grid)
    if path is not None:
        _store_table(path, table)
    return table


def compute_schedule(spec: ScheduleSpec, grid: np.ndarray | None = None) -> GainSchedule:
    """The table for ``spec`` by the module's rule, computed (no cache)."""
    grid = _grid(spec) if grid is None else grid
    shape = (spec.max_delay + 1, grid.size)
    kfp, kfd, kfi, radius = (np.empty(shape) for _ in range(4))
    for d in range(spec.max_delay + 1):
        for c, k in enumerate(grid):
            kfp[d, c], kfd[d, c], kfi[d, c], radius[d, c] = _design(spec, float(k), d)
    return _frozen(spec, {'stiffness': grid, 'kfp': kfp, 'kfd': kfd, 'kfi': kfi, 'radius': radius})
