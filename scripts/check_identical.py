#!/usr/bin/env python3
"""Check that two sets of runs give the same results: metrics and trajectories, scenario by scenario.

  python scripts/run_all.py --all --mode headless --no-plots --out runs/before   # on the old tree
  python scripts/run_all.py --all --mode headless --no-plots --out runs/after    # on the new tree
  python scripts/check_identical.py runs/before runs/after

Each folder holds one sub-folder per scenario (what ``run_all.py --all`` writes). For every scenario
in both, ``metrics.json`` must hold the same keys with equal values, except the figures that measure
the machine rather than the run (wall time, real-time factor, realtime loop timing), and
``timeseries.csv`` must be identical byte for byte. ``--numeric`` compares the timeseries as numbers
instead (``0.0 == -0.0``): that is how a graph run is compared with a headless one, since the
sensor's frame change can give a zero its sign. ``--ignore KEY`` leaves out further metrics keys
(e.g. the graph-only ``dropped_by_reason`` when comparing a graph run with a headless one), and
``--skip-columns`` timeseries columns: a graph run's force columns ``fx..mz`` are the sensor-frame
wrench of the bag rotated back into the world frame, equal to the headless F to round-off (~1e-17 N),
while its states and commands are bit-identical:

  python scripts/check_identical.py runs/headless runs/lockstep --numeric --skip-columns fx,fy,fz,mx,my,mz \
      --ignore dropped_by_reason --ignore safety_steps --ignore followers

Exit status 0 when everything compared is identical, 1 otherwise (each difference is printed), 2 when
the folders share no scenario.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

MACHINE_KEYS = frozenset({'wall_time_s', 'real_time_factor', 'total_wall_time_s', 'realtime', 'mode', 'complete'})
"""Metrics that describe the machine or how the run was made (``complete``: not interrupted), not its result."""


def scenario_folders(root: Path) -> dict[str, Path]:
    """The scenario sub-folders of ``root`` (those holding a ``metrics.json``)."""
    return {p.parent.name: p.parent for p in sorted(root.glob('*/metrics.json'))}


def metric_differences(before: dict, after: dict, ignore: frozenset[str]) -> list[str]:
    """Keys whose values differ (or exist on one side only), outside ``ignore``."""
    out = []
    for key in sorted((set(before) | set(after)) - ignore):
        if key not in before or key not in after:
            out.append(f'{key}: only in {"after" if key in after else "before"}')
        elif before[key] != after[key]:
            out.append(f'{key}: {before[key]!r} != {after[key]!r}')
    return out


def _same_number(a: str, b: str) -> bool:
    try:
        x, y = float(a), float(b)
    except ValueError:
        return a == b
    return x == y or (math.isnan(x) and math.isnan(y))


def timeseries_difference(before: Path, after: Path, numeric: bool, skip: frozenset[str] = frozenset()) -> str | None:
    """None when the two CSV files are identical (bytes, or numbers with ``numeric``; columns in ``skip`` left
    out), else the first difference."""
    if not numeric and not skip:
        if before.read_bytes() == after.read_bytes():
            return None
    with before.open() as fa, after.open() as fb:
        rows_a, rows_b = list(csv.reader(fa)), list(csv.reader(fb))
    if rows_a[0] != rows_b[0]:
        return f'columns differ: {rows_a[0]} != {rows_b[0]}'
    if len(rows_a) != len(rows_b):
        return f'{len(rows_a) - 1} rows != {len(rows_b) - 1} rows'
    header = rows_a[0]
    for i, (ra, rb) in enumerate(zip(rows_a[1:], rows_b[1:], strict=True), start=1):
        for name, a, b in zip(header, ra, rb, strict=True):
            if name in skip:
                continue
            if not (_same_number(a, b) if numeric else a == b):
                return f'row {i} (t = {ra[0]}), column {name}: {a} != {b}'
    return None if numeric or skip else 'bytes differ (same values as text: line endings or formatting)'


def compare(
    before_root: Path,
    after_root: Path,
    numeric: bool = False,
    ignore: frozenset[str] = MACHINE_KEYS,
    skip_columns: frozenset[str] = frozenset(),
) -> tuple[list[str], list[str]]:
    """(scenarios compared, differences as printable lines)."""
    before, after = scenario_folders(before_root), scenario_folders(after_root)
    common = sorted(set(before) & set(after))
    problems = [
        f'{name}: only in {before_root if name in before else after_root}' for name in sorted(set(before) ^ set(after))
    ]
    for name in common:
        mb = json.loads((before[name] / 'metrics.json').read_text())
        ma = json.loads((after[name] / 'metrics.json').read_text())
        problems += [f'{name}: metrics {d}' for d in metric_differences(mb, ma, ignore)]
        diff = timeseries_difference(
            before[name] / 'timeseries.csv', after[name] / 'timeseries.csv', numeric, skip_columns
        )
        if diff is not None:
            problems.append(f'{name}: timeseries.csv {diff}')
    return common, problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('before', type=Path, help='folder of the reference runs (one sub-folder per scenario)')
    p.add_argument('after', type=Path, help='folder of the runs to check')
    p.add_argument('--numeric', action='store_true', help='compare timeseries values as numbers (0.0 == -0.0)')
    p.add_argument('--ignore', action='append', default=[], metavar='KEY', help='also ignore this metrics key')
    p.add_argument('--skip-columns', default='', metavar='A,B,...', help='timeseries columns left out of the check')
    args = p.parse_args(argv)
    skip = frozenset(c for c in args.skip_columns.split(',') if c)
    common, problems = compare(args.before, args.after, args.numeric, MACHINE_KEYS | set(args.ignore), skip)
    if not common:
        print(f'error: {args.before} and {args.after} share no scenario folder with a metrics.json', file=sys.stderr)
        return 2
    for line in problems:
        print(line)
    how = 'numerically' if args.numeric or skip else 'byte for byte'
    if skip:
        how += f' without {",".join(sorted(skip))}'
    verdict = 'identical' if not problems else f'{len(problems)} difference(s)'
    print(f'{len(common)} scenarios compared (metrics, timeseries {how}): {verdict}')
    return 0 if not problems else 1


if __name__ == '__main__':
    sys.exit(main())
