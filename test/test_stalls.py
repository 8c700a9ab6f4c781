"""Stall-proof realtime (issue 15, docs/stalls.md): a node process stopped for 2 s (SIGSTOP, then SIGCONT)
in contact, through scripts/run_all.py --mode realtime, one process at a time and every node at once.

The run must complete, nothing may diverge, the true contact force (the wall model on every follower state
in the bag) must stay below the follower's ``max_contact_force``, tracking and force must be back within
1 s of the resume, and the bag must show the stall: the stopped node's loop timing has a 1.5 s+ gap, and
the counters on ``/diagnostics`` say what the graph did meanwhile (a plant's catch-up and own hold, the
follower's fallbacks). Assertions are on outcomes, not on timing figures: the machine is shared.

The nodes run under SCHED_FIFO priority 50 (``--rt-priority``; the recorder 40, the test's stops and resumes
60; where the machine refuses it they warn and run normally), as a realtime deployment runs them: the test is
about what the nodes do around a stop, and at normal priority on a 2-core machine kept busy by other work (the
loaded suite runs, issue 15) the commands come so many periods late that the force loop is unstable before any
stall happens.

Scenario: config/scenarios/extra/stall_contact.yaml (circle_step_near, K_fp = 2 on the force axis): on a
loaded machine realtime commands come periods late, and the thesis's K_fp = 10 is then unstable on any
wall before a stall happens (its header says why).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.contact import Wall
from arm_sim.model import ArmModel
from arm_sim.world import load_world
from conftest import ROOT, fifo_scheduling
from hybrid_common.loop_timing import PLANT_FIELDS
from hybrid_follower.safety_params import SafetyParams
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

RUN_ALL = ROOT / 'scripts' / 'run_all.py'
SCENARIO = ROOT / 'config' / 'scenarios' / 'extra' / 'stall_contact.yaml'
PERIOD = 0.01
STOP_AT_S = 1.5  # after t_0: in contact since about 0.3 s (the follower starts 2 cm in front of the wall)
STALL_S = 2.0
RECOVERY_S = 1.0  # tracking and force must be back this long after the resume ...
CHECKED_S = 1.0  # ... and are checked for this long after that, until the next stall
MARGIN_S = 0.8  # after the last checked window: t_0 is seen in the coordinator's log some 0.1 s late
POSITION_TOLERANCE_M = 0.02  # |X_e| on the motion axes x, z after recovery (0.2 m circle; before a stall ~1 mm;
# after the leader's own hold it catches up with X_d and the follower lags it by up to ~11 mm in the checked second)
FORCE_TOLERANCE_N = 2.0  # |F_e| on the force axis after recovery (F_d = 10 N; before a stall ~0.1 N)
RECOVERED_SHARE = 0.9  # recovered: this share of the checked second's steps within both tolerances. Not every
# step: single steps far from any stall reach 2-4 N where the graph misses a period (both plants at once, then
# the follower sees leader and wrench stale: ~1 s apart in runs of 2026-12-17), and an idle suite run failed
# at 2.0007 N that way, 1.9 s after a resume from which the force was back within 0.2 N in 0.6 s
STORE = get_typestore(Stores.ROS2_JAZZY)
NODES = ['/leader/plant', '/leader/controller', '/follower/plant', '/follower/sensor', '/follower/controller']
DOMAIN_BASE = 130  # this file's ROS_DOMAIN_IDs: 130 + the case's index
RT_PRIORITY = 50
ORCHESTRATION_PRIORITY = RT_PRIORITY + 10  # the stops and resumes, above the nodes: on a loaded machine pytest at
# normal priority woke 0.5 s late for a planned stop (a loaded suite run, 2026-12-17: the stall's window no longer
# fitted the run)


def node_errors(out: Path) -> str:
    """The error lines of every node's log (what to read when a run ended early)."""
    lines = []
    for log in sorted((out / 'logs').rglob('*.log')):
        lines += [
            f'{log.relative_to(out)}: {line}'
            for line in log.read_text().splitlines()
            if '[ERROR]' in line or '[FATAL]' in line
        ]
    return '\n'.join(lines[-20:]) or '(no error in the node logs)'


def duration(stalls: int) -> float:
    """The run's length for ``stalls`` stalls in turn, each followed by its recovery and checked window."""
    return STOP_AT_S + stalls * (STALL_S + RECOVERY_S + CHECKED_S) + MARGIN_S


