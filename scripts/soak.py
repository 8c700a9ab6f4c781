#!/usr/bin/env python3
"""Soak: a long realtime run with several followers, random stalls and a stream of malformed foreign messages.

  python scripts/soak.py                       # 30 min, 4 followers, extra/stall_contact
  python scripts/soak.py --minutes 2 --out /tmp/soak

The graph runs in realtime through :func:`hybrid_bringup.graph_runner.record_graph` (every node its own
process). Beside it, from t_0 on:

* **stalls**: a seeded plan (:func:`stall_plan`) stops random node processes with SIGSTOP and resumes them
  with SIGCONT, each stall up to ``--max-stall`` s (default 2), one node at a time or, with probability
  ``--all-share``, every node of the graph at once; none in the first and last ``--quiet`` seconds;
* **foreign messages**: ``scripts/foreign_messages.py`` publishes ``--foreign-rate`` malformed messages a
  second on the graph's topics (wrong-length or NaN joint states and commands, unknown joint names, stale,
  future and off-grid stamps, NaN and wrongly framed wrenches, bad trajectories, bad F_d overrides);
* **memory**: the RSS of every node process (``VmRSS`` of ``/proc/<pid>/status``) every ``--rss-every`` s.

Afterwards (``scripts/soak_report.py``) it reports, into ``soak.json`` (and a printed summary and table,
and ``soak_rss.png``): divergences (a plant that raised ``PlantDivergedError``, an arm with a non-finite
recorded state: must be 0), the dropped and late counters (the followers' ``/diagnostics``, the nodes' loop
timing, the drops every node logged), the bag's completeness (every step each node published is in the bag,
none twice; it opens with rosbags), the contact force against ``max_contact_force``, and the RSS of every
node over time (growth after warm-up at most ``--max-rss-growth``, default 5 %). Exit status 0 only when
the run completed, nothing diverged, the bag is complete and no node's RSS grew beyond the bound.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # soak_report, foreign_messages (siblings)

from hybrid_analysis.bag_analysis import realtime_timing, status_summary
from hybrid_bringup.graph_runner import GraphRunError, follower_namespaces, node_name, record_graph
from hybrid_bringup.processes import NodeProcess, isolated_env
from hybrid_bringup.scenario import load_scenario
from hybrid_common.graph import CONTROLLER, COORDINATOR, PLANT, RECORDER, SENSOR
from hybrid_follower.safety_params import SafetyParams
from soak_report import completeness, plot_rss, print_summary, published_steps, rss_growth, scan_bag

ROOT = Path(__file__).resolve().parents[1]
FOREIGN_SCRIPT = Path(__file__).resolve().parent / 'foreign_messages.py'
START_MARK = 'publishing t_0'
"""The coordinator's log line when the graph starts stepping (t_0 of the stall plan and of the RSS samples)."""
MIN_STALL_S = 0.05
"""The shortest planned stall."""
FOREIGN_DELAY_S = 1.0
"""The foreign node starts this long after t_0 (after the start barrier; every receiver has a step reference)."""
MONITOR_FILE = 'monitor.json'
"""What the side work recorded (the run's options, the stalls as executed, the RSS samples, the failure), written
before the analysis so that ``--analyse-only`` can repeat it."""
RUN_OPTIONS = ('scenario', 'minutes', 'followers', 'seed')
"""The options ``--analyse-only`` takes from ``monitor.json``."""
DROP_LOG = re.compile(r'dropped \[(\w+)\] \((\d+) for this reason')


@dataclass(frozen=True)
class Stall:
    """One planned stall: ``start_s`` after t_0, ``length_s`` long, of the node processes ``targets``."""

    start_s: float
    length_s: float
    targets: tuple[str, ...]


def graph_nodes(followers: int) -> list[str]:
    """Every node process of a realtime graph with ``followers`` followers, by name."""
    names = [node_name(RECORDER), node_name(PLANT, 'leader'), node_name(CONTROLLER, 'leader')]
    for ns in follower_namespaces(followers):
        names += [node_name(PLANT, ns), node_name(SENSOR, ns), node_name(CONTROLLER, ns)]
    return [*names, node_name(COORDINATOR)]


