"""The MuJoCo plant through the node graph (issue 12, item 3): each node its own OS process, against headless.

With ``plant.engine: mujoco`` the follower plant node publishes its own F/T sensor's raw reading
(``ft_sensor_raw``) and the wall sensor node conditions it (noise, bias, low-pass) instead of computing the
wrench from the joint states and the builtin wall. In lockstep the graph is the headless loop: states and
commands byte-identical, F (world, recomputed by the bag analysis from the sensor-frame wrench) to round-off.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hybrid_analysis.analysis import read_timeseries_csv
from hybrid_analysis.bag_analysis import read_messages, topic_counts
from hybrid_analysis.pipeline import run_graph
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario, load_scenario
from hybrid_common.conversions import wrench_vector

MUJOCO_SCENARIO = 'robots/ur5_table_circle'
"""The robot scenario run on the MuJoCo plant: a UR5 pressing 15 N on a table (first contact at t = 0.19 s)."""
LOCKSTEP_DURATION_S = 1.5
"""Simulated time of the lockstep run: the approach, the contact transient and the first second of pressing."""
REALTIME_DURATION_S = 3.0
"""Wall time (= simulated time) of the realtime smoke run."""
SENSOR_FRAME = 'ur5_wrist_ft'
"""The test scenarios' ``sensor.frame_id``: not the default, so the plant node must stamp the scenario's frame."""
NOISY_SENSOR: dict[str, Any] = {
    'frame_id': SENSOR_FRAME,
    'noise_std': [0.05, 0.05, 0.05, 0.005, 0.005, 0.005],
    'bias': [0.1, -0.1, 0.2, 0.0, 0.01, 0.0],
    'cutoff_hz': 30.0,
    'seed': 7,
}
"""Sensor conditioning on, so the graph == headless equality covers noise, bias and filter once per step."""
FORCE_TOLERANCE = 1e-12
"""|F_graph - F_headless| [N]: the bag analysis recomputes F from the recorded wrench (round-off only)."""


def domain_id() -> int:
    """The ROS domain of this test process (conftest sets a default; a helper exports its own)."""
    return int(os.environ['ROS_DOMAIN_ID'])


def write_mujoco_scenario(folder: Path, duration: float, sensor: dict[str, Any] | None = None) -> Path:
    """:data:`MUJOCO_SCENARIO` with ``plant.engine: mujoco`` (and ``sensor`` if given) as a file in ``folder``."""
    source = load_scenario(MUJOCO_SCENARIO).with_duration(duration).source
    source['name'] = 'ur5_table_circle_mujoco'
    source['plant'] = {'engine': 'mujoco', 'mujoco': {}}
    if sensor is not None:
        source['sensor'] = dict(sensor)
    path = folder / 'ur5_table_circle_mujoco.yaml'
    path.write_text(yaml.safe_dump(source, sort_keys=False))
    return path


def _load(path: Path) -> Scenario:
    scenario = load_scenario(path)
    assert scenario.plant.engine == 'mujoco'
    return scenario


def test_lockstep_graph_on_mujoco_equals_headless(tmp_path: Path) -> None:
    scenario = _load(write_mujoco_scenario(tmp_path, LOCKSTEP_DURATION_S, NOISY_SENSOR))
    out = tmp_path / 'run'
    metrics = run_graph(scenario, out, mode='lockstep', plots=False, domain_id=domain_id())
    assert metrics['mode'] == 'lockstep' and metrics['dropped_messages'] == 0

    steps = scenario.steps
    bag = out / 'bag'
    counts = topic_counts(bag)
    for topic in ('/follower/ft_sensor_raw', '/follower/wrench', '/follower/joint_states'):
        assert steps <= counts[topic] <= steps + 1, (topic, counts[topic])
    assert '/leader/ft_sensor_raw' not in counts  # only a follower plant has a wrist sensor

    # The sensor node conditioned the plant's raw reading (bias, noise, filter): same stamps, other values,
    # in the scenario's frame.
    msgs = read_messages(bag, ['/follower/ft_sensor_raw', '/follower/wrench'])
    raw, wrench = msgs['/follower/ft_sensor_raw'], msgs['/follower/wrench']
    assert sorted(wrench) == sorted(raw)
    assert {m.header.frame_id for m in (*raw.values(), *wrench.values())} == {SENSOR_FRAME}
    assert all(not np.array_equal(wrench_vector(wrench[s].wrench), wrench_vector(raw[s].wrench)) for s in raw)
    in_contact = [s for s in raw if abs(raw[s].wrench.force.z) > 10.0]
    assert len(in_contact) > steps // 2  # the pressing phase is covered

    # The graph run equals the headless run of the same scenario.
    sim = HeadlessSimulation(scenario)
    headless = sim.run()
    graph = read_timeseries_csv(out / 'timeseries.csv')
    assert graph.shape == headless.shape
    columns = sim.columns
    exact = [i for i, c in enumerate(columns) if c.rstrip('0123456789') in ('q', 'qd', 'tau', 'ql', 'qdl', 'qddl')]
    assert len(exact) == 6 * 6
    np.testing.assert_array_equal(graph[:, exact], headless[:, exact])  # states and commands: byte-identical
    force = [columns.index(c) for c in ('fx', 'fy', 'fz', 'mx', 'my', 'mz')]
    worst_force = float(np.max(np.abs(graph[:, force] - headless[:, force])))
    print(f'\nMuJoCo lockstep graph vs headless ({steps} steps): max |F_graph - F_headless| = {worst_force:.3g} N')
    assert worst_force <= FORCE_TOLERANCE
    assert np.max(np.abs(graph - headless)) <= FORCE_TOLERANCE  # every other column (poses, F_d) as well


BIASED_SENSOR: dict[str, Any] = {'frame_id': SENSOR_FRAME, 'bias': [0.5, -0.25, 1.0, 0.0, 0.125, -0.5]}
"""Bias only: the conditioned reading is exactly raw + bias."""


def test_sensor_node_conditions_raw_readings_and_drops_bad_ones(context: Any, tmp_path: Path) -> None:
    """On the MuJoCo plant the sensor reads ``ft_sensor_raw`` (not ``joint_states``): each valid reading is
    conditioned and published once with its stamp; malformed or out-of-order ones are dropped and counted."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from hybrid_common.conversions import set_wrench
    from hybrid_common.qos import SENSOR_QOS
    from hybrid_common.stamps import stamp_from_ns
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from wall_sensor.sensor_node import WallSensorNode

    path = write_mujoco_scenario(tmp_path, 1.0, BIASED_SENSOR)
    sensor = WallSensorNode(
        context=context, namespace='follower', parameter_overrides=[Parameter('scenario_file', value=str(path))]
    )
    probe = rclpy.create_node('probe', context=context)
    raw_pub = probe.create_publisher(WrenchStamped, '/follower/ft_sensor_raw', SENSOR_QOS)
    received: list[WrenchStamped] = []
    wrench_sub = probe.create_subscription(WrenchStamped, '/follower/wrench', received.append, SENSOR_QOS)
    executor = SingleThreadedExecutor(context=context)
    for node in (sensor, probe):
        executor.add_node(node)

    def spin_until(condition: Callable[[], bool], timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return condition()

    period_ns = 10_000_000

    def send(stamp_ns: int, values: np.ndarray | Sequence[float], frame: str = SENSOR_FRAME) -> None:
        msg = WrenchStamped()
        msg.header.stamp, msg.header.frame_id = stamp_from_ns(stamp_ns), frame
        set_wrench(msg.wrench, np.asarray(values, dtype=float))
        raw_pub.publish(msg)

    reading = np.array([1.0, 2.0, -15.0, 0.1, -0.2, 0.3])
    try:
        assert spin_until(lambda: raw_pub.get_subscription_count() == 1 and wrench_sub.get_publisher_count() == 1)
        assert probe.get_subscriptions_info_by_topic('/follower/joint_states') == []  # not the builtin sensor's input
        send(0, reading)
        assert spin_until(lambda: len(received) == 1)
        send(0, reading)  # stamp_backwards
        send(period_ns, reading, frame='world')  # frame
        send(period_ns, [math.nan, 0, 0, 0, 0, 0])  # non_finite
        send(period_ns + period_ns // 2, reading)  # stamp_off_grid
        send(400 * period_ns, reading)  # stamp_future (more than 10 periods ahead)
        send(period_ns, 2 * reading)
        assert spin_until(lambda: len(received) == 2 and sensor.dropped == 5)
        assert {r: n for r, n in sensor.dropped_by_reason.items() if n} == {
            'stamp_backwards': 1,
            'frame': 1,
            'non_finite': 1,
            'stamp_off_grid': 1,
            'stamp_future': 1,
        }
        bias = np.array(BIASED_SENSOR['bias'])
        for k, (msg, raw) in enumerate(zip(received, (reading, 2 * reading), strict=True)):
            assert msg.header.stamp == stamp_from_ns(k * period_ns) and msg.header.frame_id == SENSOR_FRAME
            np.testing.assert_array_equal(wrench_vector(msg.wrench), raw + bias)
        assert sensor.last_k == 1
    finally:
        executor.shutdown()
        probe.destroy_node()
        sensor.destroy_node()


# Wall-clock timing on a shared 2-core machine (seven processes); see test_realtime_graph_runs.
@pytest.mark.flaky(reruns=1)
def test_realtime_graph_on_mujoco_runs(tmp_path: Path) -> None:
    """Smoke test: the MuJoCo plants tick on the wall clock, the sensor conditions their readings, the run ends."""
    scenario = _load(write_mujoco_scenario(tmp_path, REALTIME_DURATION_S))
    out = tmp_path / 'run'
    metrics = run_graph(scenario, out, mode='realtime', plots=False, domain_id=domain_id())
    assert metrics['mode'] == 'realtime' and 'realtime' in metrics  # the plants ran their steps: finished
    counts = topic_counts(out / 'bag')
    # Loose bounds: the run is wall-clock timed. A starved machine makes the plants skip ticks (fewer
    # states than steps) and the newest-only readers skip samples, but every state comes with its reading.
    raw, states = counts['/follower/ft_sensor_raw'], counts['/follower/joint_states']
    assert abs(raw - states) <= 1 and raw <= scenario.steps + 1, counts
    assert raw // 2 <= counts['/follower/wrench'] <= raw, counts
    assert counts['/follower/joint_command'] > 0, counts  # the loop closed through the conditioned wrench
    ts = read_timeseries_csv(out / 'timeseries.csv')
    assert len(ts) > 0 and np.all(np.isfinite(ts))
    print(
        f'\nMuJoCo realtime graph: {states} follower states, {counts["/follower/wrench"]} wrenches, '
        f'{counts["/follower/joint_command"]} commands for {scenario.steps} periods'
    )
