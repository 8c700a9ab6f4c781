#!/usr/bin/env python3
"""Run a scenario of the thesis's chapter 5 and analyse it.

  python scripts/run_all.py --scenario circle_step --mode headless
  python scripts/run_all.py --all --mode headless
  python scripts/run_all.py --scenario circle_step --compose    # every node in one process

Writes metrics.json, timeseries.csv, scenario.yaml and plots/ into runs/<scenario>-<timestamp>/
(or --out DIR). Exit status 0 only when every requested run completed. Ctrl-C or SIGTERM during a graph
run stops every node and still writes metrics.json for the part that ran, marked "complete": false.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from datetime import datetime
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')

from arm_sim.ik import UnreachablePoseError
from arm_sim.plant import PlantDivergedError
from hybrid_analysis.pipeline import run_headless
from hybrid_bringup.graph_runner import GraphRunError, GraphRunInterrupted
from hybrid_bringup.scenario import load_scenario, scenario_names
from hybrid_common.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
MODES = ('lockstep', 'realtime', 'headless')


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        '--scenario',
        default='circle_step',
        help=f'scenario name ({", ".join(scenario_names())}) or path of a scenario YAML file (default: circle_step)',
    )
    p.add_argument(
        '--mode',
        choices=MODES,
        default='lockstep',
        help='lockstep: node graph on sim time (deterministic); realtime: node graph on the wall '
        'clock at 100 Hz; headless: the same loop in-process without ROS (default: lockstep)',
    )
    p.add_argument('--duration', type=float, default=None, help='override the scenario duration [s]')
    p.add_argument(
        '--out',
        type=Path,
        default=None,
        help='output folder (default runs/<scenario>-<timestamp>; with --all, a parent folder)',
    )
    p.add_argument('--all', action='store_true', help='run every scenario of config/scenarios/ and write a summary')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    p.add_argument(
        '--report',
        type=Path,
        default=None,
        help='with --all: where to write index.md (default report/ for lockstep, else inside --out)',
    )
    p.add_argument(
        '--followers',
        type=int,
        default=1,
        help='graph modes: number of followers driven by the one leader, each with its own plant, wall, '
        "sensor and controller in namespaces follower_1..N (default 1: namespace 'follower')",
    )
    p.add_argument(
        '--compose',
        action='store_true',
        help='graph modes: every node as its own node object in one process with one executor (ROS 2 '
        'composition; same names, topics, parameters and bag) instead of one process per node',
    )
    p.add_argument(
        '--domain-id',
        type=int,
        default=None,
        help='ROS_DOMAIN_ID for the run (default: derived from the process id, printed at start)',
    )
    p.add_argument(
        '--rt-priority',
        type=int,
        default=0,
        metavar='N',
        help='realtime mode: run every node under SCHED_FIFO priority N (1-99) and the recorder under N-10, '
        "as 'chrt -f N' would; needs CAP_SYS_NICE, else the nodes warn and run normally (default 0: "
        'normal scheduling)',
    )
    p.add_argument(
        '--markers',
        action='store_true',
        help='graph modes: also run the markers node (/markers, visualization_msgs/MarkerArray in frame world: '
        'arms, wall, force arrow, leader path) for RViz or Foxglove',
    )
    p.add_argument(
        '--view',
        action='store_true',
        help='graph modes: also serve the live 3D browser view (meshcat, 127.0.0.1 only; the URL is printed) '
        'and the markers; best watched with --mode realtime',
    )
    args = p.parse_args(argv)
    if not 0 <= args.rt_priority <= 99:
        p.error(f'--rt-priority: expected 0..99, got {args.rt_priority}')
    if args.compose and args.mode == 'headless':
        p.error('--compose: needs a graph mode (lockstep or realtime); headless runs no nodes')
    if (args.markers or args.view) and args.mode == 'headless':
        p.error('--markers/--view: need a graph mode (lockstep or realtime); headless has no ROS graph to show')
    return args


def check_writable(folder: Path, needed_bytes: int = 0) -> None:
    """Fail before the run, not in the middle of it: the folder (and, in graph modes, its bag/ and
    logs/ subfolders) must be creatable and writable, and the file system must have ``needed_bytes``
    free (graph modes: the estimated bag size with a margin)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f'error: output folder {folder} cannot be created ({exc.strerror})') from None
    probe = folder / '.write_probe'
    try:
        probe.write_bytes(b'0' * 1024 * 1024)
        if needed_bytes:
            (folder / '.write_probe_dir').mkdir(exist_ok=True)
            (folder / '.write_probe_dir').rmdir()
    except OSError as exc:
        raise SystemExit(f'error: output folder {folder} is not writable ({exc.strerror})') from None
    finally:
        probe.unlink(missing_ok=True)
    if needed_bytes:
        free = shutil.disk_usage(folder).free
        if free < needed_bytes:
            raise SystemExit(
                f'error: output folder {folder} has {free / 1e6:.1f} MB free, the run needs about '
                f'{needed_bytes / 1e6:.1f} MB (bag and logs); free space or choose another --out'
            )


