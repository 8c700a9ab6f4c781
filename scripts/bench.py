#!/usr/bin/env python3
"""Benchmarks: cost of one control step, plant step, headless and graph real-time factors.

  python scripts/bench.py [--quick] [--json FILE] [--no-graph] [--no-engines] [--realtime-seconds S] [--domain-id N]

Every timing is a median (and p99) over repeats, and every comparison is a ratio measured side
by side in this same run (the machine is shared and noisy). No figure here is asserted by a test;
``--quick`` only shortens the runs (CI checks that the figures are produced and finite).
The realtime runs (beside a machine-stall probe) are ``scripts/realtime_bench.py``; the plant engines
(builtin, MuJoCo) per robot (thesis arm, UR5, Panda) ``scripts/engine_bench.py``; the lockstep graph
through separate processes and composed in one process, with their memory, ``scripts/graph_bench.py``.
The closing table sets each figure beside its "before" (measured in this run where one exists: the
plant's RK4 step as written before, the multi-process graph) and the target of issue 15.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')

import numpy as np
import pinocchio as pin
from bench_targets import COMPOSED_REALTIME_FOLLOWERS, print_targets
from engine_bench import bench_engines, print_engines
from graph_bench import bench_lockstep_scaling, print_scaling
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario, load_scenario
from realtime_bench import bench_realtime, bench_realtime_runs


def interleaved_timing(
    fns: dict[str, object], repeats: int, rounds: int = 30, base: str = 'pinocchio_all_terms_us'
) -> dict[str, object]:
    """Per function: median and p99 of one call [µs], and its ratio to ``base``.

    The functions are timed side by side: ``rounds`` rounds, each calling every function
    ``repeats / rounds`` times in turn, so a burst of load from another tenant of this shared
    machine hits all of them alike. The ratio is the median over rounds of (round median / base's
    round median); median and p99 are over every call.
    """
    batch = max(5, repeats // rounds)
    clock = time.perf_counter_ns
    samples = {name: [] for name in fns}
    round_medians = {name: [] for name in fns}
    for fn in fns.values():  # warm-up
        for _ in range(20):
            fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            times = np.empty(batch)
            for i in range(batch):
                t0 = clock()
                fn()
                times[i] = clock() - t0
            samples[name].append(times)
            round_medians[name].append(np.median(times))
    out: dict[str, object] = {}
    base_rounds = np.array(round_medians[base])
    for name in fns:
        allt = np.concatenate(samples[name]) / 1e3
        out[name] = {'median': float(np.median(allt)), 'p99': float(np.percentile(allt, 99))}
        if name != base:
            out[name[:-3] + '_ratio'] = float(np.median(np.array(round_medians[name]) / base_rounds))
    return out


def cpu_name() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {'python': platform.python_version()}
    for dist in ('numpy', 'pin', 'rosbags', 'ros-jazzy-rclpy'):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            out[dist] = 'not installed'
    return out


def bench_control(repeats: int) -> dict[str, object]:
    """Per-step costs at one state in contact, each timed side by side with one ``computeAllTerms``.

    ``control_step_us`` is the follower's complete hybrid law given X_l (model terms, J_a, J̇_a q̇,
    W, 4.29-4.32: ``HybridController.compute``); ``control_step_with_leader_us`` adds the leader's
    X_l, Ẋ_l, Ẍ_l from its joint state (``LeaderObserver.motion``); ``safe_step_us`` is what the
    follower node calls per step (both, plus the safety layer's guards and saturation);
    ``reference_*`` is the readable form of the law, :mod:`hybrid_follower.thesis_law` (every matrix
    formed) - the "before" figure, measured in the same run.
    """
    st = _contact_state()
    fns = _step_functions(st)
    results = interleaved_timing(fns, repeats)
    plant = interleaved_timing(
        {
            'pinocchio_all_terms_us': fns['pinocchio_all_terms_us'],
            'plant_step_us': _plant_step(st),
            'reference_plant_step_us': _plant_step(st, reference=True),
        },
        max(200, repeats // 5),
    )
    results['plant_step_us'], results['plant_step_ratio'] = plant['plant_step_us'], plant['plant_step_ratio']
    results['reference_plant_step_us'] = plant['reference_plant_step_us']
    results['reference_plant_step_ratio'] = plant['reference_plant_step_ratio']
    results['plant_step_identical_to_reference'] = _plant_matches_reference(st)
    results['plant_substeps'] = st.sc.plant.substeps
    results['control_step_speedup'] = (
        results['reference_control_step_us']['median'] / results['control_step_us']['median']
    )
    return results


@dataclass(frozen=True)
class ContactState:
    """The state the per-step costs are timed at: circle_step after 250 steps (in contact, moving along the circle)."""

    sc: Scenario
    sim: HeadlessSimulation
    q: np.ndarray  # follower joint state
    qd: np.ndarray
    ql: np.ndarray  # leader joint state and measured acceleration
    qdl: np.ndarray
    qddl: np.ndarray
    wrench: np.ndarray  # the sensor's measurement at (q, qd)
    f_d: np.ndarray  # F_d at t = 2.5 s


def _contact_state() -> ContactState:
    """Run circle_step headless for 250 steps and copy the state out (:class:`ContactState`)."""
    sc = load_scenario('circle_step')
    sim = HeadlessSimulation(sc)
    sim.run(250)  # a state in contact, moving along the circle
    fp, lp = sim.follower_plant, sim.leader_plant
    q, qd = fp.q.copy(), fp.qd.copy()
    ql, qdl, qddl = lp.q.copy(), lp.qd.copy(), lp.measured_acceleration()
    wrench = sim.sensor.measure(q, qd)
    f_d = sc.follower.force_reference.wrench(2.5)
    return ContactState(sc, sim, q, qd, ql, qdl, qddl, wrench, f_d)


def _step_functions(st: ContactState) -> dict[str, Callable[[], object]]:
    """Name -> one call of each per-step computation at ``st`` (the laws, observers, safety layer)."""
    from dataclasses import replace

    from hybrid_follower.controllers import make_controller
    from hybrid_follower.hybrid import COMPARISON_CONTROLLERS
    from hybrid_follower.safety import SafeController
    from hybrid_follower.thesis_law import ThesisLaw, ThesisLeaderObserver

    sc, sim = st.sc, st.sim
    q, qd, ql, qdl, qddl, wrench, f_d = st.q, st.qd, st.ql, st.qdl, st.qddl, st.wrench, st.f_d
    model, data = sim.model.model, sim.model.new_data()
    leader = sim.observer.motion(ql, qdl, qddl)
    law, observer = sim.controller, sim.observer
    reference_law, reference_observer = ThesisLaw(sim.model, sc.follower.control), ThesisLeaderObserver(sim.model)
    safe = SafeController(sim.model, sc.follower.control, observer, sc.robot.torque_limits, period=sc.control_period)
    leader_state = (ql, qdl, qddl)
    fns = {
        'pinocchio_all_terms_us': lambda: pin.computeAllTerms(model, data, q, qd),
        'control_step_us': lambda: law.compute(q, qd, leader, wrench, f_d, 'sensor'),
        'leader_observer_us': lambda: observer.motion(ql, qdl, qddl),
        'control_step_with_leader_us': lambda: law.compute(
            q, qd, observer.motion(ql, qdl, qddl), wrench, f_d, 'sensor'
        ),
        'safe_step_us': lambda: safe.step(q, qd, leader_state, wrench, f_d),
        'reference_control_step_us': lambda: reference_law.compute(q, qd, leader, wrench, f_d, 'sensor'),
        'reference_control_step_with_leader_us': lambda: reference_law.compute(
            q, qd, reference_observer.motion(ql, qdl, qddl), wrench, f_d, 'sensor'
        ),
        'leader_controller_us': lambda: sim.leader_controller.compute(2.5, ql, qdl),
    }
    for name in COMPARISON_CONTROLLERS:
        other = make_controller(sim.model, replace(sc.follower.control, controller=name), period=sc.control_period)
        fns[f'controller_{name}_us'] = lambda c=other: c.compute(q, qd, leader, wrench, f_d, 'sensor')
    return fns


def _plant_step(st: ContactState, reference: bool = False) -> Callable[[], None]:
    """One follower plant step from ``st`` (the state reset before every call); ``reference``: the step as
    written before issue 15 (:func:`reference_plant_step`)."""
    fp, q, qd, sc = st.sim.follower_plant, st.q, st.qd, st.sc

    def plant_step():
        fp.q, fp.qd = q.copy(), qd.copy()
        if reference:
            fp.q, fp.qd = reference_plant_step(fp, fp.tau, sc.control_period)
        else:
            fp.step(fp.tau, sc.control_period)

    return plant_step


def reference_plant_step(plant, tau: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """The builtin plant's RK4 step as it was written before issue 15 (the "before" of ``plant_step``): the
    plant's public per-stage queries (contact wrench, J, ABA, each with its copies), q and q̇ apart.
    The thesis arm has no joint limits, so none are enforced here."""
    n = plant.config.substeps
    h = period / n
    q, qd = plant.q, plant.qd

    def f(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        wrench = plant.contact_wrench(q, qd)
        t = tau - plant.arm.jacobian(plant.data, q).T @ wrench if wrench.any() else tau
        return plant.arm.forward_dynamics(plant.data, q, qd, t)

    for _ in range(n):
        a1 = f(q, qd)
        q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
        a2 = f(q2, v2)
        q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
        a3 = f(q3, v3)
        q4, v4 = q + h * v3, qd + h * a3
        a4 = f(q4, v4)
        q = q + (h / 6.0) * (qd + 2.0 * v2 + 2.0 * v3 + v4)
        qd = qd + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return q, qd


def _plant_matches_reference(st: ContactState, steps: int = 50) -> bool:
    """The plant's step and :func:`reference_plant_step` give the same state, bit for bit, over ``steps`` steps."""
    fp, period = st.sim.follower_plant, st.sc.control_period
    fp.q, fp.qd = st.q.copy(), st.qd.copy()
    q, qd = st.q.copy(), st.qd.copy()
    for _ in range(steps):
        fp.q, fp.qd = q, qd
        ref = reference_plant_step(fp, fp.tau, period)
        fp.q, fp.qd = q, qd
        fp.step(fp.tau, period)
        if not (np.array_equal(fp.q, ref[0]) and np.array_equal(fp.qd, ref[1])):
            return False
        q, qd = fp.q.copy(), fp.qd.copy()
    return True


def bench_headless(duration: float) -> dict[str, float]:
    sc = load_scenario('circle_step').with_duration(duration)
    t0 = time.perf_counter()
    HeadlessSimulation(sc).run()
    wall = time.perf_counter() - t0
    return {'headless_rtf': duration / wall, 'headless_wall_s': wall, 'headless_sim_s': duration}


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.json:  # fail now, not after ten minutes of measuring
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.touch()
        except OSError as exc:
            p.error(f'--json {args.json}: cannot write ({exc.strerror})')
    repeats = 300 if args.quick else 3000
    out: dict[str, object] = {'machine': {'cpu': cpu_name(), 'cores': os.cpu_count(), **versions()}}
    out.update(bench_control(repeats))
    out.update(bench_headless(2.0 if args.quick else 20.0))
    if not args.no_engines:
        out.update(bench_engines(2.0 if args.quick else 10.0, 60 if args.quick else 600, interleaved_timing))
    if not args.no_graph:
        out.update(bench_lockstep_scaling(args))
        out.update(bench_lockstep_scaling(args, compose=True))
        seconds = 2.0 if args.quick else args.realtime_seconds
        if seconds > 0:
            out.update(bench_realtime_runs(args, seconds))
            n = 1 if args.quick else COMPOSED_REALTIME_FOLLOWERS
            out['composed_realtime'] = [bench_realtime(seconds, n, 0, compose=True, domain_id=args.domain_id)]
    if not args.no_sweep:
        from hybrid_analysis.sweep.bench import throughput_ratio

        out['sweep'] = throughput_ratio(8 if args.quick else 48)
    print_table(out)
    print_targets(out)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + '\n')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The command line (``--help`` documents every option)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--quick', action='store_true', help='short runs (CI): figures produced, not precise')
    p.add_argument('--json', type=Path, help='write all figures to this JSON file')
    p.add_argument('--no-graph', action='store_true', help='skip the multi-process graph measurements')
    p.add_argument('--no-engines', action='store_true', help='skip the builtin-vs-MuJoCo plant measurements per robot')
    p.add_argument(
        '--no-sweep', action='store_true', help='skip the sweep throughput (local Dask cluster of 1, then 2 workers)'
    )
    p.add_argument('--followers', type=int, nargs='+', default=[1, 2, 4], help='follower counts for scaling')
    p.add_argument(
        '--realtime-seconds',
        type=float,
        default=60.0,
        help='length of each realtime run (default 60; --quick: 2; 0 skips realtime)',
    )
    p.add_argument(
        '--domain-id',
        type=int,
        default=None,
        help='ROS_DOMAIN_ID of the graph runs (default: derived from the process id, as run_all.py)',
    )
    p.add_argument(
        '--rt-priority',
        type=int,
        default=50,
        help='SCHED_FIFO priority of the nodes in the realtime runs (default 50; 0 = normal); one more '
        'one-follower run at normal priority is made for comparison',
    )
    return p


