"""The meshcat server of the browser view, bound to 127.0.0.1 only, and a handle to run it as a child process.

    python -m hybrid_bringup.meshcat_server      # prints zmq_url=... and web_url=..., serves until SIGINT/SIGTERM

meshcat's server (``meshcat.servers.zmqserver.ZMQWebSocketBridge``) binds its ZeroMQ socket to the host it
is given, but its web server (``tornado``'s ``Application.listen(port)``, no address) to every interface.
:class:`LocalBridge` passes ``address='127.0.0.1'`` to that call, so both sockets listen on the loopback
interface only (test/test_viewer.py checks the server's listening sockets). Ports: the first free ones
from 6000 (ZeroMQ) and 7000 (web), as meshcat chooses them, unless given.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from hybrid_bringup.processes import GraphRun, NodeProcess

LOCALHOST = '127.0.0.1'
"""The only address the meshcat server listens on."""
SERVER_START_TIMEOUT_S = 20.0
"""How long :class:`MeshcatServer` waits for the server to print its addresses."""


class LocalBridge:
    """meshcat's ZMQ-to-WebSocket bridge with both of its sockets on 127.0.0.1 (see the module docstring)."""

    def __init__(self, zmq_port: int | None = None, web_port: int | None = None) -> None:
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        class Bridge(ZMQWebSocketBridge):
            def make_app(self) -> Any:
                app = super().make_app()
                app.listen = functools.partial(type(app).listen, app, address=LOCALHOST)
                return app

        zmq_url = None if zmq_port is None else f'tcp://{LOCALHOST}:{zmq_port}'
        self.bridge = Bridge(zmq_url=zmq_url, host=LOCALHOST, port=web_port)
        self.zmq_url: str = self.bridge.zmq_url
        self.web_url: str = self.bridge.web_url

    def run(self) -> None:
        self.bridge.run()


class MeshcatServer:
    """The meshcat server (``python -m hybrid_bringup.meshcat_server``) as a child process; a context manager.

    It dies with its parent (``PR_SET_PDEATHSIG``, as the graph's nodes); :meth:`stop` ends it by PID.
    """

    def __init__(self, log_path: Path, zmq_port: int | None = None, web_port: int | None = None) -> None:
        argv = [sys.executable, '-u', '-m', 'hybrid_bringup.meshcat_server']
        argv += [] if zmq_port is None else ['--zmq-port', str(zmq_port)]
        argv += [] if web_port is None else ['--web-port', str(web_port)]
        self.process = NodeProcess('meshcat_server', argv, Path(log_path))
        self.zmq_url = ''
        self.web_url = ''

    def start(self, env: dict[str, str] | None = None, timeout: float = SERVER_START_TIMEOUT_S) -> MeshcatServer:
        """Start the server and wait until it has printed its addresses (RuntimeError naming the log if not)."""
        self.process.start(dict(os.environ) if env is None else env)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            lines = self.process.log_path.read_text().splitlines()
            urls = dict(line.split('=', 1) for line in lines if line.startswith(('zmq_url=', 'web_url=')))
            if {'zmq_url', 'web_url'} <= set(urls):
                self.zmq_url, self.web_url = urls['zmq_url'], urls['web_url']
                return self
            if self.process.returncode() is not None:
                break
            time.sleep(0.05)
        how = self.process.how_it_ended()
        self.stop()
        raise RuntimeError(
            f'the meshcat server {how} without serving (log {self.process.log_path}):\n{self.process.tail()}'
        )

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def stop(self) -> None:
        """SIGINT, then SIGKILL after the graph's grace period; idempotent."""
        GraphRun([self.process], {}).stop()

    def __enter__(self) -> MeshcatServer:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    """Serve the meshcat page and its ZeroMQ socket on 127.0.0.1 until SIGINT/SIGTERM."""
    p = argparse.ArgumentParser(description='meshcat server bound to 127.0.0.1 (prints zmq_url= and web_url=)')
    p.add_argument('--zmq-port', type=int, default=None, help='default: the first free port from 6000')
    p.add_argument('--web-port', type=int, default=None, help='default: the first free port from 7000')
    args = p.parse_args(argv)

    def interrupt(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    bridge = LocalBridge(args.zmq_port, args.web_port)
    print(f'zmq_url={bridge.zmq_url}', flush=True)
    print(f'web_url={bridge.web_url}', flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
