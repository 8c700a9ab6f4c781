"""scripts/readme_tables.py (make readme): the README's run tables are regenerated from run outputs between
their markers, exactly as hybrid_analysis.readme_tables computes them, and nothing outside the markers moves."""

import json
import re
import subprocess
import sys

import pytest
from conftest import ROOT
from hybrid_analysis.pipeline import run_headless
from hybrid_bringup.scenario import load_scenario

from hybrid_analysis import readme_tables as rt

SCRIPT = ROOT / 'scripts' / 'readme_tables.py'

README = """# Title

Prose before, with a | pipe | and numbers 0.79 that are not generated.

### Headless results

<!-- BEGIN generated: headless_results -->
| typed by hand | stale |
|---|---|
| const_step | 0.79 |
<!-- END generated: headless_results -->

Prose between.

<!-- BEGIN generated: bench_per_step -->
old
<!-- END generated: bench_per_step -->

<!-- BEGIN generated: bench_speed -->
old
<!-- END generated: bench_speed -->
More prose.
<!-- BEGIN generated: bench_realtime -->
<!-- END generated: bench_realtime -->

The end.
"""

BENCH = {
    'machine': {'cpu': 'test', 'cores': 2},
    'pinocchio_all_terms_us': {'median': 2.4, 'p99': 8.8},
    'control_step_us': {'median': 22.71, 'p99': 84.0},
    'control_step_ratio': 9.354,
    'safe_step_us': {'median': 47.4, 'p99': 155.2},
    'safe_step_ratio': 19.6,
    'controller_parallel_us': {'median': 46.2, 'p99': 150.0},
    'controller_parallel_ratio': 18.8,
    'controller_impedance_us': {'median': 37.1, 'p99': 120.0},
    'controller_impedance_ratio': 15.4,
    'plant_step_us': {'median': 108.3, 'p99': 258.0},
    'plant_step_ratio': 44.2,
    'plant_substeps': 2,
    'headless_rtf': 30.14,
    'lockstep_rtf': 3.67,
    'lockstep_scaling': [
        {'followers': 1, 'lockstep_rtf': 3.67, 'lockstep_wall_s': 5.4},
        {'followers': 4, 'lockstep_rtf': 1.31, 'lockstep_wall_s': 15.2},
    ],
    'lockstep_wall_s_per_follower': 3.3,
    'lockstep_wall_s_intercept': 1.86,
    'lockstep_wall_linear_fit_r2': 0.994,
    'realtime': [
        {
            'followers': 1,
            'rt_priority': 50,
            'jitter_p50_ms': 0.18,
            'jitter_p99_ms': 0.834,
            'jitter_max_ms': 87.2,
            'latency_p50_ms': 1.15,
            'latency_p99_ms': 2.01,
            'latency_max_ms': 7.71,
            'missed_cycles': 15,
            'missed_in_machine_stalls': 15,
            'late_commands': 7,
            'cycles': 11985,
            'machine_stalls': 26,
            'machine_stall_max_ms': 27.3,
        },
        {'followers': 2, 'rt_priority': 50, 'failed': 'follower plant diverged'},
        {
            'followers': 1,
            'rt_priority': 0,
            'jitter_p50_ms': 0.36,
            'jitter_p99_ms': 1.9,
            'jitter_max_ms': 24.0,
            'latency_p50_ms': 1.62,
            'latency_p99_ms': 3.32,
            'latency_max_ms': 7.9,
            'missed_cycles': 21,
            'missed_in_machine_stalls': 21,
            'late_commands': 1,
            'cycles': 11994,
            'machine_stalls': 17,
            'machine_stall_max_ms': 17.0,
        },
    ],
}


def outside(text: str) -> str:
    """The text with every generated block's body removed (what must never change)."""
    return re.sub(r'(<!-- BEGIN generated: ([\w.-]+) -->\n).*?(<!-- END generated: \2 -->)', r'\1\3', text, flags=re.S)


@pytest.fixture(scope='module')
def summary_file(tmp_path_factory):
    """summary.json of short headless runs of three scenarios (6 s: past the 5 s settling time), as
    run_all.py --all writes it."""
    folder = tmp_path_factory.mktemp('all')
    summary = {}
    for name in ('position_wall_closer', 'const_step', 'circle_zero_force'):
        summary[name] = run_headless(load_scenario(name).with_duration(6.0), folder / name, plots=False)
    path = folder / 'summary.json'
    path.write_text(json.dumps(summary, indent=2) + '\n')
    return path


def regenerate(tmp_path, *args):
    readme = tmp_path / 'README.md'
    if not readme.exists():
        readme.write_text(README)
    res = subprocess.run(
        [sys.executable, str(SCRIPT), '--readme', str(readme), *args], capture_output=True, text=True, timeout=120
    )
    return res, readme


