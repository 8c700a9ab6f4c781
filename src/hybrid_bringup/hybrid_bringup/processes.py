"""Process supervision for the node graph: start every node as its own OS process, watch, stop by PID.

:class:`NodeProcess` is one node (its command line and log file); :class:`GraphRun` starts them in
order with one environment (:func:`isolated_env`), waits for the finishers, and stops everything
(SIGINT, then SIGKILL after a grace period; recorder last); :func:`supervise` runs the three with
SIGINT/SIGTERM handling. What the graph is made of is :mod:`hybrid_bringup.graph_runner`.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

GRACE_S = 2.0  # SIGINT -> SIGKILL for the nodes (they hold nothing that needs flushing)
RECORDER_GRACE_S = 5.0  # the recorder closes the bag: it gets longer
POLL_S = 0.05  # supervision period
RECORDER_PROCESS = '/recorder'
"""The recorder's process (and node) name: it is stopped last, after every other node, so it records until the end."""
COMPOSED_PROCESS = '/composed'
"""The composed graph's one process (:mod:`hybrid_bringup.composed`): it holds the recorder, so it is stopped as
the recorder is (last, with :data:`RECORDER_GRACE_S`)."""
LAST_PROCESSES = frozenset({RECORDER_PROCESS, COMPOSED_PROCESS})
"""The processes stopped after every other one, with the recorder's grace period: those that close the bag."""


class GraphRunError(RuntimeError):
    """A node of the graph failed or the run timed out; the message names the node."""


