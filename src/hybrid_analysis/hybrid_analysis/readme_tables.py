"""The README's tables that come from runs, regenerated from the run outputs (``make readme``).

Each table sits between two marker comments in README.md::

    <!-- BEGIN generated: NAME -->
    | ... the table ... |
    <!-- END generated: NAME -->

(a blank line separates each marker from its table, so that every Markdown renderer sees a table) and only
the text between them is rewritten; everything outside the markers is left as it is. The tables
and where they come from (:data:`TABLES`):

* ``headless_results``: ``summary.json`` of ``scripts/run_all.py --all --mode headless`` (one entry per
  scenario, the metrics of DESIGN section 10);
* ``bench_per_step``, ``bench_speed``, ``bench_realtime``: ``runs/bench.json`` of ``make bench``
  (``scripts/bench.py --json``). The "before" columns are the figures of the first benchmark run, before
  the optimisation work (:data:`BENCH_BEFORE`): a historical record, the code they measured is gone.

Command line: ``scripts/readme_tables.py`` (``--help``).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hybrid_bringup.scenario import THESIS_SCENARIOS

Figures = dict[str, Any]

BEGIN = '<!-- BEGIN generated: {name} -->'
"""Opening marker of a generated block (``name`` a key of :data:`TABLES`)."""

END = '<!-- END generated: {name} -->'
"""Closing marker of a generated block."""

_BLOCK = re.compile(
    r'^<!-- BEGIN generated: (?P<name>[\w.-]+) -->\n(?P<body>.*?)^<!-- END generated: (?P=name) -->$', re.S | re.M
)
_MARKER = re.compile(r'^<!-- (?:BEGIN|END) generated: (?P<name>[\w.-]+) -->$', re.M)

SCENARIO_ORDER = THESIS_SCENARIOS
"""Row order of the headless table: the thesis's chapter-5 order (any other scenario follows, by name)."""

BENCH_BEFORE = {
    'pinocchio_all_terms_us': '2.41 µs',
    'control_step_us': '47.9 µs (19.9)',
    'leader_observer_us': '13.0 µs',
    'control_step_with_leader_us': '65.0 µs (27.0)',
    'safe_step_us': 'not measured',
    'leader_controller_us': '37.1 µs',
    'plant_step_us': '110 µs',
    'headless_rtf': '27.3',
    'lockstep_rtf': '3.06 / – / 1.20',
    'lockstep_fit': '3.39 s per follower',
}
"""The "before (start of this work)" column: the first benchmark run on this machine, before the optimisation
of the law, the plant and the nodes (median µs and, in brackets, the ratio to one ``computeAllTerms``)."""


# --- number formats -------------------------------------------------------------------------------
def _figure(fmt: Callable[[float], str]) -> Callable[[float | None], str]:
    """``fmt`` for a measured figure; '–' for one that is missing (None) or not finite."""

    def out(v: float | None) -> str:
        return '–' if v is None or not math.isfinite(v) else fmt(v)

    out.__doc__ = fmt.__doc__
    return out


def _sig3(v: float) -> str:
    """Three significant digits, trailing zeros kept (2.42, 22.7, 108)."""
    if v == 0:
        return '0'
    return f'{v:.{max(0, 2 - math.floor(math.log10(abs(v))))}f}'


@_figure
def _ms(v: float) -> str:
    """Milliseconds: two decimals."""
    return f'{v:.2f}'


@_figure
def _ms_max(v: float) -> str:
    """A worst case in milliseconds: whole ms from 10 ms on, else two significant digits."""
    return f'{v:.0f}' if abs(v) >= 10 else f'{v:.2g}'


@_figure
def _force(v: float) -> str:
    """A force [N]: one decimal from 1 N on, else two significant digits."""
    return '0' if v == 0 else (f'{v:.1f}' if abs(v) >= 1 else f'{v:.2g}')


@_figure
def _sci(v: float) -> str:
    """Two significant digits in exponent form (4.6e-06)."""
    return f'{v:.1e}'


@_figure
def _small(v: float) -> str:
    """An error that may be tiny: two significant digits, exponent below 1e-3."""
    return '0' if v == 0 else (f'{v:.1e}' if abs(v) < 1e-3 else f'{v:.2g}')


@_figure
def _fraction(v: float) -> str:
    """A share: two significant digits."""
    return f'{v:.2g}'


def _bold(text: str, on: bool) -> str:
    return f'**{text}**' if on else text


def _row(cells: Sequence[str]) -> str:
    return '|' + '|'.join(f' {c} ' if c else ' ' for c in cells) + '|'


def _table(header: Sequence[str], rows: list[list[str]]) -> str:
    return '\n'.join([_row(header), '|' + '---|' * len(header), *(_row(r) for r in rows)]) + '\n'


