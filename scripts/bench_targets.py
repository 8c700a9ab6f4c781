"""The closing table of ``scripts/bench.py``: issue 15's speed and memory figures, before and after, with targets.

"Before" is measured in the same run where the old form still exists (the plant's RK4 step as written
before, :func:`bench.reference_plant_step`; the multi-process graph beside the composed one), else it
is the figure issue 15 measured on main (:data:`ISSUE_BEFORE`). A new figure (e.g. sweep throughput)
is one more ``row(...)`` in :func:`target_rows`.
"""

from __future__ import annotations


def fmt(value: float | None) -> str:
    return '-' if value is None else f'{value:.2f}'


COMPOSED_REALTIME_FOLLOWERS = 4
"""Followers of the composed realtime run (normal priority), the issue's 16-process case in one process."""

ISSUE_BEFORE = {
    'headless_rtf': '30',
    'lockstep_rtf': '3.2-3.7',
    'lockstep_4': '1.3',
    'plant_step_ratio': '44',
    'realtime_missed': '3.8 %',
    'realtime_p99': '9.5 ms',
    'rss_process': '125 MB',
    'rss_graph': '~1 GB',
}
"""The figures issue 15 measured on main before this work (separate processes; this machine, another day)."""


def _composed_realtime(out: dict[str, object]) -> dict | None:
    for r in out.get('composed_realtime', []):  # type: ignore[union-attr]
        if 'failed' not in r:
            return r
    return None


def _missed_share(r: dict | None) -> float | None:
    """Missed cycles outside machine stalls, as a share of the plant cycles [%]."""
    if r is None or not r.get('cycles'):
        return None
    outside = r['missed_cycles'] - (r.get('missed_in_machine_stalls') or 0)
    return 100.0 * max(outside, 0) / r['cycles']


def _scaling_rtf(out: dict[str, object], prefix: str, followers: int) -> float | None:
    for s in out.get(f'{prefix}_scaling', []):  # type: ignore[union-attr]
        if s['followers'] == followers:
            return s['lockstep_rtf']
    return None


def target_rows(out: dict[str, object]) -> list[tuple[str, str, float | None, str, bool | None]]:
    """(figure, before, measured, target, met) of issue 15's speed targets; append a row for a new figure."""
    rt = _composed_realtime(out)
    share = _missed_share(rt)
    p99 = None if rt is None else rt.get('latency_p99_ms')
    rows: list[tuple[str, str, float | None, str, bool | None]] = []

    def row(name: str, before: str, value: float | None, target: str, ok: bool | None) -> None:
        rows.append((name, before, value, target, None if value is None else ok))

    c1, p1 = out.get('composed_lockstep_rtf'), out.get('lockstep_rtf')
    row('composed lockstep rtf, 1 follower', fmt(p1) + ' (processes)', c1, '>= 10', c1 is not None and c1 >= 10)
    r2 = out.get('composed_lockstep_wall_linear_fit_r2')
    row('composed lockstep wall ~ followers, R2', '-', r2, 'linear', r2 is not None and r2 >= 0.95)
    c4 = _scaling_rtf(out, 'composed_lockstep', 4)
    row('composed lockstep rtf, 4 followers', fmt(_scaling_rtf(out, 'lockstep', 4)) + ' (processes)', c4, '-', None)
    row('lockstep rtf (processes), 1 follower', ISSUE_BEFORE['lockstep_rtf'], p1, '>= 5', p1 is not None and p1 >= 5)
    ratio = out.get('plant_step_ratio')
    before = f'{fmt(out.get("reference_plant_step_ratio"))} (this run)'
    row('plant step / computeAllTerms', before, ratio, '<= 15', ratio is not None and ratio <= 15)
    h = out.get('headless_rtf')
    row('headless rtf', ISSUE_BEFORE['headless_rtf'], h, '>= 60', h is not None and h >= 60)
    n = COMPOSED_REALTIME_FOLLOWERS
    missed = ISSUE_BEFORE['realtime_missed']
    row(f'composed realtime x{n}: missed % (no stall)', missed, share, '<= 0.1', (share or 0) <= 0.1)
    row(f'composed realtime x{n}: latency p99 ms', ISSUE_BEFORE['realtime_p99'], p99, '<= 3', (p99 or 0) <= 3)
    rss, graph = out.get('lockstep_rss_mb_process_median'), out.get('lockstep_rss_mb_graph')
    row('RSS per node process [MB] (processes)', ISSUE_BEFORE['rss_process'], rss, 'reported', None)
    row('graph RSS [MB] (processes, 1 follower)', ISSUE_BEFORE['rss_graph'], graph, 'reported', None)
    row('graph PSS [MB] (processes, 1 follower)', '-', out.get('lockstep_pss_mb_graph'), 'reported', None)
    composed = out.get('composed_lockstep_rss_mb_graph')
    row('graph RSS [MB] (composed, 1 follower)', fmt(graph), composed, 'reported', None)
    sweep = out.get('sweep')
    if isinstance(sweep, dict):
        one, two = sweep['one_worker']['cases_per_s'], sweep['two_workers']['cases_per_s']
        row('sweep cases/s, 1 worker', '-', one, 'reported', None)
        row('sweep cases/s, 2 workers', '-', two, 'reported', None)
        row('sweep throughput 2 / 1 workers', '-', sweep['ratio'], '>= 1.8', sweep['ratio'] >= 1.8)
    return rows


def print_targets(out: dict[str, object]) -> None:
    """The before/after table: each figure of issue 15 beside its before, its target and whether it is met."""
    print(f'\n{"issue 15 figure":44s} {"before":>22s} {"after":>10s} {"target":>9s}  met')
    for name, before, value, target, ok in target_rows(out):
        met = '-' if ok is None else 'yes' if ok else 'NO'
        print(f'{name:44s} {before:>22s} {fmt(value):>10s} {target:>9s}  {met}')
