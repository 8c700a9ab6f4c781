"""Process faults through scripts/run_all.py: a node killed mid-run, the recorder killed, the runner
interrupted, an unusable output folder. Every test checks the exit status, the message, the bag and
that no process it started is left behind (by the PIDs the runner wrote to logs/pids.json)."""

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT
from hybrid_bringup.processes import GRACE_S, RECORDER_GRACE_S
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

RUN_ALL = ROOT / 'scripts' / 'run_all.py'
PERIOD_NS = 10_000_000
STORE = get_typestore(Stores.ROS2_JAZZY)
LOOP_TOPICS = [
    '/clock',
    '/leader/joint_states',
    '/leader/joint_state_full',
    '/leader/joint_command',
    '/follower/joint_states',
    '/follower/joint_state_full',
    '/follower/wrench',
    '/follower/joint_command',
    '/follower/force',
    '/follower/force_desired',
    '/follower/force_error',
    '/follower/pose_error',
    '/follower/velocity_error',
]  # one message per step each (the typed status: one per computed step)


def start_run(out: Path, duration: float = 20.0) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            str(RUN_ALL),
            '--scenario',
            'circle_step',
            '--duration',
            str(duration),
            '--out',
            str(out),
            '--no-plots',
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


PROGRESS_COMMANDS = 60
"""Follower commands the bag must hold before a fault is injected (the tests then expect more than 50)."""


def recorded_commands(out: Path, topic: str = '/follower/joint_command') -> int:
    """Messages on ``topic`` in the bag as flushed so far (the recorder flushes every 0.2 s; read-only)."""
    from hybrid_bringup.bag_repair import BagRepairError, read_mcap

    files = sorted((out / 'bag').glob('*.mcap'))
    if not files:
        return 0
    try:
        content = read_mcap(files[0])
    except (BagRepairError, OSError):
        return 0  # not written yet
    channels = {cid for cid, (_sid, name, _enc) in content.channels.items() if name == topic}
    return sum(1 for cid, _t, _data in content.messages if cid in channels)


def wait_stepping(proc: subprocess.Popen, out: Path, commands: int = PROGRESS_COMMANDS) -> dict[str, int]:
    """Wait until the coordinator has published t_0 and the bag holds ``commands`` follower commands (progress,
    not wall time: a loaded machine steps slower); returns the PIDs."""
    log = out / 'logs' / 'coordinator.log'
    deadline = time.monotonic() + 120
    while not (log.exists() and 'publishing t_0' in log.read_text()):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, 'graph did not start'
        time.sleep(0.05)
    while recorded_commands(out) < commands:
        assert proc.poll() is None, ('the run ended before the fault was injected', proc.communicate())
        assert time.monotonic() < deadline, f'fewer than {commands} follower commands in the bag after 120 s'
        time.sleep(0.1)
    assert proc.poll() is None, 'the run ended before the fault was injected'
    return json.loads((out / 'logs' / 'pids.json').read_text())


def alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/status') as f:
            return 'State:\tZ' not in f.read()
    except FileNotFoundError:
        return False


