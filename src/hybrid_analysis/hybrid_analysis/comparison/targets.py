"""The report's targets table (issue 14: one row per target, every law a column, value and met / not met) and
its definitions, computed from the run records.

Every force target is judged on the *true* contact force
(:func:`~hybrid_analysis.comparison.metrics.true_contact_forces`), not on the reading the law used: with
noise, bias, a tool or a delay the reading is not the contact force.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hybrid_analysis.comparison.cases import DELAYS, STIFFNESSES, Case, stiffness_case_name
from hybrid_analysis.comparison.metrics import CONVERGED_WINDOW_S, FORCE_BAND

Records = dict[tuple[str, str], dict[str, Any]]

PEAK_LIMIT = 1.25
"""First-contact and step peaks: at most 1.25 F_d."""

SYNC_TOLERANCE = 1.01
"""*No worse than hybrid_thesis*: tangential sync RMS at most 1 % above the thesis law's on the same case."""

PEAK_FAMILIES = ('nominal', 'wall stiffness x delay', 'wall position', 'friction')
"""The cases whose walls the peak target covers (every wall of the case set)."""

STIFFNESS_CASES = tuple(stiffness_case_name(k, n) for k in STIFFNESSES for n in DELAYS)
"""The stable-and-converging target's cases: 1e3..1e6 N/m x 0..2 periods of delay."""


@dataclass(frozen=True)
class Target:
    """One row: a label, how a law's value is formed from the records, how it is shown, and the limit."""

    label: str
    value: Callable[[Records, str, list[Case]], tuple[float | None, str]]  # (number, cell text)
    limit: float
    definition: str


def _metric(by: Records, case: str, law: str, key: str) -> float | None:
    r = by.get((case, law))
    if r is None or r.get('status') in ('error', 'not_available'):
        return None
    m = r.get('metrics', {})
    v = m.get(key)
    return None if v is None or not m.get('finite', False) else float(v)


def _worst_rms(cases: tuple[str, ...]) -> Callable[[Records, str, list[Case]], tuple[float | None, str]]:
    def value(by: Records, law: str, present: list[Case]) -> tuple[float | None, str]:
        names = [c.name for c in present if c.name in cases]
        vals = [_metric(by, c, law, 'true_normal_force_rms_error_N') for c in names]
        if not names:
            return None, 'not run'
        if any(v is None for v in vals):
            finite = all(_metric(by, c, law, 'finite') is not None for c in names)
            return None, '– (no settled samples)' if finite else '✗ diverged'
        v = max(v for v in vals if v is not None)
        return v, f'{v:.2g} N'

    return value


def _peaks(by: Records, law: str, present: list[Case]) -> tuple[float | None, str]:
    names = [c.name for c in present if c.family in PEAK_FAMILIES]
    vals = {c: _metric(by, c, law, 'peak_force_ratio') for c in names}
    if not names:
        return None, 'not run'
    bad = [c for c, v in vals.items() if v is None]
    worst = max(((v, c) for c, v in vals.items() if v is not None), default=(None, ''))
    if bad:
        return None, f'✗ diverged or no contact on {len(bad)} case(s), e.g. {bad[0]}'
    return worst[0], f'{worst[0]:.2f} F_d ({worst[1]})'


def _converging(by: Records, law: str, present: list[Case]) -> tuple[float | None, str]:
    names = [c.name for c in present if c.name in STIFFNESS_CASES]
    if not names:
        return None, 'not run'
    good = [c for c in names if (by.get((c, law), {}).get('metrics') or {}).get('converging')]
    failing = [c.removeprefix('wall_') for c in names if c not in good]
    shown = ', '.join(failing[:4]) + ('…' if len(failing) > 4 else '')
    text = f'{len(good)}/{len(names)}' + (f' (fails: {shown})' if failing else '')
    return float(len(names) - len(good)), text


def _sync(by: Records, law: str, present: list[Case]) -> tuple[float | None, str]:
    ratios = []
    for c in present:
        a = _metric(by, c.name, law, 'tangential_sync_rms_m')
        b = _metric(by, c.name, 'hybrid_thesis', 'tangential_sync_rms_m')
        if b is None or b == 0.0 or not (by.get((c.name, 'hybrid_thesis'), {}).get('metrics') or {}).get('stable'):
            continue  # the thesis law has no figure to be no worse than
        if a is None:
            ratios.append((float('inf'), c.name))
        else:
            ratios.append((a / b, c.name))
    if not ratios:
        return None, 'not run'
    worst = max(ratios)
    return worst[0], f'{worst[0]:.3g}× ({worst[1]})'


TARGETS = (
    Target(
        'first-contact and step peaks ≤ 1.25 F_d, every wall',
        _peaks,
        PEAK_LIMIT,
        'largest true F_n within 1 s of first contact and of each step of F_d, over the F_d reached; worst case',
    ),
    Target(
        'stable and converging, k = 1e3..1e6 N/m × 0..2 periods delay',
        _converging,
        0.0,
        f'runs that are stable (preamble), lose contact ≤ 1 % after settling, and keep |F_d − F_true| ≤ '
        f'{FORCE_BAND * 100:g} % F_d over the last {CONVERGED_WINDOW_S:g} s; shown: converging/all',
    ),
    Target(
        'controller masses ±20 %: normal-force RMS ≤ 0.01 N',
        _worst_rms(('mass_plus20', 'mass_minus20')),
        0.01,
        'true normal-force RMS error (t ≥ 5 s, step transients excluded), worse of +20 % / −20 %',
    ),
    Target('friction μ = 0.3: ≤ 0.01 N', _worst_rms(('friction_0.3',)), 0.01, 'true normal-force RMS error'),
    Target('1 kg tool + 2 N / 0.2 N m bias: ≤ 0.05 N', _worst_rms(('tool_bias',)), 0.05, 'true normal-force RMS error'),
    Target('F/T noise σ = 1 N: ≤ 0.7 N', _worst_rms(('noise_1N',)), 0.7, 'true normal-force RMS error'),
    Target(
        'synchronization no worse than hybrid_thesis, every case',
        _sync,
        SYNC_TOLERANCE,
        'largest ratio of tangential sync RMS to hybrid_thesis on the same case (cases where hybrid_thesis is stable)',
    ),
)
"""The rows of the targets table, in the issue's order."""


def target_table(cases: list[Case], controllers: list[str], by: Records) -> list[str]:
    """Report lines: one row per :data:`TARGETS` entry, one column per law, the value and met / not met."""
    laws = [c for c in controllers if c != 'position']
    lines = [
        '## Targets (issue 14)',
        '',
        'Judged on the *true* contact force (the wall model at the recorded plant state), not the reading the '
        'law used. Gains fixed by the rule in `config/controllers.yaml`, never per case. ✓ met, ✗ not met.',
        '',
        '| target | ' + ' | '.join(laws) + ' |',
        '|---|' + '---|' * len(laws),
    ]
    for target in TARGETS:
        cells = []
        for law in laws:
            value, text = target.value(by, law, cases)
            if value is None:
                cells.append(text if text.startswith(('✗', '–')) or text == 'not run' else f'✗ {text}')
                continue
            cells.append(f'{"✓" if value <= target.limit else "✗"} {text}')
        lines.append(f'| {target.label} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Definitions:', '']
    lines += [f'* *{t.label}*: {t.definition}.' for t in TARGETS]
    return lines + ['']