def test_tables_are_what_the_generator_computes_and_nothing_else_moves(tmp_path, summary_file):
    (tmp_path / 'bench.json').write_text(json.dumps(BENCH))
    res, readme = regenerate(tmp_path, '--summary', str(summary_file), '--bench', str(tmp_path / 'bench.json'))
    assert res.returncode == 0, res.stdout + res.stderr
    text = readme.read_text()
    summary = json.loads(summary_file.read_text())
    blocks = rt.generated_blocks(text)
    assert blocks['headless_results'] == '\n' + rt.headless_table(summary) + '\n'
    assert blocks['bench_per_step'] == '\n' + rt.bench_step_table(BENCH) + '\n'
    assert blocks['bench_speed'] == '\n' + rt.bench_speed_table(BENCH) + '\n'
    assert blocks['bench_realtime'] == '\n' + rt.bench_realtime_table(BENCH) + '\n'
    assert outside(text) == outside(README)
    assert text.startswith('# Title\n\nProse before, with a | pipe | and numbers 0.79') and text.endswith('The end.\n')
    # the figures are the run's: chapter-5 order, wall time and first contact formatted from the metrics
    rows = [line for line in blocks['headless_results'].splitlines() if line.startswith('| ') and '---' not in line]
    assert [r.split(' | ')[0][2:] for r in rows[1:]] == ['const_step', 'circle_zero_force', 'position_wall_closer']
    m = summary['const_step']
    assert rows[1].startswith(f'| const_step | {m["wall_time_s"]:.2f} | {m["rms_position_error_m"]:.1e} |')
    assert f'| {m["first_contact_time_s"]:.2f} |' in rows[1] and '| never |' in rows[3]
    assert '| **9.35** |' in blocks['bench_per_step'] and 'parallel / impedance | 46 / 37 |' in blocks['bench_per_step']
    assert (
        '| 1 | 0.18 / **0.83** / 87 | 1.15 / **2.01** / 7.7 | 15 (**15**) | 7 of 11985 | 26 (27 ms) |'
        in blocks['bench_realtime']
    )
    assert '| 2 | failed: follower plant diverged |' in blocks['bench_realtime']
    assert '| 1, normal priority | 0.36 / 1.90 / 24 |' in blocks['bench_realtime']
    # up to date now; a hand edit inside a table is found by --check and undone by a regeneration
    res, _ = regenerate(tmp_path, '--summary', str(summary_file), '--bench', str(tmp_path / 'bench.json'), '--check')
    assert res.returncode == 0, res.stdout + res.stderr
    readme.write_text(text.replace(f'| const_step | {m["wall_time_s"]:.2f} |', '| const_step | 0.01 |'))
    res, _ = regenerate(tmp_path, '--summary', str(summary_file), '--check')
    assert res.returncode == 1 and 'headless_results' in res.stdout
    res, _ = regenerate(tmp_path, '--summary', str(summary_file))
    assert res.returncode == 0 and readme.read_text() == text


def test_only_the_tables_of_the_given_inputs_change(tmp_path, summary_file):
    res, readme = regenerate(tmp_path, '--summary', str(summary_file))
    assert res.returncode == 0, res.stdout + res.stderr
    blocks, before = rt.generated_blocks(readme.read_text()), rt.generated_blocks(README)
    assert blocks['headless_results'] != before['headless_results']
    assert all(blocks[n] == before[n] for n in ('bench_per_step', 'bench_speed', 'bench_realtime'))


def test_bad_inputs_are_refused_by_name(tmp_path, summary_file):
    res, readme = regenerate(tmp_path, '--summary', str(tmp_path / 'missing.json'))
    assert res.returncode == 2 and 'missing.json' in res.stderr and readme.read_text() == README
    lockstep = {n: dict(m, mode='lockstep') for n, m in json.loads(summary_file.read_text()).items()}
    (tmp_path / 'lockstep.json').write_text(json.dumps(lockstep))
    res, _ = regenerate(tmp_path, '--summary', str(tmp_path / 'lockstep.json'))
    assert res.returncode == 2 and 'not a headless run: circle_zero_force, const_step' in res.stderr
    (tmp_path / 'bench.json').write_text(json.dumps({'headless_rtf': 30.0}))
    res, _ = regenerate(tmp_path, '--bench', str(tmp_path / 'bench.json'))
    assert res.returncode == 2 and 'bench' in res.stderr
    assert readme.read_text() == README
    with pytest.raises(ValueError, match="unknown generated block 'typo'"):
        rt.replace_blocks(README + '<!-- BEGIN generated: typo -->\nx\n<!-- END generated: typo -->\n', {})
    with pytest.raises(ValueError, match="'bench_speed': expected one BEGIN and one END"):
        rt.replace_blocks(README.replace('<!-- END generated: bench_speed -->', ''), {})


def test_the_readme_has_every_generated_table():
    blocks = rt.generated_blocks((ROOT / 'README.md').read_text())
    assert set(blocks) == set(rt.TABLES)
    assert all(body.strip().startswith('| ') for body in blocks.values())
