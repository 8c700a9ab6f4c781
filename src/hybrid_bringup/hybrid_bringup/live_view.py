"""The live views a graph run can start beside it (``run_all.py --markers`` / ``--view``).

``--markers`` starts the markers node (:mod:`hybrid_bringup.markers_node`: ``/markers`` for RViz or
Foxglove); ``--view`` also starts the meshcat server (:mod:`hybrid_bringup.meshcat_server`, 127.0.0.1 only)
and has the markers node draw the scene into it, so a browser on this machine shows it live. Both run as
processes of their own in the graph's ROS environment (the same ``ROS_DOMAIN_ID``), only read the graph,
log into ``<out>/logs/`` (``markers.log``, ``meshcat_server.log``, their PIDs in :data:`PID_FILE`), run
niced (:data:`NICENESS`) and are stopped by PID when the run ends (they also die with the runner).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from hybrid_bringup.meshcat_server import MeshcatServer
from hybrid_bringup.processes import GraphRun, GraphRunError, NodeProcess

READY_TIMEOUT_S = 30.0
"""How long the run waits for the markers node to be up (scenario loaded, view drawn) before it starts."""
READY_LINE = 'markers of'
"""What the markers node logs once it publishes (its log line 'markers of [...] on /markers ...')."""
NICENESS = 10
"""Both run at this nice value: on a busy machine the graph's nodes get the CPU first (a realtime run's loop
must not wait for the view)."""
PID_FILE = 'live_view_pids.json'
"""In ``<out>/logs/``: the PIDs of the markers node and the meshcat server (as ``pids.json`` for the graph)."""


class LiveViewError(GraphRunError):
    """The markers node or the meshcat server did not come up; the message names the log (the run fails
    as when a node of the graph fails)."""


def niced(argv: list[str]) -> list[str]:
    """``argv`` under ``nice -n NICENESS`` (coreutils; it execs the command, so the PID is the command's)."""
    return ['nice', '-n', str(NICENESS), *argv]


def markers_argv(scenario: str, followers: Sequence[str], zmq_url: str = '') -> list[str]:
    """The command line of the markers node for ``scenario`` and the follower namespaces."""
    argv = [sys.executable, '-m', 'hybrid_bringup.markers_node', '--ros-args', '-p', f'scenario_file:={scenario}']
    argv += ['-p', 'follower_namespaces:=[' + ','.join(f"'{ns}'" for ns in followers) + ']']
    argv += ['-p', 'wait_for_clock:=true']  # not one of the readers the start barrier counts (markers_node)
    if zmq_url:
        argv += ['-p', f'meshcat_zmq_url:={zmq_url}']
    return argv


def _wait_ready(node: NodeProcess, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if READY_LINE in node.log_path.read_text():
            return
        if node.returncode() is not None:
            break
        time.sleep(0.1)
    how = node.how_it_ended()
    raise LiveViewError(f'the markers node {how} without publishing (log {node.log_path}):\n{node.tail()}')


@contextmanager
def live_view(
    scenario: str, out_dir: Path, env: dict[str, str], followers: Sequence[str], browser: bool
) -> Iterator[str | None]:
    """Start the markers node (and with ``browser`` the meshcat server) and yield the page's URL (None
    without ``browser``) once the node publishes; stop them afterwards."""
    logs = Path(out_dir) / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    processes: list[NodeProcess] = []
    try:
        zmq_url, web_url = '', None
        if browser:
            server = MeshcatServer(logs / 'meshcat_server.log')
            server.process.argv = niced(server.process.argv)
            processes.append(server.process)
            try:
                server.start(env)
            except RuntimeError as exc:
                raise LiveViewError(str(exc)) from None
            zmq_url, web_url = server.zmq_url, server.web_url
        node = NodeProcess('markers', niced(markers_argv(scenario, followers, zmq_url)), logs / 'markers.log')
        processes.insert(0, node)  # stopped together; the node first in the list
        node.start(env)
        pids = {p.name: p.pid for p in processes}
        (logs / PID_FILE).write_text(json.dumps(pids, indent=2) + '\n')
        _wait_ready(node, READY_TIMEOUT_S)
        yield web_url
    finally:
        GraphRun(processes, env).stop()