@dataclass
class NodeProcess:
    """One OS process of a graph run: its name (that of its node), command line and log file.

    ``hosts``: the names of the nodes it runs when that is not just itself (the composed graph's one
    process runs them all); :meth:`GraphRun.node_pids` maps each of them to this process's PID.
    """

    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen | None = None
    log: Any = field(default=None, repr=False)
    hosts: tuple[str, ...] = ()

    def start(self, env: dict[str, str]) -> None:
        self.log = open(self.log_path, 'w')
        self.process = subprocess.Popen(
            self.argv,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
        )

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def returncode(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def how_it_ended(self) -> str:
        rc = self.returncode()
        if rc is None:
            return 'is running'
        if rc < 0:
            try:
                return f'was killed by {signal.Signals(-rc).name}'
            except ValueError:
                return f'was killed by signal {-rc}'
        return f'exited with status {rc}'

    def tail(self, lines: int = 15) -> str:
        try:
            return '\n'.join(self.log_path.read_text().splitlines()[-lines:])
        except OSError:
            return ''


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the runner dies (Linux ``PR_SET_PDEATHSIG``)."""
    if sys.platform.startswith('linux'):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass


def isolated_env(domain_id: int | None = None, subnet: bool = False) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET' if subnet else 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else 10 + os.getpid() % 90)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    return env


class GraphRun:
    """Start, supervise and stop one graph run."""

    def __init__(self, processes: list[NodeProcess], env: dict[str, str], pid_file: Path | None = None) -> None:
        self.processes = processes
        self.env = env
        self.pid_file = pid_file
        self._stopping = False
        self.interrupted_by: str | None = None  # the signal that ended the run ('SIGINT', 'SIGTERM'), if one did

    def start(self) -> None:
        for p in self.processes:
            p.start(self.env)
            self._write_pids()

    def pids(self) -> dict[str, int]:
        """Process name -> PID of every started process (what ``logs/pids.json`` holds)."""
        return {p.name: p.pid for p in self.processes if p.pid is not None}

    def node_pids(self) -> dict[str, int]:
        """Node name -> PID of the process that runs it (every node of a composed graph: the one process's)."""
        out: dict[str, int] = {}
        for p in self.processes:
            if p.pid is not None:
                for name in p.hosts or (p.name,):
                    out[name] = p.pid
        return out

    def _write_pids(self) -> None:
        """``pid_file``: every process's and every node's PID by name (:meth:`pids` and :meth:`node_pids`: the
        same map for separate processes; a composed graph lists its process and each of its nodes)."""
        if self.pid_file is not None:
            tmp = self.pid_file.with_suffix('.tmp')
            tmp.write_text(json.dumps({**self.node_pids(), **self.pids()}, indent=2) + '\n')
            tmp.replace(self.pid_file)

    def wait(self, finishers: set[str], timeout: float) -> None:
        """Block until every process named in ``finishers`` has exited 0 (the lockstep clock, or the
        realtime plants after their steps); any other exit, or a finisher's failure, fails the run."""
        t0 = time.monotonic()
        while True:
            done = set()
            for p in self.processes:
                rc = p.returncode()
                if rc is None:
                    continue
                if p.name in finishers and rc == 0:
                    done.add(p.name)
                    continue
                self.failed_node = p.name
                raise GraphRunError(
                    f'node {p.name} {p.how_it_ended()} before the run finished (pid {p.pid}, '
                    f'log {p.log_path}):\n{p.tail()}'
                )
            if done == finishers:
                return
            if time.monotonic() - t0 > timeout:
                raise GraphRunError(
                    f'run timed out after {timeout:.0f} s ({sorted(finishers - done)} did not '
                    'finish); see the logs/ folder'
                )
            time.sleep(POLL_S)

    failed_node: str | None = None

    def stop(self) -> dict[str, int | None]:
        """SIGINT everyone (recorder last), SIGKILL what is still alive after the grace period.

        Idempotent; SIGINT/SIGTERM to this process are ignored while it runs, so a second Ctrl-C
        cannot leave orphans. Returns the exit status of every node (negative = killed by signal).
        """
        previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[sig] = signal.signal(sig, signal.SIG_IGN)
            except ValueError:  # not the main thread
                pass
        try:
            recorder = [p for p in self.processes if p.name in LAST_PROCESSES]
            others = [p for p in self.processes if p.name not in LAST_PROCESSES]
            self.stop_seconds = {}
            self.killed = []
            for group in (others, recorder):
                t0 = time.monotonic()
                for p in group:
                    if p.process is not None and p.returncode() is None:
                        try:
                            p.process.send_signal(signal.SIGINT)
                        except ProcessLookupError:
                            pass
                deadline = t0 + (RECORDER_GRACE_S if group is recorder else GRACE_S)
                for p in group:
                    if p.process is None:
                        continue
                    try:
                        p.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                    except subprocess.TimeoutExpired:
                        p.process.kill()
                        p.process.wait()
                        self.killed.append(p.name)
                self.stop_seconds['recorder' if group is recorder else 'nodes'] = time.monotonic() - t0
            for p in self.processes:
                if p.log:
                    p.log.close()
            return {p.name: p.returncode() for p in self.processes}
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    stop_seconds: dict[str, float] | None = None
    killed: list[str] | None = None

    def stop_note(self) -> str:
        """How the stop went, for the error message."""
        took = sum((self.stop_seconds or {}).values())
        note = f'stopped every node in {took:.2f} s'
        if self.killed:
            note += f' ({", ".join(self.killed)} ignored SIGINT for {GRACE_S:.0f} s: SIGKILLed)'
        return note


def supervise(run: GraphRun, finishers: set[str], timeout: float) -> tuple[str | None, float, dict[str, int | None]]:
    """Start the run, wait for ``finishers``, stop every node; (failure or None, wall time, exit codes).

    SIGINT/SIGTERM to this process interrupt the wait (the failure names the signal, and so does
    ``run.interrupted_by``; the wall time is then the time until the signal); the stop itself always
    completes (signals are ignored while stopping).
    """
    interrupted: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.perf_counter()
    failure: str | None = None
    wall = 0.0
    try:
        try:
            run.start()
            run.wait(finishers, timeout)
            wall = time.perf_counter() - t0
        except KeyboardInterrupt:
            name = signal.Signals(interrupted[-1]).name if interrupted else 'SIGINT'
            failure = f'interrupted by {name}'
            run.interrupted_by = name
            wall = time.perf_counter() - t0
        except GraphRunError as exc:
            failure = str(exc)
        codes = run.stop()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return failure, wall, codes
