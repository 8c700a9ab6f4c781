"""Compare the follower control laws: controllers x scenarios x perturbations, report/comparison.md.

  python scripts/compare.py                      # full matrix, headless (~2-4 min on one core)
  python scripts/compare.py --quick              # 7 controllers x 2 short cases (used by the tests)
  python scripts/compare.py --controllers hybrid_thesis,parallel --cases circle_step,wall_k1e5

Every run is cached as JSON in --cache (default runs/compare_cache/), keyed by a SHA-256 of
everything that determines it: the perturbed scenario, the controller and its resolved gains, the
headless options and the source of the pure simulation/control modules. Re-running only
simulates what changed. Writes <out>/comparison.md with tables and <out>/img/*.png (default
out: report/). Progress goes to stderr as plain text.

Columns: the laws, and parallel_selected = parallel with its force PI on S_f only (parallel itself is
the textbook form, no selection matrix).

Cases (all on the default scenario circle_step unless named; wall 'sd' = spring_damper, d = 50 N s/m):
the nominal scenarios const_step, circle_step, circle_sine; wall stiffness 1e3/1e4/1e5/1e6 N/m (sd),
each with the force measurement 0, 1 and 2 periods old (sensor.delay_steps);
wall position error +-0.5 % and +-5 mm (sd, k = 1e4; + = wall farther than the leader's reference);
F/T noise sigma 0.1 and 1 N on the force channels, without and with the sensor's 20 Hz low-pass;
controller model link masses +-10 % and +-20 % (plant unchanged); a 1 kg tool on the sensor (centre of
mass 0.1 m along the sensor's y) with a 2 N / 0.2 N m bias; leader acceleration estimated by backward
difference instead of measured; wall friction mu = 0.3 (sd); a leader lagging its own reference
(leader gains / 4 and its own controller model 20 % light: with an exact model and acceleration
feed-forward a computed-torque leader would track perfectly whatever its gains).

--mode lockstep runs each case through the ROS node graph (hybrid_analysis.pipeline.run_graph)
where that is possible: only when the follower node builds its law with make_controller() (else
only hybrid_thesis/position), and not for the headless-only perturbations (model mismatch,
estimated acceleration) - those are reported as not available.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from hybrid_follower.controller_params import controllers_file
from hybrid_follower.hybrid import ALL_CONTROLLERS

from hybrid_analysis.comparison.cases import CASES, CONTROLLER_ORDER, QUICK_CASES, QUICK_DURATION_S, VARIANTS, Case
from hybrid_analysis.comparison.report import write_report
from hybrid_analysis.comparison.runner import run_matrix


def parse_args(argv: list[str] | None, root: Path) -> argparse.Namespace:
    """The command line; default folders below ``root`` (the repository for scripts/compare.py)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        '--mode',
        choices=('headless', 'lockstep'),
        default='headless',
        help='headless (default): in-process loop; lockstep: the ROS node graph where possible',
    )
    p.add_argument(
        '--quick',
        action='store_true',
        help=f'small subset: every controller on {", ".join(QUICK_CASES)}, {QUICK_DURATION_S:g} s',
    )
    p.add_argument('--controllers', default=None, help=f'comma-separated subset of {", ".join(CONTROLLER_ORDER)}')
    p.add_argument('--cases', default=None, help='comma-separated subset of: ' + ', '.join(c.name for c in CASES))
    p.add_argument('--duration', type=float, default=None, help='override every scenario duration [s]')
    p.add_argument(
        '--out',
        type=Path,
        default=None,
        help='report folder (default: report/; with --quick: runs/compare-quick/, so a smoke run '
        'never overwrites the committed report)',
    )
    p.add_argument(
        '--cache',
        type=Path,
        default=root / 'runs' / 'compare_cache',
        help='per-run JSON cache folder (default: runs/compare_cache/)',
    )
    p.add_argument(
        '--jobs',
        type=int,
        default=1,
        help='worker processes for headless runs: 1 (default) runs in this process, N > 1 on a local Dask cluster',
    )
    p.add_argument('--address', default=None, help='run headless cases on the Dask scheduler at this address')
    p.add_argument('--force', action='store_true', help='ignore the cache and re-run everything')
    p.add_argument('--list', action='store_true', help='list cases and controllers and exit')
    return p.parse_args(argv)


def _select(args: argparse.Namespace) -> tuple[list[str], list[Case]] | str:
    """(controllers, cases) chosen by the options, or the error message for an unknown name."""
    controllers = list(CONTROLLER_ORDER)
    if args.controllers:
        controllers = [c.strip() for c in args.controllers.split(',') if c.strip()]
        bad = [c for c in controllers if c not in ALL_CONTROLLERS and c not in VARIANTS]
        if bad:
            return f'unknown controller {bad[0]!r} (choose from {", ".join(CONTROLLER_ORDER)})'
    names = [c.name for c in CASES]
    selected = list(QUICK_CASES) if args.quick else names
    if args.cases:
        selected = [c.strip() for c in args.cases.split(',') if c.strip()]
        bad = [c for c in selected if c not in names]
        if bad:
            return f'unknown case {bad[0]!r} (see --list)'
    return controllers, [c for c in CASES if c.name in selected]


def _write_summary(records: list[dict[str, Any]], cache: Path, quick: bool) -> Path:
    """Every record without its time series and configuration: ``summary[-quick].json`` in the cache folder."""
    summary = cache / ('summary-quick.json' if quick else 'summary.json')
    summary.write_text(
        json.dumps(
            [{k: v for k, v in r.items() if k not in ('series', 'config')} for r in records], indent=1, default=str
        )
        + '\n'
    )
    return summary


def main(argv: list[str] | None = None, root: Path | None = None) -> int:
    """Run the comparison; 0 if every run gave a result, 1 if some failed with an error, 2 for bad options.

    ``root``: where the default cache (``runs/compare_cache``) and report folders (``report/``,
    ``runs/compare-quick``) live; the working directory when not given.
    """
    root = Path.cwd() if root is None else root
    raw = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(raw, root)
    if args.list:
        for c in CASES:
            print(f'{c.name:22s} {c.family:20s} {c.label}')
        print('controllers:', ', '.join(CONTROLLER_ORDER))
        return 0
    selection = _select(args)
    if isinstance(selection, str):
        print(f'error: {selection}', file=sys.stderr)
        return 2
    controllers, cases = selection
    duration = args.duration if args.duration is not None else (QUICK_DURATION_S if args.quick else None)
    if args.mode == 'lockstep' and args.jobs > 1:
        print('note: lockstep runs one graph at a time (--jobs ignored)', file=sys.stderr)
    print(
        f'{len(cases)} cases x {len(controllers)} controllers = {len(cases) * len(controllers)} runs '
        f'({args.mode}); cache {args.cache}; gains {controllers_file()}',
        file=sys.stderr,
    )
    jobs = max(1, args.jobs)
    records = run_matrix(cases, controllers, duration, args.mode, args.cache, jobs, args.force, args.address)
    out = args.out or (root / 'runs' / 'compare-quick' if args.quick else root / 'report')
    report = write_report(records, cases, controllers, out, raw, args.quick, duration, args.mode)
    summary = _write_summary(records, args.cache, args.quick)
    errors = [r for r in records if r.get('status') == 'error']
    n_unstable = sum(r.get('status') == 'unstable' for r in records)
    print(f'report: {report} ({n_unstable} unstable runs); per-run metrics: {summary}', file=sys.stderr)
    for r in errors:
        print(f'error: {r["case"]}/{r["controller"]}: {r.get("reason")}', file=sys.stderr)
    return 1 if errors else 0