# --- the tables -----------------------------------------------------------------------------------
def headless_table(summary: Figures) -> str:
    """One row per scenario of a headless ``run_all.py --all`` summary (scenario name -> metrics.json)."""
    if not isinstance(summary, dict) or not summary:
        raise ValueError('summary: expected a non-empty object of scenario name -> metrics')
    wrong = sorted(name for name, m in summary.items() if not isinstance(m, dict) or m.get('mode') != 'headless')
    if wrong:
        raise ValueError(f'summary: not a headless run: {", ".join(wrong)} (run_all.py --all --mode headless)')
    names = [n for n in SCENARIO_ORDER if n in summary] + sorted(n for n in summary if n not in SCENARIO_ORDER)
    rows = []
    for name in names:
        m = summary[name]
        contact = m['first_contact_time_s']
        rows.append(
            [
                name,
                f'{m["wall_time_s"]:.2f}',
                _sci(m['rms_position_error_m']),
                _sci(m['rms_orientation_error_rad']),
                _small(m['force_error_rms_N']),
                _force(m['peak_force_N']),
                'never' if contact is None else f'{contact:.2f}',
                _force(m['peak_impact_force_N']),
                _fraction(m['contact_fraction_after_first_contact']),
            ]
        )
    return _table(
        (
            'scenario',
            'wall s',
            'rms pos m',
            'rms orient rad',
            'force rms N',
            'peak F N',
            'first contact s',
            'impact peak N',
            'contact fraction',
        ),
        rows,
    )


STEP_ROWS = (
    ('pinocchio_all_terms_us', '`pinocchio_all_terms_us` (one `computeAllTerms`)'),
    ('control_step_us', '**`control_step_us`**: the hybrid law 4.29–4.32 (terms, J_a, J̇_a q̇, W, τ)'),
    ('leader_observer_us', "`leader_observer_us`: X_l, Ẋ_l, Ẍ_l from the leader's joint state"),
    ('control_step_with_leader_us', '`control_step_with_leader_us`: both'),
    ('safe_step_us', '`safe_step_us`: what the follower node calls (both + guards + saturation)'),
    ('reference_control_step_us', '`reference_control_step_us`: `hybrid_follower.thesis_law`, every matrix formed'),
    ('leader_controller_us', '`leader_controller_us`'),
)
"""(bench.json key, label) of the per-step rows before the comparison laws and the plant."""


def bench_step_table(bench: Figures) -> str:
    """Per-step costs: median, p99, ratio to one ``computeAllTerms`` and the figure before this work."""
    rows = []
    for key, label in STEP_ROWS:
        if key not in bench:
            continue
        ratio = (
            '1'
            if key == 'pinocchio_all_terms_us'
            else _bold(_sig3(bench[key[:-3] + '_ratio']), key == 'control_step_us')
        )
        rows.append(
            [
                label,
                _sig3(bench[key]['median']),
                f'{bench[key]["p99"]:.2g}' if bench[key]['p99'] < 100 else f'{bench[key]["p99"]:.0f}',
                ratio,
                BENCH_BEFORE.get(key, ''),
            ]
        )
    laws = [k[len('controller_') : -3] for k in bench if k.startswith('controller_') and k.endswith('_us')]
    if laws:
        rows.append(
            [
                f'comparison laws: {" / ".join(laws)}',
                ' / '.join(f'{bench[f"controller_{n}_us"]["median"]:.0f}' for n in laws),
                '',
                ' / '.join(_sig3(bench[f'controller_{n}_ratio']) for n in laws),
                '',
            ]
        )
    if 'plant_step_us' in bench:
        p = bench['plant_step_us']
        rows.append(
            [
                f'`plant_step_us` (10 ms, {bench.get("plant_substeps", "?")} RK4 sub-steps, in contact)',
                _sig3(p['median']),
                f'{p["p99"]:.0f}',
                f'{bench["plant_step_ratio"]:.0f}',
                BENCH_BEFORE['plant_step_us'],
            ]
        )
    return _table(
        ('per step', 'median µs', 'p99 µs', 'ratio to `computeAllTerms`', 'before (start of this work)'), rows
    )


def bench_speed_table(bench: Figures) -> str:
    """Headless and lockstep real-time factors (20 s circle_step) and the lockstep wall-time fit."""
    rows = [['`headless_rtf`', _bold(f'{bench["headless_rtf"]:.1f}', True), BENCH_BEFORE['headless_rtf']]]
    scaling = bench.get('lockstep_scaling', [])
    if scaling:
        counts = ' / '.join(str(s['followers']) for s in scaling)
        rtfs = ' / '.join(_bold(f'{s["lockstep_rtf"]:.2f}', i == 0) for i, s in enumerate(scaling))
        rows.append([f'`lockstep_rtf`, separate processes: {counts} followers', rtfs, BENCH_BEFORE['lockstep_rtf']])
    if 'lockstep_wall_s_per_follower' in bench:
        rows.append(
            [
                f'lockstep wall time = {bench["lockstep_wall_s_intercept"]:.2f} s + '
                f'{bench["lockstep_wall_s_per_follower"]:.2f} s × followers (linear fit, R² '
                f'{bench["lockstep_wall_linear_fit_r2"]:.2f})',
                '',
                BENCH_BEFORE['lockstep_fit'],
            ]
        )
    return _table(('simulation speed (20 s circle_step)', 'now', 'before'), rows)


