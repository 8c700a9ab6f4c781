"""The force-axis gain schedule of hybrid_robust against the stability tool (hybrid_analysis.stability)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hybrid_analysis.stability import ContactSpec, force_axis_discrete_matrix, simulate_force_axis, spectral_radius
from hybrid_analysis.stability import model as stability_model
from hybrid_follower.gain_schedule import ScheduleSpec, build_schedule, compute_schedule, loop_matrices

from hybrid_common import force_axis
from hybrid_follower import gain_schedule

W0 = 0.176329  # the schedule's w0 (config/controllers.yaml hybrid_robust.schedule_mobility)


def test_stability_model_reexports_the_moved_force_axis_model():
    for name in stability_model.__all__:
        assert getattr(stability_model, name) is getattr(force_axis, name)


def test_batched_matrices_equal_the_integral_matrix_and_reduce_to_the_thesis_loop():
    kfp, kfd, kfi = np.array([10.0, 0.8]), np.array([40.0, 5.0]), np.array([0.0, 5.0])
    for delay in (0, 2):
        batch = loop_matrices(W0, 1e5, 50.0, 0.01, delay, kfp, kfd, kfi)
        for i in range(2):
            ref = force_axis.force_axis_integral_matrix(W0, kfp[i], kfd[i], kfi[i], 1e5, 50.0, 0.01, delay)
            assert np.allclose(batch[i], ref, rtol=1e-12, atol=1e-12)
        n = 2 * (delay + 1)
        assert np.allclose(batch[0][:n, :n], force_axis_discrete_matrix(W0, 10.0, 40.0, 1e5, 50.0, 0.01, delay))


@pytest.fixture(scope='module')
def schedule():
    return build_schedule(ScheduleSpec(mobility=W0, damping=50.0))


def test_schedule_is_stable_at_the_operating_point_over_the_issue_range(schedule):
    """Nominal (w0, k, d = 50) spectral radius of the scheduled loop (integral included): <= 0.95 for k in
    1e3..1e5 with D = 0..2, < 1 up to 1e6 with D = 0, 1 and 2 (the stiff end: K_fp = 1, the force not fed
    back, and a slow integral; 0.997 there, docs/robust_law.md)."""
    for delay in (0, 1, 2):
        for k in np.geomspace(1e3, 1e6, 7):
            kfp, kfd, kfi = schedule.gains(k, delay)
            rho = spectral_radius(force_axis.force_axis_integral_matrix(W0, kfp, kfd, kfi, k, 50.0, 0.01, delay))
            if k <= 1.01e5:
                assert rho <= 0.95, (k, delay, rho)
            assert rho < 1.0, (k, delay, rho)


def test_design_box_covers_what_a_bin_serves():
    """The lookup serves k̂ within 10^(1 / (2 points_per_decade)) of a bin; a box narrower than that is refused,
    and the stated margin (dense over the box) bounds the radius at the edges of what each bin serves."""
    with pytest.raises(ValueError, match='stiffness_spread'):
        ScheduleSpec(mobility=W0, points_per_decade=3, stiffness_spread=1.4)
    spec = ScheduleSpec(mobility=W0, damping=50.0)
    table = build_schedule(spec)
    c = spec.bin_coverage
    for delay in (0, 1):
        for col in range(table.stiffness.size):
            k_i = float(table.stiffness[col])
            for k in (k_i / c * 1.0001, k_i * c / 1.0001):
                assert table.index(k, delay) == (delay, col)
                kfp, kfd, kfi = table.gains(k, delay)
                for w in (W0 / spec.mobility_spread, W0 * spec.mobility_spread):
                    rho = spectral_radius(force_axis.force_axis_integral_matrix(w, kfp, kfd, kfi, k, 0.0, 0.01, delay))
                    assert rho <= table.radius[delay, col] + 1e-9, (delay, k, w)


def _decay_per_period(r: dict, force_desired: float) -> float:
    err = np.abs(r['force'] - force_desired)
    n = len(err) // 2
    a, b = err[:n].max(), err[n:].max()
    return float((b / a) ** (1.0 / n)) if a > 0 else 0.0


@pytest.mark.parametrize('k', [1e4, 1e5])
def test_predicted_radius_matches_measured_decay_on_both_sides(schedule, k):
    """The proportional part of the scheduled gains (K_fi = 0, the stability tool's loop) decays at the predicted
    rate; Table A.3's gains on the same wall grow at theirs (k = 1e5) or decay (k = 1e4)."""
    kfp, kfd, _ = schedule.gains(k, 0)
    wall = ContactSpec('spring_damper', k, 50.0)
    fd = 10.0
    for gains in ((kfp, kfd), (10.0, 40.0)):
        rho = spectral_radius(force_axis_discrete_matrix(W0, gains[0], gains[1], k, 50.0))
        r = simulate_force_axis(W0, gains[0], gains[1], wall, fd, 0.4, fd / k * 1.02, 0.0)
        measured = _decay_per_period(r, fd)
        if rho < 0.97:
            assert measured < 1.0 and abs(measured - rho) < 0.08, (gains, rho, measured)
        elif rho > 1.03:
            assert measured > 1.0, (gains, rho, measured)


# --- the disk cache ---------------------------------------------------------------------------------

SMALL = ScheduleSpec(mobility=W0, k_min=1e3, k_max=1e4, points_per_decade=1, stiffness_spread=3.2, max_delay=0)
"""Two entries: quick to compute."""


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(gain_schedule.CACHE_DIR_ENV, str(tmp_path / 'cache'))
    build_schedule.cache_clear()
    yield tmp_path / 'cache'
    build_schedule.cache_clear()


def _tables_equal(a, b) -> bool:
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in gain_schedule.TABLE_ARRAYS)