def run_one(
    name: str,
    mode: str,
    duration: float | None,
    out_dir: Path,
    plots: bool,
    followers: int = 1,
    domain_id: int | None = None,
    rt_priority: int = 0,
    live: str = '',
    compose: bool = False,
) -> dict:
    scenario = load_scenario(name)
    if duration is not None:
        scenario = scenario.with_duration(duration)
    if mode == 'headless':
        check_writable(out_dir)
    else:
        from hybrid_bringup.graph_runner import estimate_bag_bytes

        check_writable(out_dir, estimate_bag_bytes(scenario.steps, max(followers, 1)))
    if mode != 'headless' and (out_dir / 'bag').exists():
        raise ConfigError(f'{out_dir / "bag"} exists already: choose another --out folder')
    if mode == 'headless':
        return run_headless(scenario, out_dir, plots)
    from arm_sim.model import ArmModel
    from hybrid_analysis.pipeline import run_graph  # the multi-process node graph
    from hybrid_bringup.headless import initial_states

    initial_states(ArmModel(scenario.robot), scenario)  # an unreachable X(0) fails here, before any process starts
    if followers < 1:
        raise ConfigError(f'--followers: expected an integer >= 1, got {followers}')
    if not live:
        return run_graph(
            scenario,
            out_dir,
            mode=mode,
            plots=plots,
            followers=followers,
            domain_id=domain_id,
            rt_priority=rt_priority,
            compose=compose,
        )
    from hybrid_bringup.graph_runner import follower_namespaces
    from hybrid_bringup.live_view import live_view
    from hybrid_bringup.processes import isolated_env

    env = isolated_env(domain_id)  # the graph's environment: the markers node must share its ROS_DOMAIN_ID
    with live_view(name, out_dir, env, follower_namespaces(followers), browser=live == 'view') as url:
        if url:
            print(f'browser view: {url} (open it on this machine; it closes when the run ends)', flush=True)
        return run_graph(
            scenario,
            out_dir,
            mode=mode,
            plots=plots,
            followers=followers,
            domain_id=int(env['ROS_DOMAIN_ID']),
            rt_priority=rt_priority,
            compose=compose,
        )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
    names = scenario_names() if args.all else [args.scenario]
    results = {}
    failed = []
    for name in names:
        label = Path(name).stem
        if args.all:
            out = (args.out or ROOT / 'runs' / f'all-{stamp}') / label
        else:
            out = args.out or ROOT / 'runs' / f'{label}-{stamp}'
        try:
            live = 'view' if args.view else 'markers' if args.markers else ''
            metrics = run_one(
                name,
                args.mode,
                args.duration,
                out,
                not args.no_plots,
                args.followers,
                args.domain_id,
                args.rt_priority,
                live,
                args.compose,
            )
        except (ConfigError, UnreachablePoseError) as exc:
            print(f'error: {exc}', file=sys.stderr)
            failed.append(label)
            continue
        except GraphRunInterrupted as exc:  # Ctrl-C / SIGTERM: the part that ran is analysed; no further scenario
            print(f'error: scenario {label}: {exc}', file=sys.stderr)
            for note in getattr(exc, '__notes__', []):
                print(f'  {note}', file=sys.stderr)
            if exc.metrics is not None:
                print(f'  metrics of the part that ran (complete: false): {out / "metrics.json"}', file=sys.stderr)
            failed.append(label)
            break
        except GraphRunError as exc:
            print(f'error: scenario {label}: {exc}', file=sys.stderr)
            failed.append(label)
            continue
        except PlantDivergedError as exc:
            print(f'error: scenario {label}: simulation diverged ({exc})', file=sys.stderr)
            failed.append(label)
            continue
        results[label] = metrics
        print(
            f'{label}: {args.mode} run done in {metrics["wall_time_s"]:.2f} s '
            f'(real-time factor {metrics["real_time_factor"]:.1f}); results in {out}'
        )
        where = [f'metrics {out / "metrics.json"}']
        if (out / 'bag').exists():
            where.append(f'bag {out / "bag"}')
        if (out / 'plots').exists():
            where.append(f'plots {out / "plots"}')
        print('  ' + ', '.join(where))
        print(json.dumps(metrics, indent=2))
    if args.all and results:
        parent = args.out or ROOT / 'runs' / f'all-{stamp}'
        (parent / 'summary.json').write_text(json.dumps(results, indent=2) + '\n')
        print(f'summary: {parent / "summary.json"}')
        from hybrid_analysis.report import write_report

        report_dir = args.report or (ROOT / 'report' if args.mode == 'lockstep' else parent / 'report')
        print(f'report: {write_report(parent, report_dir)}')
    if failed:
        print(f'failed: {", ".join(failed)}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