def stall_plan(
    seed: int,
    duration_s: float,
    nodes: list[str],
    mean_gap_s: float = 20.0,
    max_stall_s: float = 2.0,
    all_share: float = 0.1,
    quiet_s: float = 5.0,
) -> list[Stall]:
    """The seeded stalls of a run: gaps exponential with mean ``mean_gap_s`` (end of one stall to the start of
    the next), lengths uniform in [:data:`MIN_STALL_S`, ``max_stall_s``], one random node or (probability
    ``all_share``) all of them; none before ``quiet_s`` or ending after ``duration_s - quiet_s``."""
    if not (mean_gap_s > 0 and max_stall_s >= MIN_STALL_S and 0 <= all_share <= 1 and nodes):
        raise ValueError('stall_plan: need mean_gap_s > 0, max_stall_s >= 0.05, 0 <= all_share <= 1 and nodes')
    rng = random.Random(seed)
    plan: list[Stall] = []
    t = quiet_s
    while True:
        t += rng.expovariate(1.0 / mean_gap_s)
        length = rng.uniform(MIN_STALL_S, max_stall_s)
        targets = tuple(nodes) if rng.random() < all_share else (rng.choice(nodes),)
        if t + length > duration_s - quiet_s:
            return plan
        plan.append(Stall(round(t, 3), round(length, 3), targets))
        t += length


class Monitors:
    """The soak's side work during the run (one thread, plus the RSS sampler and the foreign node process)."""

    def __init__(self, out: Path, plan: list[Stall], rss_every_s: float, foreign_argv: list[str] | None, env: dict):
        self.out, self.plan, self.rss_every_s, self.foreign_argv, self.env = out, plan, rss_every_s, foreign_argv, env
        self.stop_event = threading.Event()
        self.t0: float | None = None  # monotonic time of t_0
        self.pids: dict[str, int] = {}
        self.rss: dict[str, list[tuple[float, float]]] = {}
        self.done: list[dict[str, Any]] = []  # the stalls as executed: start, length, targets
        self.foreign: NodeProcess | None = None
        self._threads = [threading.Thread(target=t, daemon=True) for t in (self._stalls, self._sample)]

    def start(self) -> None:
        for thread in self._threads:
            thread.start()

    def _wait_for_start(self) -> bool:
        log, pid_file = self.out / 'logs' / 'coordinator.log', self.out / 'logs' / 'pids.json'
        while not self.stop_event.is_set():
            if log.exists() and START_MARK in log.read_text(errors='replace'):
                self.t0 = time.monotonic()
                self.pids = {name: pid for name, pid in json.loads(pid_file.read_text()).items()}
                return True
            self.stop_event.wait(0.02)
        return False

    def _stalls(self) -> None:
        if not self._wait_for_start():
            return
        assert self.t0 is not None
        if self.foreign_argv and not self.stop_event.wait(FOREIGN_DELAY_S):
            self.foreign = NodeProcess('/soak_foreign_messages', self.foreign_argv, self.out / 'logs' / 'foreign.log')
            self.foreign.start(self.env)
        for stall in self.plan:
            if self.stop_event.wait(max(0.0, self.t0 + stall.start_s - time.monotonic())):
                return
            pids = [self.pids[name] for name in stall.targets if name in self.pids]
            began = time.monotonic()
            try:
                _signal_all(pids, signal.SIGSTOP)
                time.sleep(stall.length_s)  # not cut short: a stopped graph must be resumed whatever happens
            finally:
                _signal_all(pids, signal.SIGCONT)
            ended = time.monotonic()
            self.done.append({'start_s': began - self.t0, 'length_s': ended - began, 'targets': list(stall.targets)})
        # The foreign node's PR_SET_PDEATHSIG fires when the *thread* that started it ends: stay until the stop.
        self.stop_event.wait()

    def _sample(self) -> None:
        while self.t0 is None:
            if self.stop_event.wait(0.05):
                return
        while True:
            now = time.monotonic() - self.t0
            for name, pid in self.pids.items():
                kb = _rss_kb(pid)
                if kb is not None:
                    self.rss.setdefault(name, []).append((round(now, 2), kb))
            if self.stop_event.wait(self.rss_every_s):
                return

    def stop(self) -> None:
        """End the side work: no further stall (a running one ends with its SIGCONT), the foreign node stopped."""
        self.stop_event.set()
        for thread in self._threads:
            thread.join(timeout=10)
        _signal_all(list(self.pids.values()), signal.SIGCONT)  # belt and braces: nothing stays stopped
        if self.foreign is not None and self.foreign.process is not None:
            self.foreign.process.send_signal(signal.SIGINT)
            try:
                self.foreign.process.wait(timeout=10)
            except Exception:
                self.foreign.process.kill()
                self.foreign.process.wait()
            self.foreign.log.close()


