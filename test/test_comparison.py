"""The controller comparison engine (hybrid_analysis.comparison, command line scripts/compare.py): the quick
matrix writes its report and reuses its cache, a diverging plant is a result, the comparison metrics match
their definitions, and the normal-axis margin model is the stability tool's model for the thesis's law."""

import math

import numpy as np
import pytest
from arm_sim.plant import PlantDivergedError
from hybrid_analysis.analysis import COL
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import load_scenario

from hybrid_analysis import comparison as compare
from hybrid_analysis import stability


def run(sc, **kwargs):
    ts = HeadlessSimulation(sc, **kwargs).run()
    assert np.all(np.isfinite(ts))
    return ts


def test_compare_quick_writes_the_report_and_uses_its_cache(tmp_path, capsys):
    args = ['--quick', '--out', str(tmp_path / 'report'), '--cache', str(tmp_path / 'cache')]
    assert compare.main(args) == 0
    text = (tmp_path / 'report' / 'comparison.md').read_text()
    for law in ('hybrid_thesis', 'raibert_craig', 'yoshikawa', 'parallel', 'impedance', 'admittance', 'position'):
        assert f'| {law} |' in text
    images = list((tmp_path / 'report' / 'img').glob('*.png'))
    assert images and sum(p.stat().st_size for p in images) < 1_000_000
    runs = len(compare.QUICK_CASES) * len(compare.CONTROLLER_ORDER)  # 14 before parallel_selected, hybrid_robust
    assert len(list((tmp_path / 'cache').glob('*.json'))) >= runs
    capsys.readouterr()
    assert compare.main(args) == 0
    err = capsys.readouterr().err
    assert err.count('(cached)') == runs


def test_a_diverging_plant_is_an_unstable_result_not_a_crash(monkeypatch):
    def boom(self, steps=None):
        raise PlantDivergedError('plant state became non-finite')

    monkeypatch.setattr(HeadlessSimulation, 'run', boom)
    rec = compare.simulate('circle_step', 'impedance', 1.0, 'headless', '/tmp')
    assert rec['status'] == 'unstable' and rec['metrics']['stable'] is False
    assert 'PlantDivergedError' in rec['metrics']['unstable_reason']


def test_comparison_metrics_match_their_definitions():
    """Overshoot, settling and the error RMS on a synthetic record with known answers."""
    sc = load_scenario('const_step').with_duration(10.0)
    ts = run(sc)
    m = compare.comparison_metrics(ts, sc)
    t, fy, fd = ts[:, 0], ts[:, COL['fy']], ts[:, COL['fdy']]
    k0 = int(np.argmax(fy >= 1.0))
    window = (t >= t[k0]) & (t <= t[k0] + 1.0)
    assert m['first_contact_overshoot_pct'] == pytest.approx((fy[window].max() - 10.0) / 10.0 * 100.0)
    assert m['stable'] and m['finite']
    keep = t >= 6.0
    assert m['normal_force_rms_error_N'] == pytest.approx(math.sqrt(np.mean((fd[keep] - fy[keep]) ** 2)))
    st = m['force_settling_time_s']
    assert st is not None and np.all(np.abs(fy[(t >= t[k0] + st) & (t < 5.0)] - 10.0) <= 0.5)
    assert np.abs(fy[int(np.searchsorted(t, t[k0] + st)) - 1] - 10.0) > 0.5


@pytest.mark.parametrize(('w', 'k', 'd'), [(0.17, 1e4, 50.0), (0.3, 3e3, 0.0), (0.17, 1e5, 50.0)])
def test_margin_model_of_the_thesis_law_is_the_stability_tools_model(w, k, d):
    """Without filter and model error the comparison's normal-axis loop of hybrid_thesis is the stability
    tool's delay-free sampled force axis (one plant model, one discretisation): same spectral radius."""
    rho = compare.normal_axis_spectral_radius('hybrid_thesis', {}, w, k, d, 0.01)
    expected = stability.spectral_radius(
        stability.force_axis_discrete_matrix(w, stability.THESIS_KFP, stability.THESIS_KFD, k, d, 0.01)
    )
    assert rho == pytest.approx(expected, rel=1e-12)
    # and it depends on what it models: a 20 Hz low-pass on the force changes the loop
    assert abs(compare.normal_axis_spectral_radius('hybrid_thesis', {}, w, k, d, 0.01, alpha=0.7) - rho) > 1e-3


def test_every_case_builds_for_every_column_and_the_new_cases_run():
    """Every case's scenario builds for every column (variants included); a stiff delayed wall and the tool case
    run and give the true-force figures of the targets."""
    for case in compare.CASES:
        for column in compare.CONTROLLER_ORDER:
            sc = compare.case_scenario(case, column, 1.0)
            assert sc.follower.control.controller == compare.cases.law_of(column)
    sel = compare.case_scenario(compare.cases.case_by_name('circle_step'), 'parallel_selected', 1.0)
    assert sel.follower.control.controller_params == {'force_axes': 'selection_force'}
    delayed = compare.case_scenario(compare.cases.case_by_name('wall_k1e4_delay2'), 'hybrid_thesis', 1.0)
    assert delayed.sensor.delay_steps == 2 and delayed.wall.stiffness == 1e4
    tool = compare.case_scenario(compare.cases.case_by_name('tool_bias'), 'hybrid_thesis', 1.0)
    assert tool.sensor.tool.mass == 1.0 and list(tool.sensor.bias) == compare.cases.BIAS
    for name in ('wall_k1e4_delay1', 'tool_bias'):
        rec = compare.simulate(name, 'hybrid_thesis', 2.0, 'headless', '/tmp')
        m = rec['metrics']
        assert m['finite'] and m['peak_force_ratio'] is not None and 'converging' in m
    # the true force is the wall's, not the reading: with the tool and bias they differ
    sc = compare.case_scenario(compare.cases.case_by_name('tool_bias'), 'hybrid_thesis', 2.0)
    ts = run(sc)
    f_true = compare.metrics.true_contact_forces(ts, sc)
    assert np.nanmax(np.abs(f_true - ts[:, COL['fy']])) > 1.0
