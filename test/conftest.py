"""Shared fixtures. Every ROS-touching test keeps traffic on loopback with its own domain."""

import contextlib
import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')

from pathlib import Path

import numpy as np
import pytest
from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotConfig

ROOT = Path(__file__).resolve().parents[1]
ROBOT_YAML = ROOT / 'config' / 'robot.yaml'


@pytest.fixture(scope='session', autouse=True)
def gain_schedule_cache(tmp_path_factory):
    """The suite's disk cache of hybrid_robust's gain tables (``HYBRID_CACHE_DIR``, inherited by every process a
    test starts) in a folder of its own, not the user's ``~/.cache``; a caller's setting is kept."""
    if 'HYBRID_CACHE_DIR' not in os.environ:
        os.environ['HYBRID_CACHE_DIR'] = str(tmp_path_factory.mktemp('gain_schedule_cache'))
    return Path(os.environ['HYBRID_CACHE_DIR'])


@pytest.fixture(scope='session')
def robot_config() -> RobotConfig:
    return RobotConfig.from_file(ROBOT_YAML)


@pytest.fixture(scope='session')
def arm(robot_config) -> ArmModel:
    return ArmModel(robot_config)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def context():
    """A fresh rclpy Context per test (rclpy's own test idiom), shut down afterwards, and its DDS participant
    with it: a garbage collection frees the test's nodes that nothing destroyed (an rmw context keeps its
    participant while any node of it exists; executors and nodes hold each other in cycles, which only the
    collector frees). Without it up to 8 participants were alive in pytest's process at once, and a suite run
    hung (2026-12-17, in test_lifecycle's realtime test, under SCHED_FIFO): the flow-controller threads of two
    leaked participants spinning, the test thread waiting on a discovery mutex while it created a subscription
    (the busy loop of ros2/rmw_fastrtps#666). With it, no participant is left when the next test starts."""
    import gc

    import rclpy  # here, so that the pure-math tests never load rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
        gc.collect()


REALTIME_TEST_PRIORITY = 50
"""SCHED_FIFO priority of the in-process realtime tests (:func:`realtime_priority`), as ``--rt-priority``."""


def _set_scheduler(policy: int, priority: int) -> bool:
    """Every thread of this process (pytest's, the middleware's) to ``policy``; False if refused."""
    from hybrid_common.node_runner import set_process_scheduler

    try:
        set_process_scheduler(policy, priority)
    except (PermissionError, AttributeError, OSError):
        return False
    return True


@contextlib.contextmanager
def fifo_scheduling(priority: int = REALTIME_TEST_PRIORITY):
    """Every thread of this process under SCHED_FIFO ``priority`` inside the block, back to normal scheduling
    after it; yields whether the machine allowed it (without the privilege the block runs at normal priority).
    Processes started inside the block inherit the policy: start them before it."""
    raised = _set_scheduler(os.SCHED_FIFO, priority)
    try:
        yield raised
    finally:
        if raised:
            _set_scheduler(os.SCHED_OTHER, 0)


@pytest.fixture
def realtime_priority():
    """Run the test's process under SCHED_FIFO (every thread: an in-process realtime graph, or the probe of a
    process graph at its nodes' priority), back to normal scheduling afterwards. Without the privilege the test runs at
    normal priority. Why: five nodes on one executor at normal priority get a third of a core on a machine
    kept busy by other work (the loaded suite, issue 15), and a wall-clock loop then measures the machine,
    not the nodes (a loaded run: mean |F| 31 N and 187 mm behind the leader for F_d 15 N)."""
    with fifo_scheduling() as raised:
        yield raised


def _threads_off_normal_scheduling() -> list[int]:
    """Thread ids of this process whose policy is not SCHED_OTHER."""
    out = []
    for tid in os.listdir('/proc/self/task'):
        try:
            if os.sched_getscheduler(int(tid)) != os.SCHED_OTHER:
                out.append(int(tid))
        except (ProcessLookupError, PermissionError):
            pass  # the thread ended meanwhile
    return out


@pytest.fixture(autouse=True)
def normal_scheduling_after_the_test(request):
    """After every test, every thread of pytest's process is back on SCHED_OTHER; a test that leaves one on
    SCHED_FIFO (which would starve every later test on a busy machine) errors, naming itself, and the threads
    are reset. It cannot see inside a test that asks for FIFO: the suite hangs of issue 15 happened there (see
    :func:`context`)."""
    yield
    if not hasattr(os, 'sched_getscheduler'):
        return
    left = _threads_off_normal_scheduling()
    if left:
        _set_scheduler(os.SCHED_OTHER, 0)
        pytest.fail(f'{request.node.nodeid} left {len(left)} threads of the test process off SCHED_OTHER: {left[:8]}')