def _signal_all(pids: list[int], sig: signal.Signals) -> None:
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def _rss_kb(pid: int) -> float | None:
    """``VmRSS`` of a live process [kB] (None: gone, or a zombie without one)."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return float(line.split()[1])
    except OSError:
        pass
    return None


def logged_drops(logs: Path) -> dict[str, dict[str, int]]:
    """Node -> reason -> the highest running drop count its log shows (a lower bound: the warnings are throttled)."""
    out: dict[str, dict[str, int]] = {}
    for log in sorted(logs.rglob('*.log')):
        counts: dict[str, int] = {}
        for reason, n in DROP_LOG.findall(log.read_text(errors='replace')):
            counts[reason] = max(counts.get(reason, 0), int(n))
        if counts:
            out['/' + str(log.relative_to(logs).with_suffix(''))] = counts
    return out


def foreign_sent(path: Path) -> dict[str, Any]:
    """What the foreign node sent: totals by fault and by the reason it must be dropped for."""
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    by_fault: dict[str, int] = {}
    by_reason: dict[str, int] = {}
    for r in rows:
        by_fault[r['fault']] = by_fault.get(r['fault'], 0) + 1
        by_reason[r['reason']] = by_reason.get(r['reason'], 0) + 1
    return {'sent': len(rows), 'by_fault': by_fault, 'by_reason': by_reason}


def divergences(failure: str | None, non_finite: dict[str, int]) -> list[str]:
    """The diverged arms: a node that failed on a non-finite state, an arm with a non-finite recorded state."""
    out = []
    if failure and ('PlantDivergedError' in failure or 'non-finite' in failure):
        match = re.search(r'node (\S+) ', failure)
        out.append(match.group(1) if match else 'unknown node')
    out += [f'{topic} ({n} non-finite states)' for topic, n in sorted(non_finite.items()) if n]
    return out


def analyse(
    args: argparse.Namespace,
    scenario: Any,
    stalls: list[dict[str, Any]],
    rss: dict[str, list[tuple[float, float]]],
    failure: str | None,
) -> dict[str, Any]:
    """Every figure of the run (see the module docstring) from the bag, the logs, the executed ``stalls`` and
    the ``rss`` samples of every node."""
    namespaces = follower_namespaces(args.followers)
    bag = args.out / 'bag'
    max_force = SafetyParams().max_contact_force
    result: dict[str, Any] = {
        'scenario': scenario.name,
        'minutes': args.minutes,
        'followers': args.followers,
        'seed': args.seed,
        'completed': failure is None,
        'failure': failure,
        'stalls': stalls,
        'foreign': foreign_sent(args.out / 'foreign_messages.jsonl'),
    }
    if not (bag / 'metadata.yaml').exists():
        result['divergences'] = divergences(failure, {})
        result['checks'] = {'completed': False, 'bag_opens': False}
        return result
    scan = scan_bag(bag, 'leader', namespaces, scenario.control_period, max_force)
    result['divergences'] = divergences(failure, scan.non_finite_states)
    result['bag'] = completeness(scan, published_steps(bag))
    result['foreign']['recorded'] = sum(t.foreign for t in scan.topics.values())
    result['force'] = {
        'max_contact_force_N': max_force,
        'peak_N': scan.peak_force_N,
        'steps_over_limit': dict(scan.steps_over_limit),
        'non_finite_steps': dict(scan.non_finite_forces),
    }
    timing = realtime_timing(bag, ['leader', *namespaces], scenario.control_period)
    result['counters'] = {
        'followers': status_summary(bag, namespaces),
        'realtime': {k: v for k, v in timing.items() if k != 'nodes'},
        'nodes': {
            name: {k: node[k] for k in ('cycles', 'missed_cycles', 'late_commands') if k in node}
            for name, node in timing.get('nodes', {}).items()
        },
        'logged_drops': logged_drops(args.out / 'logs'),
    }
    warmup = args.warmup if args.warmup is not None else min(300.0, max(30.0, 0.1 * scenario.duration))
    result['rss'] = {'warmup_s': warmup, 'nodes': {n: rss_growth(s, warmup) for n, s in rss.items()}}
    growth = [r['growth'] for r in result['rss']['nodes'].values()]
    result['checks'] = {
        'completed': failure is None,
        'no_divergence': not result['divergences'],
        'bag_complete': result['bag']['complete'],
        'rss_growth_within_bound': bool(growth) and all(g is not None and g <= args.max_rss_growth for g in growth),
    }
    plot_rss(args.out / 'soak_rss.png', rss, [(s['start_s'], s['length_s']) for s in stalls], warmup)
    return result


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--minutes', type=float, default=30.0, help='simulated = wall time of the run (default 30)')
    p.add_argument('--followers', type=int, default=4, help='followers driven by the leader (default 4)')
    p.add_argument(
        '--scenario',
        default='extra/stall_contact',
        help='scenario name or file (default extra/stall_contact: in contact, a force gain that tolerates late '
        'commands, and no pi-rad start as the thesis scenarios have, which diverges when commands come late)',
    )
    p.add_argument('--seed', type=int, default=1, help='seed of the stall plan and the foreign messages')
    p.add_argument('--stall-every', type=float, default=20.0, help='mean gap between stalls [s] (default 20)')
    p.add_argument('--max-stall', type=float, default=2.0, help='longest stall [s] (default 2)')
    p.add_argument('--all-share', type=float, default=0.1, help='share of stalls of every node at once (0.1)')
    p.add_argument('--quiet', type=float, default=5.0, help='no stall this long after t_0 and before the end [s]')
    p.add_argument('--foreign-rate', type=float, default=20.0, help='malformed messages per second (0: none)')
    p.add_argument('--rss-every', type=float, default=5.0, help='RSS sampling period [s] (default 5)')
    p.add_argument('--warmup', type=float, default=None, help='RSS warm-up [s] (default 10 %% of the run, 30-300)')
    p.add_argument('--max-rss-growth', type=float, default=0.05, help='RSS growth bound after warm-up (0.05)')
    p.add_argument('--rt-priority', type=int, default=0, help='SCHED_FIFO priority of the nodes (default 0)')
    p.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID (default 160 + pid %% 30)')
    p.add_argument('--out', type=Path, default=None, help='output folder (default runs/soak-<timestamp>)')
    p.add_argument(
        '--analyse-only',
        action='store_true',
        help="analyse the soak in --out again (its monitor.json: the run's options, stalls and RSS samples)",
    )
    args = p.parse_args(argv)
    if args.analyse_only:
        if args.out is None or not (args.out / MONITOR_FILE).exists():
            p.error(f'--analyse-only needs --out with a {MONITOR_FILE}')
        saved = json.loads((args.out / MONITOR_FILE).read_text())['options']
        for key in RUN_OPTIONS:
            setattr(args, key, saved[key])
    if not (args.minutes > 0 and args.followers >= 1 and args.rss_every > 0 and args.foreign_rate >= 0):
        p.error('--minutes, --rss-every must be positive, --followers >= 1, --foreign-rate >= 0')
    args.out = args.out or ROOT / 'runs' / f'soak-{datetime.now():%Y%m%d-%H%M%S}'
    args.domain_id = args.domain_id if args.domain_id is not None else 160 + os.getpid() % 30
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    scenario = load_scenario(args.scenario).with_duration(args.minutes * 60)
    if args.analyse_only:
        saved = json.loads((args.out / MONITOR_FILE).read_text())
        rss = {name: [tuple(s) for s in samples] for name, samples in saved['rss'].items()}
        return report(args, analyse(args, scenario, saved['stalls'], rss, saved['failure']))
    args.out.mkdir(parents=True, exist_ok=True)
    nodes = graph_nodes(args.followers)
    plan = stall_plan(args.seed, scenario.duration, nodes, args.stall_every, args.max_stall, args.all_share, args.quiet)
    (args.out / 'stall_plan.json').write_text(json.dumps([asdict(s) for s in plan], indent=1) + '\n')
    foreign = None
    if args.foreign_rate > 0:
        foreign = [
            sys.executable,
            str(FOREIGN_SCRIPT),
            str(args.out / 'foreign_messages.jsonl'),
            '--followers',
            *follower_namespaces(args.followers),
            '--rate',
            str(args.foreign_rate),
            '--seed',
            str(args.seed),
            '--joints',
            str(scenario.robot.n_joints),
            '--period',
            str(scenario.control_period),
            '--sensor-frame',
            scenario.sensor.frame_id,
        ]
    monitors = Monitors(args.out, plan, args.rss_every, foreign, isolated_env(args.domain_id))
    print(f'soak: {len(plan)} stalls planned over {args.minutes:g} min; output in {args.out}', flush=True)
    monitors.start()
    failure = None
    try:
        record_graph(
            scenario,
            args.out,
            mode='realtime',
            followers=args.followers,
            domain_id=args.domain_id,
            rt_priority=args.rt_priority,
        )
    except GraphRunError as exc:
        failure = str(exc)
    finally:
        monitors.stop()
    options = {key: getattr(args, key) for key in RUN_OPTIONS}
    monitor = {'options': options, 'failure': failure, 'stalls': monitors.done, 'rss': monitors.rss}
    (args.out / MONITOR_FILE).write_text(json.dumps(monitor) + '\n')
    return report(args, analyse(args, scenario, monitors.done, monitors.rss, failure))


def report(args: argparse.Namespace, result: dict[str, Any]) -> int:
    """Write ``soak.json``, print the summary; the exit status (0: every check passed)."""
    (args.out / 'soak.json').write_text(json.dumps(result, indent=1, default=float) + '\n')
    print_summary(result)
    print(f'  written: {args.out / "soak.json"}, {args.out / "soak_rss.png"}')
    return 0 if all(result['checks'].values()) else 1


if __name__ == '__main__':
    sys.exit(main())