def assert_no_orphans(pids: dict[str, int], timeout: float = 3.0) -> None:
    deadline = time.monotonic() + timeout
    while any(alive(p) for p in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = {name: pid for name, pid in pids.items() if alive(pid)}
    for pid in left.values():  # clean up what the test started before failing
        os.kill(pid, signal.SIGKILL)
    assert not left, f'processes left running: {left}'


def finish(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str, float]:
    t0 = time.monotonic()
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, err, time.monotonic() - t0


STOP_BOUND_S = GRACE_S + RECORDER_GRACE_S + 1.0
"""The runner's stop by design at worst: every node SIGKILLed after its grace, the recorder after its own (measured
0.5-0.8 s on 2 cores, rclpy shutdown per node; a fixed 3 s was a bet on the machine's speed)."""
FINISH_BOUND_S = STOP_BOUND_S + 10.0
"""From the fault to run_all's exit: the stop, then the bag check (and salvage) and the analysis of what ran."""


def stop_seconds(err: str) -> float:
    """The runner's own measure of its stop (SIGINT to every node until all exited)."""
    match = re.search(r'stopped every node in ([0-9.]+) s', err)
    assert match, err
    return float(match.group(1))


def steps_by_topic(bag: Path) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    with Reader(bag) as reader:
        for conn, _ts, raw in reader.messages():
            msg = STORE.deserialize_cdr(raw, conn.msgtype)
            if conn.topic != '/clock' and not hasattr(msg, 'header'):
                continue  # /tf, /robot_description: added after the run, not per-step topics of the loop
            stamp = msg.clock if conn.topic == '/clock' else msg.header.stamp
            k = (stamp.sec * 10**9 + stamp.nanosec) // PERIOD_NS
            out.setdefault(conn.topic, []).append(k)
    return out


def assert_contiguous_up_to(steps: dict[str, list[int]], last: int) -> None:
    """Every loop topic holds every step 0..last exactly once (nothing lost before the fault).

    ``last`` is the step before the last command: a node stopped or killed between publishing the
    command and the typed status of a step legitimately leaves that one step incomplete.
    """
    for topic in LOOP_TOPICS:
        have = sorted(k for k in steps.get(topic, []) if k <= last)
        if topic == '/clock':  # the coordinator may re-announce a step's clock (idempotent by design)
            have = sorted(set(have))
        assert have == list(range(last + 1)), f'{topic}: missing {sorted(set(range(last + 1)) - set(have))[:5]}'


def test_sigkilled_controller_stops_the_run_and_keeps_the_bag(tmp_path):
    out = tmp_path / 'run'
    proc = start_run(out)
    # once the bag holds 60 follower commands (of 2000): mid-run, whatever the machine's speed (a fixed wall-clock
    # delay after t_0 once found only 35 lockstep steps on a loaded machine, or no command at all)
    pids = wait_stepping(proc, out)
    os.kill(pids['/follower/controller'], signal.SIGKILL)
    status, err, took = finish(proc)
    assert status != 0
    assert 'node /follower/controller was killed by SIGKILL' in err, err
    assert stop_seconds(err) < STOP_BOUND_S and took < FINISH_BOUND_S, err
    assert_no_orphans(pids)
    bag = out / 'bag'
    assert (bag / 'metadata.yaml').exists() and not (out / 'bag.partial').exists()  # closed cleanly
    steps = steps_by_topic(bag)
    last_command = max(steps['/follower/joint_command'])
    assert last_command > 50  # it was killed mid-run
    assert_contiguous_up_to(steps, last_command - 1)  # every message up to the kill


def test_sigkilled_recorder_bag_is_salvaged(tmp_path):
    out = tmp_path / 'run'
    proc = start_run(out)
    # once the bag holds 60 follower commands (of 2000): mid-run, whatever the machine's speed (a fixed wall-clock
    # delay after t_0 once found only 35 lockstep steps on a loaded machine, or no command at all)
    pids = wait_stepping(proc, out)
    os.kill(pids['/recorder'], signal.SIGKILL)
    status, err, _ = finish(proc)
    assert status != 0
    assert 'node /recorder was killed by SIGKILL' in err and 'salvaged' in err, err
    assert_no_orphans(pids)
    assert (out / 'bag.partial').is_dir()  # the damaged original, kept
    steps = steps_by_topic(out / 'bag')  # opens with rosbags
    assert all(t in steps for t in LOOP_TOPICS), (sorted(steps), err)
    last = min(max(steps[t]) for t in LOOP_TOPICS)
    assert last > 50
    assert_contiguous_up_to(steps, last - 1)


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_signal_to_run_all_stops_cleanly(tmp_path, sig):
    out = tmp_path / 'run'
    proc = start_run(out)
    # once the bag holds 60 follower commands (of 2000): mid-run, whatever the machine's speed (a fixed wall-clock
    # delay after t_0 once found only 35 lockstep steps on a loaded machine, or no command at all)
    pids = wait_stepping(proc, out)
    proc.send_signal(sig)
    status, err, took = finish(proc)
    assert status != 0 and f'interrupted by {sig.name}' in err, err
    assert stop_seconds(err) < STOP_BOUND_S and took < FINISH_BOUND_S, err
    assert_no_orphans(pids)
    assert 'closed cleanly' in err and not (out / 'bag.partial').exists()
    steps = steps_by_topic(out / 'bag')
    assert_contiguous_up_to(steps, max(steps['/follower/joint_command']) - 1)
    # the part that ran is analysed: metrics.json marked incomplete, its time series up to the last full step
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['complete'] is False and metrics['mode'] == 'lockstep', metrics
    rows = len((out / 'timeseries.csv').read_text().splitlines()) - 1
    assert 50 < rows < 2000 and metrics['duration_s'] == pytest.approx(rows * 0.01), (rows, metrics['duration_s'])
    assert max(steps['/follower/joint_command']) - 1 <= rows <= max(steps['/follower/joint_command']) + 1
    assert 'metrics of the part that ran (complete: false)' in err, err


def test_unusable_output_folder_fails_before_any_node_starts(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('not a folder')
    res = subprocess.run(
        [
            sys.executable,
            str(RUN_ALL),
            '--scenario',
            'circle_step',
            '--duration',
            '1',
            '--out',
            str(blocker / 'run'),
            '--no-plots',
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode != 0
    assert 'cannot be created' in res.stderr and 'Not a directory' in res.stderr
    assert 'ROS_DOMAIN_ID' not in res.stdout  # the graph never started


def load_run_all():
    spec = importlib.util.spec_from_file_location('run_all_under_test', RUN_ALL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_full_disk_fails_at_start_in_graph_modes(tmp_path, monkeypatch):
    import shutil

    run_all = load_run_all()
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(run_all.shutil, 'disk_usage', lambda _p: usage._replace(free=2 * 1024 * 1024))
    for mode in ('lockstep', 'realtime'):
        with pytest.raises(SystemExit, match='MB free, the run needs about'):
            run_all.main(['--scenario', 'circle_step', '--mode', mode, '--out', str(tmp_path / mode), '--no-plots'])
        assert not (tmp_path / mode / 'logs').exists()
    # headless needs no bag: the same free space is enough
    assert (
        run_all.main(
            [
                '--scenario',
                'const_step',
                '--mode',
                'headless',
                '--duration',
                '0.5',
                '--out',
                str(tmp_path / 'headless'),
                '--no-plots',
            ]
        )
        == 0
    )


def test_recorder_write_error_is_a_clean_failure(tmp_path):
    import errno

    import rclpy
    from hybrid_bringup.recorder import BagRecorder, graph_topics

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = BagRecorder(tmp_path / 'bag', graph_topics(['follower']), context=ctx)
        conn = node._writer.connections[0]

        def full(*_args):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        node._writer.write = full
        node._writer_cb(conn.topic, conn)(b'\x00\x01\x00\x00')
        assert node.failed and 'No space left on device' in node.failed
        node.destroy_node()
    finally:
        ctx.try_shutdown()