def test_a_cached_table_is_the_computed_one_and_is_read_not_recomputed(cache_dir, monkeypatch):
    built = build_schedule(SMALL)
    files = list(cache_dir.glob('*.npz'))
    assert [f.name for f in files] == [f'{gain_schedule.schedule_key(SMALL)}.npz']
    assert _tables_equal(built, compute_schedule(SMALL))  # bit for bit
    build_schedule.cache_clear()  # a new process: nothing in memory

    def no_compute(*_args):
        raise AssertionError('recomputed although cached')

    monkeypatch.setattr(gain_schedule, 'compute_schedule', no_compute)
    loaded = build_schedule(SMALL)
    assert _tables_equal(loaded, built) and loaded.spec == SMALL and not loaded.kfp.flags.writeable


def test_a_damaged_or_foreign_cache_file_is_rebuilt(cache_dir):
    path = cache_dir / f'{gain_schedule.schedule_key(SMALL)}.npz'
    reference = compute_schedule(SMALL)
    cache_dir.mkdir(parents=True)
    for damage in (b'not an npz', None):
        if damage is None:  # a valid file of another table (one entry more) under this key
            other = compute_schedule(dataclasses.replace(SMALL, k_max=1e5))
            np.savez(path, **{n: getattr(other, n) for n in gain_schedule.TABLE_ARRAYS})
        else:
            path.write_bytes(damage)
        build_schedule.cache_clear()
        assert _tables_equal(build_schedule(SMALL), reference)
        assert _tables_equal(gain_schedule._load_table(path, SMALL, reference.stiffness), reference)  # replaced


def test_the_key_follows_the_spec_and_an_empty_folder_setting_disables_the_disk_cache(tmp_path, monkeypatch):
    assert gain_schedule.schedule_key(SMALL) != gain_schedule.schedule_key(dataclasses.replace(SMALL, damping=40.0))
    monkeypatch.setenv(gain_schedule.CACHE_DIR_ENV, '')
    assert gain_schedule.schedule_cache_dir() is None
    monkeypatch.delenv(gain_schedule.CACHE_DIR_ENV)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert gain_schedule.schedule_cache_dir() == tmp_path / 'hybrid_force_sync' / 'gain_schedule'
