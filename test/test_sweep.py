"""The sweep engine (hybrid_analysis.sweep): tasks on a local Dask cluster in task order, a failing case is an
error record and not fatal, results cached by key (a rerun is all cache hits), the comparison's cluster choice,
and the stability map's verdict on a known-stable and a known-unstable case of the stability tool.

One local cluster (2 worker processes) is shared by the module: starting one costs ~2 s, each worker's first
map case ~1 s more (imports)."""

import io
import math

import numpy as np
import pytest
from hybrid_analysis.comparison.runner import matrix_cluster
from hybrid_analysis.sweep import ClusterSpec, Progress, ResultCache, Task, dask_client, run_tasks
from hybrid_analysis.sweep.bench import bench_cases
from hybrid_analysis.sweep.map_sweep import MapGrid, map_tasks, run_map
from hybrid_analysis.sweep.stability_map import MapCase, classify_force, predicted_radius


@pytest.fixture(scope='module')
def client():
    with dask_client(ClusterSpec(workers=2)) as c:
        yield c


def quiet(n):
    return Progress(n, stream=io.StringIO())


def echo(i):
    return Task(f'echo{i}', f'echo {i}', dict, ({'status': 'ok', 'i': i},), {'n': i})


def test_tasks_run_on_the_cluster_in_task_order_and_a_failing_case_is_not_fatal(client):
    bad = Task('bad', 'not a mapping', dict, (5,))  # dict(5) raises TypeError on the worker
    tasks = [echo(3), bad, echo(1), echo(2), echo(1)]  # a repeated key runs once
    records = run_tasks(tasks, progress=quiet(4), client=client)
    assert [r.get('i') for r in records] == [3, None, 1, 2, 1]
    assert records[0] == {'n': 3, 'status': 'ok', 'i': 3, 'key': 'echo3'}
    assert records[1]['status'] == 'error' and 'TypeError' in records[1]['reason'] and records[1]['traceback']


def test_results_are_cached_by_key_and_errors_are_retried(tmp_path):
    cache = ResultCache(tmp_path)
    tasks = [echo(1), echo(2), Task('bad', 'bad', dict, (5,))]
    first = run_tasks(tasks, cache, ClusterSpec(inline=True), quiet(3))
    assert sorted(p.name for p in tmp_path.glob('*.json')) == ['echo1.json', 'echo2.json']  # no error record
    progress = quiet(3)
    again = run_tasks(tasks, cache, ClusterSpec(inline=True), progress)
    assert progress.cached == 2 and again == first
    stream = io.StringIO()
    run_tasks(tasks, cache, ClusterSpec(inline=True), Progress(3, stream=stream), force=True)
    assert '(cached)' not in stream.getvalue() and stream.getvalue().count('\n') == 3


def test_a_map_case_runs_on_the_cluster_and_its_rerun_is_a_cache_hit(client, tmp_path):
    cases = [MapCase('hybrid_thesis', 10.0, 1e4, 0, duration=0.3), MapCase('hybrid_thesis', 5.0, 3e3, 1, duration=0.3)]
    records = run_map(cases, tmp_path, ClusterSpec(workers=2), client=client, progress=quiet(2))
    assert [r['status'] for r in records] == ['ok', 'ok'], records
    assert [(r['kfp'], r['stiffness'], r['delay_steps']) for r in records] == [(10.0, 1e4, 0), (5.0, 3e3, 1)]
    assert 0.1 < records[0]['w'] < 0.3 and records[0]['kfd'] == 40.0
    progress = quiet(2)
    assert run_map(cases, tmp_path, ClusterSpec(workers=2), client=client, progress=progress) == records
    assert progress.cached == 2


def test_map_keys_depend_on_the_case_only():
    a, b = map_tasks([MapCase('hybrid_thesis', 10.0, 1e4, 0), MapCase('hybrid_thesis', 10.0, 1e4, 1)], 'code')
    assert a.key != b.key and map_tasks([MapCase('hybrid_thesis', 10.0, 1e4, 0)], 'code')[0].key == a.key
    assert map_tasks([MapCase('hybrid_thesis', 10.0, 1e4, 0)], 'other code')[0].key != a.key
    grid = MapGrid()
    assert len(grid.cases(['hybrid_thesis'])) == 28 * 24 * 3 >= 2000
    assert bench_cases(24) == bench_cases(24) and len(bench_cases(24)) == 24


@pytest.mark.parametrize(
    ('case', 'stable'),
    [(MapCase('hybrid_thesis', 10.0, 1e4, 0), True), (MapCase('hybrid_thesis', 10.0, 1e4, 1), False)],
)
def test_the_simulated_verdict_matches_the_stability_tool_on_clear_cases(case, stable):
    """Table A.3's K_fp on the shipped wall: spectral radius 0.74 without delay, 1.41 with the force one
    period old (hybrid_analysis.stability); the simulated verdict says the same."""
    rho = predicted_radius(case, 0.1694, 40.0, 0.01)
    assert (rho < 0.8) if stable else (rho > 1.3)
    record = run_tasks(map_tasks([case]), progress=quiet(1))[0]
    assert record['status'] == 'ok' and record['predicted_stable'] is stable
    assert record['simulated_stable'] is stable, record['simulated']


def test_classify_force_rule_on_synthetic_records():
    t = np.arange(0.0, 2.0, 0.01)
    decaying = 10.0 + 5.0 * np.exp(-2.0 * t) * np.cos(40.0 * t)
    growing = 10.0 + 0.5 * np.exp(1.0 * t) * np.cos(40.0 * t)
    assert classify_force(t, decaying, 10.0)['stable']
    assert not classify_force(t, growing, 10.0)['stable']
    bouncing = np.maximum(0.0, 10.0 + 12.0 * np.cos(40.0 * t))  # a limit cycle off the wall
    assert classify_force(t, bouncing, 10.0)['verdict'] == 'contact lost at the end'
    assert classify_force(t, np.full_like(t, 10.0), 10.0)['verdict'] == 'converged'
    assert not classify_force(t, np.where(t > 1.5, math.nan, 10.0), 10.0)['stable']
    with pytest.raises(ValueError):
        classify_force(t[:5], t[:5], 10.0)


def test_cluster_choice_of_the_comparison_and_spec_validation():
    assert matrix_cluster(1, 'headless').inline
    assert matrix_cluster(2, 'headless') == ClusterSpec(workers=2)
    assert matrix_cluster(4, 'lockstep').inline
    assert matrix_cluster(1, 'headless', 'tcp://10.0.0.1:8786').address == 'tcp://10.0.0.1:8786'
    for bad in ({'workers': 0}, {'address': ' '}, {'inline': True, 'address': 'tcp://x:1'}):
        with pytest.raises(ValueError):
            ClusterSpec(**bad)


def test_progress_off_a_terminal_skips_lines_closer_than_its_interval():
    stream = io.StringIO()
    p = Progress(4, stream=stream, min_interval_s=60.0)
    for note in ('ok', 'ok', 'error', 'ok'):
        p.update('case', note)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3 and 'error' in lines[1] and lines[2].startswith('[' + '#' * 30 + ']')
