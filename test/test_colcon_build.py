"""A colcon workspace build of ``src/`` works: the install space alone runs a node that finds its scenario by name.

colcon comes from pip (requirements.lock: colcon-core, colcon-ros with its ament_python support,
colcon-python-setup-py, colcon-bash). The seven packages are built into a scratch workspace (build/,
install/ and log/ under ``tmp_path``; the repository is only read), ``install/local_setup.bash`` is
sourced in a bash subprocess, and there

- every package is imported from the install space, not from the editable installs of ``.venv``;
- ``config/`` is found as ``hybrid_bringup``'s installed share data through ``ament_index_python``
  (the source tree's ``config/`` is not reachable from an installed module);
- the follower node's installed console script, started with ``-p scenario_file:=circle_step``,
  reaches 'configured' (autostart: then active) and stops cleanly on SIGINT (status 0).

Before config/ was installed as share data the node refused with ``unknown scenario 'circle_step':
choose one of []``.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hybrid_common.resources import PROJECT_PACKAGES

pytest.importorskip('colcon_core', reason='colcon is not installed (requirements.lock brings colcon-core, colcon-ros)')

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'
PACKAGES = PROJECT_PACKAGES
BUILD_TIMEOUT_S = 300.0
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
# Variables that would chain another workspace or a source tree in front of the install space.
FOREIGN_PATHS = ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'HYBRID_CONFIG_DIR')

PROBE = """
import importlib, json, sys
from hybrid_common.resources import config_dir, scenario_dir
modules = {name: importlib.import_module(name).__file__ for name in sys.argv[1:]}
print(json.dumps({'modules': modules, 'config_dir': str(config_dir()),
                  'scenarios': sorted(p.stem for p in scenario_dir().glob('*.yaml'))}))
"""


def _clean_env(tmp_path: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in FOREIGN_PATHS}
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        ROS_LOG_DIR=str(tmp_path / 'ros_log'),
        COLCON_HOME=str(tmp_path / 'colcon_home'),
        PYTHONUNBUFFERED='1',
        PYTHONDONTWRITEBYTECODE='1',
    )
    return env


def _build_artefacts() -> dict[str, int]:
    """Files under ``src/`` that a build could write (build/, install/, log/, egg-info), with mtimes."""
    found: dict[str, int] = {}
    for package in SRC.iterdir():
        for pattern in ('build/**/*', 'install/**/*', 'log/**/*', '*.egg-info/*'):
            for path in package.glob(pattern):
                if path.is_file():
                    found[str(path)] = path.stat().st_mtime_ns
    return found


def _sourced(install: Path, *command: str) -> list[str]:
    """``command`` run by bash after ``source install/local_setup.bash`` (exec: same process)."""
    return ['bash', '-c', 'source "$1/local_setup.bash" && shift && exec "$@"', 'bash', str(install), *command]


def _colcon_build(tmp_path: Path, env: dict[str, str]) -> Path:
    install = tmp_path / 'install'
    command = [
        sys.executable,
        '-c',
        'import sys; from colcon_core.command import main; sys.exit(main())',
        '--log-base',
        str(tmp_path / 'log'),
        'build',
        '--base-paths',
        str(SRC),
        '--build-base',
        str(tmp_path / 'build'),
        '--install-base',
        str(install),
    ]
    before = _build_artefacts()
    result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}'
    assert _build_artefacts() == before, 'colcon build wrote into the source tree'
    for name in PACKAGES:
        assert f'Finished <<< {name}' in result.stdout, result.stdout[-4000:]
    return install


def _wait_for(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> list[str]:
    """Lines of ``proc``'s output up to the first containing ``needle`` (or its end, or the timeout)."""
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if line is None:
            break
        seen.append(line)
        if needle in line:
            break
    return seen


def test_installed_workspace_runs_a_node_that_finds_its_scenario(tmp_path: Path) -> None:
    env = _clean_env(tmp_path)
    install = _colcon_build(tmp_path, env)
    share_config = install / 'hybrid_bringup' / 'share' / 'hybrid_bringup' / 'config'
    assert (share_config / 'scenarios' / 'circle_step.yaml').is_file()

    probe = subprocess.run(
        _sourced(install, sys.executable, '-c', PROBE, *PACKAGES),
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert probe.returncode == 0, probe.stderr
    found = json.loads(probe.stdout.strip().splitlines()[-1])
    for name, module_file in found['modules'].items():
        assert Path(module_file).resolve().is_relative_to(install.resolve()), f'{name} imported from {module_file}'
    assert Path(found['config_dir']).resolve() == share_config.resolve()
    assert 'circle_step' in found['scenarios']

    node = install / 'hybrid_follower' / 'lib' / 'hybrid_follower' / 'follower_node'
    proc = subprocess.Popen(
        _sourced(install, str(node), '--ros-args', '-r', '__ns:=/follower', '-p', 'scenario_file:=circle_step'),
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        seen = _wait_for(proc, 'follower controller configured', READY_TIMEOUT_S)
        output = ''.join(seen)
        assert 'follower controller configured' in output, f'the installed node did not get ready:\n{output}'
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=STOP_TIMEOUT_S) == 0, f'status {proc.returncode} after SIGINT:\n{output}'
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
