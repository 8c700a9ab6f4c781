"""The report's pass/fail marks are computed from the metrics (a changed metric flips a mark)."""

import json

from hybrid_analysis.analysis import compute_metrics, write_run_outputs
from hybrid_analysis.report import check_scenario, write_report
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import load_scenario


def run(name, folder, duration=7.0):
    sc = load_scenario(name).with_duration(duration)
    ts = HeadlessSimulation(sc).run()
    metrics = compute_metrics(ts, sc, mode='headless', wall_time_s=1.0)
    write_run_outputs(ts, sc, folder / name, metrics, plots=name == 'circle_step')
    return sc, ts, metrics


def test_marks_follow_the_metrics(tmp_path):
    sc, ts, m = run('const_step', tmp_path)
    assert all(ok for _, ok, _ in check_scenario('const_step', m, ts, sc))
    worse = dict(m, force_error_rms_N=5.0, first_contact_time_s=None)
    marks = {text: ok for text, ok, _ in check_scenario('const_step', worse, ts, sc)}
    assert not marks['force converges to F_d (constant position)']
    assert not marks['force spike at first impact']


def test_report_written_with_summary_and_figures(tmp_path):
    runs = tmp_path / 'runs'
    for name in ('circle_step', 'circle_zero_force'):
        run(name, runs)
    index = write_report(runs, tmp_path / 'report')
    text = index.read_text()
    assert '| circle_step | 5.6 | PASS' in text and '| circle_zero_force |' in text
    assert (tmp_path / 'report' / 'img' / 'system.png').stat().st_size > 10_000
    assert (tmp_path / 'report' / 'img' / 'circle_step_errors_force.png').exists()
    assert (tmp_path / 'report' / 'img' / 'system.gif').read_bytes()[:6] in (b'GIF87a', b'GIF89a')
    assert '[Animation](img/system.gif)' in text
    # a failing metric is reported as FAIL, not hidden
    metrics_file = runs / 'circle_zero_force' / 'metrics.json'
    m = json.loads(metrics_file.read_text())
    m['first_contact_time_s'] = 1.0
    metrics_file.write_text(json.dumps(m))
    again = write_report(runs, tmp_path / 'report2', animation=False).read_text()  # the marks only: no GIF
    assert '| circle_zero_force | 5.9, 5.10 | FAIL' in again and 'Animation' not in again