def start_run(out: Path, domain: int, seconds: float) -> subprocess.Popen:
    argv = [sys.executable, str(RUN_ALL), '--scenario', str(SCENARIO), '--mode', 'realtime']
    argv += ['--duration', str(seconds), '--out', str(out), '--no-plots', '--domain-id', str(domain)]
    argv += ['--rt-priority', str(RT_PRIORITY)]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stall_in_turn(proc: subprocess.Popen, out: Path, groups: list[list[str] | None]) -> list[tuple[float, list[str]]]:
    """Wait for t_0; then for each group of processes (None: every node process) in turn, SIGSTOP it for
    STALL_S and SIGCONT it, the stalls STALL_S + RECOVERY_S + CHECKED_S apart from STOP_AT_S on, under SCHED_FIFO
    :data:`ORCHESTRATION_PRIORITY` (where allowed). Returns (monotonic time of the SIGCONT, the processes
    stopped) per stall."""
    with fifo_scheduling(ORCHESTRATION_PRIORITY):
        return _stall_in_turn(proc, out, groups)


def _stall_in_turn(proc: subprocess.Popen, out: Path, groups: list[list[str] | None]) -> list[tuple[float, list[str]]]:
    log = out / 'logs' / 'coordinator.log'
    deadline = time.monotonic() + 90
    while not (log.exists() and 'publishing t_0' in log.read_text()):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, 'graph did not start'
        time.sleep(0.02)
    t0 = time.monotonic()
    pids = json.loads((out / 'logs' / 'pids.json').read_text())
    done = []
    for i, group in enumerate(groups):
        names = sorted(pids) if group is None else group
        time.sleep(max(0.0, t0 + STOP_AT_S + i * (STALL_S + RECOVERY_S + CHECKED_S) - time.monotonic()))
        assert proc.poll() is None, f'the run ended before stall {i} ({names}):\n{node_errors(out)}'
        try:
            for name in names:
                try:
                    os.kill(pids[name], signal.SIGSTOP)
                except ProcessLookupError:
                    raise AssertionError(f'{name} exited before stall {i}:\n{node_errors(out)}') from None
            time.sleep(STALL_S)
        finally:
            for name in names:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pids[name], signal.SIGCONT)
        done.append((time.monotonic(), names))
    return done


def read_bag(bag: Path) -> dict[str, list[tuple[int, Any]]]:
    """Topic -> [(step of the header stamp, or -1 without a header; message)], in bag order."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with Reader(bag) as reader:
        for conn, _ts, raw in reader.messages():
            msg = STORE.deserialize_cdr(raw, conn.msgtype)
            header = getattr(msg, 'header', None)
            k = -1 if header is None else round((header.stamp.sec + header.stamp.nanosec * 1e-9) / PERIOD)
            out.setdefault(conn.topic, []).append((k, msg))
    return out


def timing_rows(messages: list[tuple[int, Any]]) -> np.ndarray:
    """The rows of one ``*_loop_timing`` topic (hybrid_common.loop_timing)."""
    rows = [np.reshape(m.data, (m.layout.dim[0].size, m.layout.dim[1].size)) for _k, m in messages]
    return np.concatenate(rows) if rows else np.zeros((0, 4))


def grid_step(bag: dict[str, list[tuple[int, Any]]], monotonic_s: float) -> int:
    """The step of the plants' wall-clock grid at ``monotonic_s``: start = wake - k T - lateness of any plant row."""
    rows = timing_rows(bag['/leader/plant_loop_timing'])
    col = {f: i for i, f in enumerate(PLANT_FIELDS)}
    start = rows[:, col['wake_s']] - rows[:, col['k']] * PERIOD - rows[:, col['lateness_s']]
    return int((monotonic_s - float(np.median(start))) / PERIOD)


def contact_forces(bag: dict[str, list[tuple[int, Any]]]) -> np.ndarray:
    """|f| the wall exerts at every follower state of the bag (the true force, whatever the sensor did)."""
    world, _ = load_world(SCENARIO)
    model = ArmModel(world.robot)
    data = model.new_data()
    wall = Wall(world.wall)
    forces = []
    for _k, msg in bag['/follower/joint_states']:
        p, v = model.flange_point_state(data, np.array(msg.position), np.array(msg.velocity))
        forces.append(float(np.linalg.norm(wall.wrench(p, v)[:3])))
    return np.array(forces)


def diagnostics(bag: dict[str, list[tuple[int, Any]]], name: str) -> dict[str, str]:
    """The last /diagnostics values of the node named ``name`` ('/follower/plant', '/follower/controller')."""
    last: dict[str, str] = {}
    for _k, msg in bag.get('/diagnostics', []):
        for status in msg.status:
            if status.name == name:
                last = {kv.key: kv.value for kv in status.values}
    assert last, f'no /diagnostics from {name}'
    return last


def loop_timing_topic(node: str) -> str:
    arm, role = node.strip('/').split('/')
    return f'/{arm}/{role}_loop_timing'


