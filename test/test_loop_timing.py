"""hybrid_common.loop_timing (pure) and the process tuning that realtime nodes apply."""

import math
import os

import numpy as np
import pytest
from hybrid_common.loop_timing import (
    CONTROLLER_FIELDS,
    PLANT_FIELDS,
    LoopTimingLog,
    fields_from_label,
    layout_label,
    summarize,
)

T = 0.01


def plant_rows(periods, latencies):
    wake = np.concatenate([[0.0], np.cumsum(periods)])
    log = LoopTimingLog(PLANT_FIELDS)
    for k, (w, lat) in enumerate(zip(wake, latencies, strict=True)):
        log.add(float(k), w, log.period_since_last(int(round(w * 1e9))), w - k * T, lat)
    return log.drain()


def test_summary_of_a_known_schedule():
    periods = [T] * 50 + [3 * T] + [T] * 49  # one stall of two periods
    latencies = [0.001] * 101
    latencies[10] = latencies[20] = math.nan  # two commands that came too late
    s = summarize(plant_rows(periods, latencies), PLANT_FIELDS, T)
    assert s.cycles == 101 and s.missed_cycles == 1 and s.late_commands == 2
    assert s.jitter_p50_ms == pytest.approx(0.0, abs=1e-6)
    assert s.jitter_max_ms == pytest.approx(20.0, abs=1e-6)
    assert s.latency_p50_ms == pytest.approx(1.0) and s.latency_max_ms == pytest.approx(1.0)


def test_rows_may_arrive_out_of_order_and_the_drain_empties_the_log():
    rows = plant_rows([T] * 9, [0.002] * 10)
    s1 = summarize(rows, PLANT_FIELDS, T)
    s2 = summarize(rows[::-1].copy(), PLANT_FIELDS, T)
    assert s1 == s2
    log = LoopTimingLog(CONTROLLER_FIELDS)
    log.add(0.0, 1.0, math.nan, 1e-4)
    assert log.drain().shape == (1, 4) and log.drain().shape == (0, 4)


def test_layout_labels_round_trip_and_unknown_layouts_are_refused():
    for fields in (PLANT_FIELDS, CONTROLLER_FIELDS):
        assert fields_from_label(layout_label(fields)) == fields
    with pytest.raises(ValueError, match='unknown column layout'):
        fields_from_label('k|bogus')
    with pytest.raises(ValueError, match='expected 4 values'):
        LoopTimingLog(CONTROLLER_FIELDS).add(1.0, 2.0)


@pytest.mark.parametrize('value', ['-1', '100', 'fifo', '1.5'])
def test_bad_rt_priority_refuses_to_start(monkeypatch, value):
    import rclpy.logging
    from hybrid_common.loop_timing import RT_PRIORITY_ENV
    from hybrid_common.node_runner import tune_process
    from hybrid_common.parameters import ParameterError

    monkeypatch.setenv(RT_PRIORITY_ENV, value)
    with pytest.raises(ParameterError, match=RT_PRIORITY_ENV):
        tune_process(rclpy.logging.get_logger('test'))


def test_rt_priority_zero_keeps_normal_scheduling(monkeypatch):
    import rclpy.logging
    from hybrid_common.loop_timing import RT_PRIORITY_ENV
    from hybrid_common.node_runner import tune_process

    monkeypatch.setenv(RT_PRIORITY_ENV, '0')
    tune_process(rclpy.logging.get_logger('test'))
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.parametrize(('value', 'below', 'expected'), [('5', 0, 5), ('50', 10, 40), ('5', 10, 1)])
def test_rt_priority_switches_every_thread_or_warns(value, below, expected):
    """In a child process (the test session keeps normal scheduling): with HYBRID_RT_PRIORITY=value every
    thread of the process runs SCHED_FIFO value - below (at least 1; the recorder's offset) afterwards - or,
    without the privilege, none does and the node says so."""
    import subprocess
    import sys

    code = (
        'import os, threading, time\n'
        'import rclpy.logging\n'
        'from hybrid_common.node_runner import tune_process\n'
        't = threading.Thread(target=time.sleep, args=(2,), daemon=True); t.start()\n'
        f"tune_process(rclpy.logging.get_logger('probe'), below={below})\n"
        "tasks = [int(x) for x in os.listdir('/proc/self/task')]\n"
        'print(sorted({os.sched_getscheduler(x) for x in tasks}),'
        ' sorted({os.sched_getparam(x).sched_priority for x in tasks}))\n'
    )
    env = {**os.environ, 'HYBRID_RT_PRIORITY': value}
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env, timeout=60)
    assert res.returncode == 0, res.stderr
    policies = res.stdout.strip().splitlines()[-1]
    if policies.startswith(str([os.SCHED_FIFO])):
        assert policies == f'{[os.SCHED_FIFO]} {[expected]}', policies
        assert f'SCHED_FIFO priority {expected} ' in res.stderr
    else:
        assert policies == f'{[os.SCHED_OTHER]} [0]' and 'cannot switch to SCHED_FIFO' in res.stderr, res.stderr


def test_the_suite_guard_sees_a_thread_left_on_sched_fifo():
    """conftest's after-every-test check finds one thread of this process on SCHED_FIFO among the others."""
    import threading

    from conftest import _threads_off_normal_scheduling

    native: list[int] = []
    started, stop = threading.Event(), threading.Event()

    def worker() -> None:
        native.append(threading.get_native_id())
        started.set()
        stop.wait(10.0)

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    assert started.wait(5.0)
    try:
        try:
            os.sched_setscheduler(native[0], os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            pytest.skip('no privilege to switch a thread to SCHED_FIFO here')
        assert _threads_off_normal_scheduling() == native
    finally:
        os.sched_setscheduler(native[0], os.SCHED_OTHER, os.sched_param(0))
        stop.set()
        thread.join()
    assert _threads_off_normal_scheduling() == []
