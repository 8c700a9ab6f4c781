"""The simulated stability map of the force axis on a Dask cluster (``scripts/sweep.py --help``).

  python scripts/sweep.py                     # full map on a local cluster (one worker per core), ~2000 cases/law
  python scripts/sweep.py --address tcp://scheduler:8786   # on a running cluster (dask scheduler / dask worker)
  python scripts/sweep.py --quick             # a 4 x 4 grid per delay into runs/sweep-quick/ (smoke test)
  python scripts/sweep.py --bench             # throughput with 1 and 2 workers, and their ratio

Every case is cached as JSON in --cache (default runs/sweep_cache/) under a key of its merged scenario,
law, gains and code: a rerun only simulates what changed. Writes <out>/stability_map.md and
<out>/img/stability_map.png (default out: report/). Cases, verdict rule and prediction:
hybrid_analysis.sweep.stability_map; engine: docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from hybrid_analysis.sweep.engine import ClusterSpec
from hybrid_analysis.sweep.map_report import plot_map, summarise, write_summary
from hybrid_analysis.sweep.map_sweep import (
    DELAYS,
    KNOWN_CONTROLLERS,
    MAP_CONTROLLERS,
    PROGRESS_INTERVAL_S,
    MapGrid,
    available_controllers,
    run_map,
)
from hybrid_analysis.sweep.map_sweep import sensor_has_delay as _sensor_has_delay
from hybrid_analysis.sweep.progress import Progress
from hybrid_analysis.sweep.stability_map import MAP_DURATION_S

QUICK_GRID = MapGrid(n_kfp=4, n_stiffness=4)
"""The grid of ``--quick``."""


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(',') if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected comma-separated integers, got {text!r}') from None


def _range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected LO,HI, got {text!r}') from None
    return lo, hi


def parse_args(argv: list[str] | None, root: Path) -> argparse.Namespace:
    """The command line; default folders below ``root`` (the repository for scripts/sweep.py)."""
    g = MapGrid()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--workers', type=int, default=os.cpu_count() or 1, help='local worker processes (default: cores)')
    p.add_argument('--address', default=None, help='Dask scheduler address of a running cluster (tcp://host:8786)')
    p.add_argument('--inline', action='store_true', help='run every case in this process (no cluster; debugging)')
    laws = ', '.join(MAP_CONTROLLERS)
    p.add_argument('--controllers', default=None, help=f'comma-separated laws (default: those of {laws} that build)')
    p.add_argument('--delays', type=_ints, default=DELAYS, help='force delays [periods] (default 0,1,2)')
    p.add_argument('--kfp-range', type=_range, default=(g.kfp_min, g.kfp_max), help='K_fp LO,HI (log grid)')
    p.add_argument('--n-kfp', type=int, default=g.n_kfp, help=f'K_fp points (default {g.n_kfp})')
    p.add_argument('--k-range', type=_range, default=(g.k_min, g.k_max), help='wall stiffness LO,HI [N/m]')
    p.add_argument('--n-k', type=int, default=g.n_stiffness, help=f'stiffness points (default {g.n_stiffness})')
    p.add_argument('--duration', type=float, default=None, help=f'simulated time of a case [s] ({MAP_DURATION_S:g})')
    p.add_argument('--quick', action='store_true', help='4 x 4 grid per delay, into runs/sweep-quick/')
    p.add_argument('--cache', type=Path, default=root / 'runs' / 'sweep_cache', help='per-case JSON cache folder')
    p.add_argument('--out', type=Path, default=None, help='report folder (default report/; --quick: runs/sweep-quick)')
    p.add_argument('--force', action='store_true', help='ignore the cache and re-run every case')
    p.add_argument('--bench', action='store_true', help='measure throughput with 1 and 2 workers and exit')
    p.add_argument('--bench-cases', type=int, default=None, help='cases per throughput measurement')
    p.add_argument('--json', type=Path, default=None, help='also write the summary (or the bench) as JSON here')
    return p.parse_args(argv)


def _grid(args: argparse.Namespace, delays: tuple[int, ...]) -> MapGrid:
    if args.quick:
        return MapGrid(n_kfp=QUICK_GRID.n_kfp, n_stiffness=QUICK_GRID.n_stiffness, delays=delays)
    (kfp_lo, kfp_hi), (k_lo, k_hi) = args.kfp_range, args.k_range
    return MapGrid(kfp_lo, kfp_hi, args.n_kfp, k_lo, k_hi, args.n_k, delays)


def _bench(args: argparse.Namespace) -> int:
    from hybrid_analysis.sweep.bench import BENCH_CASES, throughput_ratio

    result = throughput_ratio(args.bench_cases or BENCH_CASES)
    for key in ('one_worker', 'two_workers'):
        r = result[key]
        print(
            f'{r["workers"]} worker(s): {r["cases"]} cases in {r["seconds"]:.2f} s = {r["cases_per_s"]:.2f} '
            f'cases/s (cluster start {r["startup_s"]:.2f} s, warm-up {r["warm_up_s"]:.2f} s)'
        )
    print(f'ratio 2/1 workers: {result["ratio"]:.2f}')
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + '\n')
    return 0 if not (result['one_worker']['errors'] or result['two_workers']['errors']) else 1


def _cluster(args: argparse.Namespace) -> ClusterSpec:
    if args.inline:
        return ClusterSpec(inline=True)
    return ClusterSpec(workers=max(1, args.workers), address=args.address)


def _choose(args: argparse.Namespace) -> tuple[list[str], tuple[int, ...]]:
    """(laws, delays) to map, after checking what this tree supports (notes on stderr)."""
    candidates = [c.strip() for c in args.controllers.split(',')] if args.controllers else list(MAP_CONTROLLERS)
    unknown = [c for c in candidates if c not in KNOWN_CONTROLLERS]
    if unknown:
        raise ValueError(f'unknown map law {unknown[0]!r} (choose from {", ".join(KNOWN_CONTROLLERS)})')
    controllers, skipped = available_controllers(candidates)
    for name, why in skipped.items():
        print(f'note: {name} is not mapped ({why})', file=sys.stderr)
    delays = tuple(args.delays)
    if any(delays) and not _sensor_has_delay():
        print('note: the sensor has no delay_steps option yet: delay-0 map only', file=sys.stderr)
        delays = (0,)
    return controllers, delays


def main(argv: list[str] | None = None, root: Path | None = None) -> int:
    """Run the map (or ``--bench``); 0 if every case gave a result, 1 if some failed, 2 for bad options."""
    root = Path.cwd() if root is None else root
    args = parse_args(argv, root)
    if args.bench:
        return _bench(args)
    try:
        controllers, delays = _choose(args)
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if not controllers:
        print('error: no law to map', file=sys.stderr)
        return 2
    try:
        cluster, cases = _cluster(args), _grid(args, delays).cases(controllers, args.duration)
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    laws = ', '.join(controllers)
    where = f'{cluster.describe()}; cache {args.cache}'
    print(f'{len(cases)} cases ({laws}; delays {list(delays)}), {where}', file=sys.stderr)
    t0 = time.perf_counter()
    progress = Progress(len(cases), min_interval_s=PROGRESS_INTERVAL_S)
    records = run_map(cases, args.cache, cluster, args.force, progress=progress)
    wall = time.perf_counter() - t0
    out = args.out or (root / 'runs' / 'sweep-quick' if args.quick else root / 'report')
    errors = [r for r in records if r.get('status') != 'ok']
    for r in errors[:5]:
        print(f'error: {r.get("case")}: {r.get("reason")}', file=sys.stderr)
    if len(errors) == len(records):
        print(f'error: all {len(records)} cases failed; no report written', file=sys.stderr)
        return 1
    image = plot_map(records, out / 'img' / 'stability_map.png')
    info: dict[str, Any] = {
        'command': 'python scripts/sweep.py' + (' ' + ' '.join(argv) if argv else ''),
        'where': cluster.describe(),
        'wall_s': wall,
        'duration': args.duration,
        'computed': len(records) - progress.cached,
        'cached': progress.cached,
    }
    summary = write_summary(records, out / 'stability_map.md', image, info)
    rows = summarise(records)
    for r in rows:
        print(
            f'{r["controller"]:14s} delay {r["delay_steps"]}: {r["cases"]} cases, {r["errors"]} errors, '
            f'{r["disagree"]} disagree ({r["disagree_pct"]:.1f} %)',
            file=sys.stderr,
        )
    records_file = Path(args.cache) / ('summary-quick.json' if args.quick else 'summary.json')
    records_file.write_text(json.dumps(records, default=str) + '\n')  # every record of this run, in grid order
    if args.json:
        args.json.write_text(json.dumps({'rows': rows, **info}, indent=1, default=str) + '\n')
    print(f'report: {summary}, {image} ({wall:.0f} s)', file=sys.stderr)
    return 1 if any(r['errors'] for r in rows) else 0
