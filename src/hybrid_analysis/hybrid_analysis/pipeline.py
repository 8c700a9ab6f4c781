"""A run from start to metrics: the headless loop or the node graph, then the analysis of what it left.

``hybrid_bringup`` runs the loop (:class:`~hybrid_bringup.headless.HeadlessSimulation`) or the graph
(:func:`~hybrid_bringup.graph_runner.record_graph`, which leaves a bag); this module turns either into
``metrics.json``, ``timeseries.csv`` and the plots (DESIGN section 10). ``metrics['complete']`` says
whether the run ran to its end: a graph run ended by SIGINT/SIGTERM is analysed up to its last complete
step and marked ``false`` (:func:`run_graph`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from hybrid_bringup.graph_runner import GraphRecording, GraphRunInterrupted, record_graph
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario

from hybrid_analysis import bag_analysis
from hybrid_analysis.analysis import compute_metrics, write_run_outputs
from hybrid_analysis.bag_analysis import (
    BagAnalysisError,
    loop_wall_time,
    realtime_timing,
    status_summary,
    timeseries_from_bag,
)

PER_FOLLOWER_KEYS = ('rms_position_error_m', 'force_error_rms_N', 'peak_force_N', 'first_contact_time_s')
"""The metrics repeated per follower when one leader drives several."""


def run_headless(scenario: Scenario, out_dir: Path, plots: bool = True) -> dict[str, Any]:
    """Run ``scenario`` in-process (no ROS), write the run's outputs into ``out_dir``; returns the metrics."""
    t0 = time.perf_counter()
    sim = HeadlessSimulation(scenario)
    ts = sim.run()
    wall = time.perf_counter() - t0
    metrics = compute_metrics(ts, scenario, mode='headless', wall_time_s=wall, saturated_steps=sim.saturated_steps)
    metrics['complete'] = True
    write_run_outputs(ts, scenario, out_dir, metrics, plots=plots)
    return metrics


def run_graph(
    scenario: Scenario,
    out_dir: Path,
    mode: str = 'lockstep',
    plots: bool = True,
    followers: int = 1,
    domain_id: int | None = None,
    timeout: float | None = None,
    rt_priority: int = 0,
    compose: bool = False,
) -> dict[str, Any]:
    """Run ``scenario`` through the node graph, record the bag, analyse it; returns the metrics.

    ``compose``: every node in one process on one executor (``record_graph``'s ``compose``).

    ``rt_priority`` (realtime mode): SCHED_FIFO priority of every node, the recorder's 10 below
    (``HYBRID_RT_PRIORITY``, see :func:`hybrid_common.node_runner.tune_process`); 0 = normal scheduling.
    Raises :class:`~hybrid_bringup.graph_runner.GraphRunError` when the run failed. A run ended by
    SIGINT/SIGTERM (:class:`~hybrid_bringup.graph_runner.GraphRunInterrupted`) is first analysed as far
    as it ran (``metrics.json`` with ``complete: false``, the metrics also on the exception's ``metrics``,
    None if no step was recorded), then the exception is raised again.
    """
    try:
        recording = record_graph(
            scenario,
            out_dir,
            mode=mode,
            followers=followers,
            domain_id=domain_id,
            timeout=timeout,
            rt_priority=rt_priority,
            compose=compose,
        )
    except GraphRunInterrupted as exc:
        try:
            exc.metrics = analyse_recording(exc.recording, scenario, out_dir, plots=plots)
        except BagAnalysisError as why:
            exc.metrics = None
            exc.add_note(f'no metrics written: {why}')
        raise
    return analyse_recording(recording, scenario, out_dir, plots=plots)


def analyse_recording(
    recording: GraphRecording, scenario: Scenario, out_dir: Path, plots: bool = True
) -> dict[str, Any]:
    """Metrics, timeseries and plots of a recorded graph run (the first follower's; per follower when several).

    An incomplete recording (``recording.complete`` false) is read up to its first step lacking a message
    (lockstep; realtime skips such steps anyway) and marked ``complete: false``."""
    bag, namespaces, mode = recording.bag, recording.namespaces, recording.mode
    realtime = mode == 'realtime'
    partial = not recording.complete and not realtime
    ts = timeseries_from_bag(bag, scenario, namespaces[0], partial=partial, skip_incomplete=realtime)
    incomplete = bag_analysis.LAST_SKIPPED
    counters = status_summary(bag, namespaces)
    loop = loop_wall_time(bag)
    metrics = compute_metrics(
        ts,
        scenario,
        mode=mode,
        wall_time_s=loop if loop else recording.wall_time_s,
        dropped_messages=counters['dropped_messages'],
        saturated_steps=counters['saturated_steps'],
    )
    metrics['dropped_by_reason'] = counters['dropped_by_reason']
    metrics['safety_steps'] = counters['safety_steps']
    metrics['followers'] = len(namespaces)
    if len(namespaces) > 1:
        metrics['per_follower'] = {}
        for ns in namespaces:
            m = compute_metrics(
                timeseries_from_bag(bag, scenario, ns, partial=partial, skip_incomplete=realtime),
                scenario,
                mode=mode,
                wall_time_s=metrics['wall_time_s'],
            )
            metrics['per_follower'][ns] = {k: m[k] for k in PER_FOLLOWER_KEYS}
    metrics['total_wall_time_s'] = recording.wall_time_s  # including process start-up and discovery
    metrics['complete'] = recording.complete
    if realtime:
        metrics['realtime'] = realtime_timing(bag, ['leader', *namespaces], scenario.control_period)
        metrics['realtime']['incomplete_steps'] = incomplete  # commanded steps lacking a state or wrench in the bag
    write_run_outputs(ts, scenario, out_dir, metrics, plots=plots)
    return metrics