def _realtime_row(r: Figures, target: bool) -> list[str]:
    """One realtime run; ``target``: the run the README's targets refer to (its key figures in bold)."""
    label = f'{r["followers"]}' + (', normal priority' if r.get('rt_priority', 0) == 0 else '')
    if 'failed' in r:
        return [label, f'failed: {r["failed"]}', '', '', '', '']
    jitter = ' / '.join(
        [_ms(r.get('jitter_p50_ms')), _bold(_ms(r.get('jitter_p99_ms')), target), _ms_max(r.get('jitter_max_ms'))]
    )
    latency = ' / '.join(
        [_ms(r.get('latency_p50_ms')), _bold(_ms(r.get('latency_p99_ms')), target), _ms_max(r.get('latency_max_ms'))]
    )
    in_stalls = r.get('missed_in_machine_stalls', '–')
    return [
        label,
        jitter,
        latency,
        f'{r["missed_cycles"]} ({_bold(str(in_stalls), target)})',
        f'{r.get("late_commands", "–")} of {r["cycles"]}',
        f'{r.get("machine_stalls", "–")} ({_ms_max(r.get("machine_stall_max_ms"))} ms)',
    ]


def bench_realtime_table(bench: Figures) -> str:
    """Realtime runs as the nodes measured them (``bench.json`` ``realtime``)."""
    runs = bench.get('realtime', [])
    if not runs:
        raise ValueError('bench: no realtime runs (scripts/bench.py ran with --no-graph or --realtime-seconds 0)')
    target = next((i for i, r in enumerate(runs) if r['followers'] == 1 and r.get('rt_priority', 0) > 0), 0)
    return _table(
        (
            'followers',
            'jitter p50 / p99 / max ms',
            'latency p50 / p99 / max ms',
            'missed (in stalls)',
            'late commands',
            'machine stalls (max)',
        ),
        [_realtime_row(r, i == target) for i, r in enumerate(runs)],
    )


TABLES: dict[str, tuple[str, Callable[[Figures], str]]] = {
    'headless_results': ('summary', headless_table),
    'bench_per_step': ('bench', bench_step_table),
    'bench_speed': ('bench', bench_speed_table),
    'bench_realtime': ('bench', bench_realtime_table),
}
"""Generated block name -> (the input it is computed from, the function that writes its table)."""


# --- the README -----------------------------------------------------------------------------------
def generated_blocks(text: str) -> dict[str, str]:
    """Name -> current body of every generated block; ValueError for an unknown, repeated or unpaired marker."""
    blocks = {m['name']: m['body'] for m in _BLOCK.finditer(text)}
    markers = [m['name'] for m in _MARKER.finditer(text)]
    for name in markers:
        if name not in TABLES:
            raise ValueError(f'unknown generated block {name!r} (known: {", ".join(TABLES)})')
        if markers.count(name) != 2 or name not in blocks:
            raise ValueError(f'generated block {name!r}: expected one BEGIN and one END marker, in that order')
    return blocks


def replace_blocks(text: str, tables: dict[str, str]) -> str:
    """``text`` with the body of each block named in ``tables`` replaced; the rest unchanged."""
    present = generated_blocks(text)
    absent = [name for name in tables if name not in present]
    if absent:
        raise ValueError(f'no generated block {absent[0]!r} in the text (add its BEGIN/END markers)')

    def body(m: re.Match[str]) -> str:
        name = m['name']
        return m[0] if name not in tables else f'{BEGIN.format(name=name)}\n\n{tables[name]}\n{END.format(name=name)}'

    return _BLOCK.sub(body, text)


def tables_from(inputs: dict[str, Figures]) -> dict[str, str]:
    """Every table whose input (``summary``, ``bench``) is in ``inputs``; ValueError naming a missing figure."""
    tables = {}
    for name, (source, make) in TABLES.items():
        if source in inputs:
            try:
                tables[name] = make(inputs[source])
            except (KeyError, TypeError) as exc:
                raise ValueError(
                    f'{source}: table {name}: missing or malformed figure ({type(exc).__name__}: {exc})'
                ) from None
    return tables


def load_inputs(summary: Path | None, bench: Path | None) -> dict[str, Figures]:
    """The JSON inputs that are given (None: not given)."""
    inputs = {}
    for key, path in (('summary', summary), ('bench', bench)):
        if path is not None:
            try:
                inputs[key] = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f'{path}: not JSON ({exc})') from None
    return inputs


def update_readme(readme: Path, inputs: dict[str, Figures], check: bool = False) -> list[str]:
    """Rewrite the generated blocks of ``readme`` from ``inputs``; the names of the blocks that changed.

    ``check``: write nothing, only report what would change.
    """
    text = readme.read_text()
    tables = tables_from(inputs)
    new = replace_blocks(text, tables)
    before, after = generated_blocks(text), generated_blocks(new)
    changed = [name for name in tables if before[name] != after[name]]
    if changed and not check:
        readme.write_text(new)
    return changed