def assert_recovered(bag: dict[str, list[tuple[int, Any]]], k_from: int, k_to: int, what: str) -> None:
    """In steps [k_from, k_to) the computed steps track (x, z) and hold the force (y) within tolerance, at least
    :data:`RECOVERED_SHARE` of them."""
    pose = {k: (m.twist.linear.x, m.twist.linear.z) for k, m in bag['/follower/pose_error'] if k_from <= k < k_to}
    force = {  # a step without a fresh wrench has no force error (NaN): it does not count as a measured one
        k: m.wrench.force.y
        for k, m in bag['/follower/force_error']
        if k_from <= k < k_to and np.isfinite(m.wrench.force.y)
    }
    assert len(pose) > 0.5 * (k_to - k_from) and len(force) > 0.5 * (k_to - k_from), (what, len(pose), len(force))
    pose_in = np.mean([np.hypot(*e) < POSITION_TOLERANCE_M for e in pose.values()])
    force_in = np.mean([abs(f) < FORCE_TOLERANCE_N for f in force.values()])
    worst = (max(np.hypot(*e) for e in pose.values()), max(abs(f) for f in force.values()))
    assert pose_in >= RECOVERED_SHARE and force_in >= RECOVERED_SHARE, (what, pose_in, force_in, 'worst', worst)


def assert_stall_shown(bag: dict[str, list[tuple[int, Any]]], groups: list[list[str]]) -> None:
    """Each stopped node's own loop timing has the gap; the counters (the run's last ones, covering every
    stall of the run) say what the graph did meanwhile. ``groups``: the processes stopped together, per stall."""
    stopped = [name for group in groups for name in group]
    stall_periods = 0.75 * STALL_S / PERIOD
    for node in stopped:
        if node in NODES:
            rows = timing_rows(bag[loop_timing_topic(node)])
            assert np.nanmax(rows[:, 2]) > 0.75 * STALL_S, f'{node}: no gap in its loop timing'
    for arm in ('leader', 'follower'):
        plant = diagnostics(bag, f'/{arm}/plant')
        if f'/{arm}/plant' in stopped:  # it caught up: the missed periods, the last ones under its own hold
            assert int(plant['longest_stall_periods']) > stall_periods, plant
        if f'/{arm}/plant' in stopped or f'/{arm}/controller' in stopped:  # no command came: the own hold
            assert int(plant['held_periods']) > 0.5 * stall_periods, plant
    follower = diagnostics(bag, '/follower/controller')
    for group in groups:  # the follower's fallbacks, for a stall it was not stopped in itself
        if '/follower/sensor' in group and '/follower/controller' not in group:
            assert int(follower['wrench_stale_steps']) > 0.5 * stall_periods, follower
        if '/leader/plant' in group and '/follower/controller' not in group:
            assert int(follower['leader_stale_steps']) > 0.5 * stall_periods, follower


def run_with_stalls(tmp_path: Path, domain: int, groups: list[list[str] | None]) -> None:
    """The realtime run with the stalls in turn, and every check of the module docstring."""
    out = tmp_path / 'run'
    seconds = duration(len(groups))
    proc = start_run(out, domain, seconds)
    try:
        stalls = stall_in_turn(proc, out, groups)
        _, err = proc.communicate(timeout=120 + seconds)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, f'{err[-3000:]}\n{node_errors(out)}'  # completed: no node diverged or died
    assert json.loads((out / 'metrics.json').read_text())['complete'] is True
    bag = read_bag(out / 'bag')
    forces = contact_forces(bag)
    assert np.all(np.isfinite(forces)) and forces.max() < SafetyParams().max_contact_force, forces.max()
    assert np.median(forces) > 5.0  # it was in contact
    checked = round(CHECKED_S / PERIOD)
    for resumed, names in stalls:
        k_resume = grid_step(bag, resumed)
        k_from = k_resume + round(RECOVERY_S / PERIOD)
        assert k_from + checked <= round(seconds / PERIOD), (names, k_resume)  # the stall came mid-run
        assert_recovered(bag, k_from, k_from + checked, f'after stopping {names}')
    assert_stall_shown(bag, [names for _resumed, names in stalls])


def test_each_node_process_stopped_for_2s_in_turn(tmp_path: Path) -> None:
    """Leader plant, leader controller, follower plant, wall sensor, follower controller: one at a time."""
    run_with_stalls(tmp_path, DOMAIN_BASE, [[node] for node in NODES])


def test_every_node_process_stopped_for_2s_at_once(tmp_path: Path) -> None:
    """Plants, controllers, sensor, coordinator and recorder together (as a machine stall stops them)."""
    run_with_stalls(tmp_path, DOMAIN_BASE + 1, [None])
