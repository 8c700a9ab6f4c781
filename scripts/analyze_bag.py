#!/usr/bin/env python3
"""Analyse a recorded run: BAG is a run's bag/ folder (the scenario.yaml beside it is used).

  python scripts/analyze_bag.py runs/circle_step-20261213-120000/bag [--out DIR]

Reads the bag with rosbags only (no ROS needed) and writes metrics.json, timeseries.csv and
plots/ - the same files a headless run writes, so the two can be compared.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hybrid_analysis.analysis import compute_metrics, write_run_outputs
from hybrid_analysis.bag_analysis import BagAnalysisError, status_summary, timeseries_from_bag
from hybrid_bringup.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('bag', type=Path, help='the bag folder (holds metadata.yaml and the .mcap file)')
    p.add_argument('--scenario', type=Path, default=None, help='scenario file (default: BAG/../scenario.yaml)')
    p.add_argument('--follower', default='follower', help='follower namespace to analyse')
    p.add_argument('--out', type=Path, default=None, help='output folder (default: BAG/../analysis)')
    p.add_argument('--no-plots', action='store_true')
    args = p.parse_args(argv)
    scenario_file = args.scenario or args.bag.parent / 'scenario.yaml'
    if not args.bag.is_dir():
        print(f'error: {args.bag} is not a bag folder', file=sys.stderr)
        return 2
    scenario = load_scenario(scenario_file)
    info_file = args.bag.parent / 'run_info.json'
    info = json.loads(info_file.read_text()) if info_file.exists() else {}
    try:
        ts = timeseries_from_bag(args.bag, scenario, args.follower)
    except BagAnalysisError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    counters = status_summary(args.bag, [args.follower])
    metrics = compute_metrics(
        ts,
        scenario,
        mode=info.get('mode', 'bag'),
        wall_time_s=float('nan'),
        dropped_messages=counters['dropped_messages'],
        saturated_steps=counters['saturated_steps'],
    )
    metrics['dropped_by_reason'] = counters['dropped_by_reason']
    metrics['safety_steps'] = counters['safety_steps']
    metrics['complete'] = len(ts) == scenario.steps  # every step of the scenario is in the bag
    out = args.out or args.bag.parent / 'analysis'
    write_run_outputs(ts, scenario, out, metrics, plots=not args.no_plots)
    print(json.dumps(metrics, indent=2))
    print(f'written to {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