def print_table(out: dict[str, object]) -> None:
    print(f'machine: {out["machine"]}')
    print(f'{"figure":32s} {"median":>12s} {"p99":>12s}')
    for key, value in out.items():
        if isinstance(value, dict) and 'median' in value:
            print(f'{key:32s} {value["median"]:12.2f} {value["p99"]:12.2f}')
    print(f'{"ratio to one computeAllTerms":32s} {"":>12s}')
    for key, value in out.items():
        if key.endswith('_ratio'):
            print(f'{key:32s} {value:12.2f}')
    for key in (
        'control_step_speedup',
        'headless_rtf',
        'lockstep_rtf',
        'lockstep_wall_s_per_follower',
        'lockstep_wall_s_intercept',
        'lockstep_wall_linear_fit_r2',
        'composed_lockstep_rtf',
        'composed_lockstep_wall_s_per_follower',
        'composed_lockstep_wall_s_intercept',
        'composed_lockstep_wall_linear_fit_r2',
        'realtime_latency_p50_ms_per_follower',
        'plant_substeps',
    ):
        if key in out:
            print(f'{key:32s} {out[key]:12.2f}')
    print_engines(out)
    print_scaling(out)
    for r in [*out.get('realtime', []), *out.get('composed_realtime', [])]:
        head = f'realtime followers={r["followers"]} rt_priority={r["rt_priority"]}'
        if r.get('composed'):
            head += ' composed'
        if 'failed' in r:
            print(f'{head}: FAILED - {r["failed"]}')
            continue
        print(
            f'{head}: jitter p50/p99/max {fmt(r.get("jitter_p50_ms"))}/{fmt(r.get("jitter_p99_ms"))}/'
            f'{fmt(r.get("jitter_max_ms"))} ms, latency p50/p99/max {fmt(r.get("latency_p50_ms"))}/'
            f'{fmt(r.get("latency_p99_ms"))}/{fmt(r.get("latency_max_ms"))} ms, missed {r["missed_cycles"]}, '
            f'late commands {r.get("late_commands", "-")} of {r["cycles"]} plant cycles; machine stalls '
            f'{r.get("machine_stalls", "-")} (max {fmt(r.get("machine_stall_max_ms"))} ms) holding '
            f'{r.get("missed_in_machine_stalls", "-")} of the missed cycles, steal {fmt(r.get("steal_ms"))} ms'
        )
        for name, node in r.get('nodes', {}).items():
            extra = (
                f'latency p50/p99 {fmt(node["latency_p50_ms"])}/{fmt(node["latency_p99_ms"])} ms, late '
                f'{node["late_commands"]}'
                if node.get('latency_p50_ms') is not None
                else f'compute p50/p99 {fmt(node.get("compute_p50_ms"))}/{fmt(node.get("compute_p99_ms"))} ms'
            )
            print(
                f'    {name:24s} jitter p50/p99/max {fmt(node["jitter_p50_ms"])}/{fmt(node["jitter_p99_ms"])}/'
                f'{fmt(node["jitter_max_ms"])} ms, missed {node["missed_cycles"]}, {extra}'
            )


def fmt(value) -> str:
    return '-' if value is None else f'{value:.2f}'


if __name__ == '__main__':
    sys.exit(main())
