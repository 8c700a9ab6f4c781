"""The soak's pure parts (scripts/soak.py, soak_report.py, foreign_messages.py, loaded_suite.py): the seeded
stall plan, the RSS growth figure, the bag completeness verdict, the foreign messages' marks and the loaded
suite's JUnit reading. The runs themselves are the lead's (30 min) and the scripts' own --minutes 2 check."""

import importlib.util
import itertools
import math
import sys
from array import array
from pathlib import Path

import pytest
from conftest import ROOT

SCRIPTS = ROOT / 'scripts'


def load(name: str):
    sys.path.insert(0, str(SCRIPTS))
    try:
        spec = importlib.util.spec_from_file_location(name, SCRIPTS / f'{name}.py')
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
        return module
    finally:
        sys.path.remove(str(SCRIPTS))


def test_stall_plan_is_seeded_bounded_and_quiet_at_both_ends():
    soak = load('soak')
    nodes = soak.graph_nodes(4)
    assert len(nodes) == 16 and nodes[0] == '/recorder' and nodes[-1] == '/coordinator'
    assert '/follower_4/sensor' in nodes and '/leader/controller' in nodes
    plan = soak.stall_plan(7, 1800.0, nodes, mean_gap_s=20.0, max_stall_s=2.0, all_share=0.1, quiet_s=5.0)
    assert plan == soak.stall_plan(7, 1800.0, nodes, 20.0, 2.0, 0.1, 5.0)  # the seed decides
    assert plan != soak.stall_plan(8, 1800.0, nodes, 20.0, 2.0, 0.1, 5.0)
    assert 50 < len(plan) < 120  # ~1800 / (20 + 1)
    assert all(soak.MIN_STALL_S <= s.length_s <= 2.0 for s in plan)
    assert plan[0].start_s >= 5.0 and plan[-1].start_s + plan[-1].length_s <= 1795.0
    assert all(a.start_s + a.length_s <= b.start_s for a, b in itertools.pairwise(plan))  # never overlapping
    every = [s for s in plan if len(s.targets) > 1]
    assert every and all(set(s.targets) == set(nodes) for s in every)
    assert {s.targets[0] for s in plan if len(s.targets) == 1} <= set(nodes)
    with pytest.raises(ValueError):
        soak.stall_plan(1, 60.0, nodes, mean_gap_s=0.0)


def test_rss_growth_compares_the_first_and_last_windows_after_warm_up():
    report = load('soak_report')
    flat = [(t, 100_000.0) for t in range(0, 600, 5)]
    assert report.rss_growth(flat, 60.0)['growth'] == 0.0
    warm_up_growth = [(t, 50_000.0 if t < 60 else 100_000.0) for t in range(0, 600, 5)]
    assert report.rss_growth(warm_up_growth, 60.0)['growth'] == 0.0  # the warm-up is not counted
    leak = [(t, 100_000.0 * (1 + 0.1 * t / 600)) for t in range(0, 600, 5)]
    g = report.rss_growth(leak, 60.0)
    assert 0.07 < g['growth'] < 0.1 and g['peak_MB'] == pytest.approx(max(r for _, r in leak) / 1024)
    assert report.rss_growth(flat[:14], 60.0)['growth'] is None  # too few samples after warm-up


def test_completeness_finds_lost_and_duplicated_steps():
    report = load('soak_report')
    scan = report.BagScan()
    scan.topics['/leader/joint_states'].steps.extend(range(10))
    scan.topics['/follower/joint_command'].steps.extend([0, 1, 2, 2, 4])
    scan.topics['/clock'].steps.extend([0, 0, 1])
    published = {'/leader/joint_states': set(range(9)), '/follower/joint_command': {0, 1, 2, 3, 4}}
    c = report.completeness(scan, published)
    assert not c['complete'] and c['lost'] == 1 and c['duplicates'] == 1  # /clock's re-announcement is no data
    assert c['topics']['/follower/joint_command']['published_not_recorded_first'] == [3]
    assert c['topics']['/leader/joint_states']['recorded_not_logged'] == 1  # the last cycle: not a loss
    scan.topics['/follower/joint_command'].steps = array('q', [4, 3, 2, 1, 0])
    assert report.completeness(scan, published)['complete']


def test_every_foreign_message_carries_its_mark_and_graph_messages_do_not():
    pytest.importorskip('rclpy')
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    foreign = load('foreign_messages')
    builder = foreign.Builder(joints=6, period=0.01, sensor_frame='follower_ft_sensor')
    period_ns = 10_000_000
    for fault in foreign.FAULTS:
        msg = getattr(builder, fault.build)(500)
        assert foreign.is_foreign(fault.topic if fault.topic.startswith('/') else f'/f/{fault.topic}', msg, period_ns)
    graph_state = JointState()
    graph_state.header.stamp = builder.stamp(500)
    graph_wrench = WrenchStamped()
    graph_wrench.header.frame_id = 'follower_ft_sensor'
    graph_wrench.wrench.torque.z = 0.25
    assert not foreign.is_foreign('/f/joint_states', graph_state, period_ns)
    assert not foreign.is_foreign('/f/wrench', graph_wrench, period_ns)
    assert not foreign.is_foreign('/clock', Clock(clock=builder.stamp(500)), period_ns)
    targets = foreign.fault_targets('leader', ['follower_1', 'follower_2'])
    assert ('/follower_2/wrench' in {t for _, t in targets}) and ('/leader/wrench' not in {t for _, t in targets})
    assert sum(t == '/clock' for _, t in targets) == 1


def test_faults_name_the_reason_the_validation_gives():
    pytest.importorskip('rclpy')
    from hybrid_common.conversions import joint_state_vectors
    from hybrid_common.stamps import step_index
    from hybrid_common.validation import MessageError, StepReference, check_frame, step_of, wrench

    foreign = load('foreign_messages')
    builder = foreign.Builder(joints=6, period=0.01, sensor_frame='follower_ft_sensor')
    names = [f'follower_joint_{i}' for i in range(1, 7)]
    reference = StepReference(10_000_000, realtime=False)
    reference.observe(500)
    for fault in foreign.FAULTS:
        if fault.topic not in ('joint_states', 'joint_command', 'wrench'):
            continue
        msg = getattr(builder, fault.build)(500)
        with pytest.raises(MessageError) as exc:
            k = step_index(msg.header.stamp, 0.01)
            if fault.topic == 'wrench':
                check_frame(msg.header.frame_id, 'follower_ft_sensor')
                f, t = msg.wrench.force, msg.wrench.torque
                wrench([f.x, f.y, f.z, t.x, t.y, t.z], msg.header.frame_id, 'follower_ft_sensor')
            else:
                joint_state_vectors(msg, names, ('position', 'velocity', 'effort'), fault.topic)
            step_of(k * 10_000_000, 10_000_000, last=400, reference=reference.current(), max_lead=5)
        assert exc.value.reason == fault.reason, fault.name
    assert math.isclose(foreign.MARK, 1.2345e-300)


LOADED_SUITE_SAMPLE = """
import pathlib, pytest
MARK = pathlib.Path(__file__).with_name('failed_once')

@pytest.fixture
def broken():
    raise RuntimeError('fixture')

def test_ok():
    pass

def test_bad():
    assert False

def test_err(broken):
    pass

def test_skip():
    pytest.skip('z')

@pytest.mark.flaky(reruns=1)
def test_flaky():
    if not MARK.exists():
        MARK.write_text('x')
        assert False, 'first attempt'
"""


def test_loaded_suite_reads_failures_reruns_and_skips_from_junit(tmp_path: Path):
    """From the JUnit report of a real pytest run (this install's pytest-rerunfailures writes a rerun test once
    per attempt), and from a report with a ``<rerun>`` child (other versions)."""
    import subprocess
    import sys

    suite = load('loaded_suite')
    (tmp_path / 'test_sample.py').write_text(LOADED_SUITE_SAMPLE)
    xml = tmp_path / 'r.xml'
    argv = [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '-p', 'no:randomly', f'--junitxml={xml}']
    subprocess.run([*argv, 'test_sample.py'], cwd=tmp_path, capture_output=True, timeout=120)
    r = suite.junit_result(xml, 1)
    assert (r.passed, r.failed, r.errors, r.skipped) == (2, 1, 1, 1)
    assert r.failing == ['test_sample.py::test_bad', 'test_sample.py::test_err']
    assert r.rerun == ['test_sample.py::test_flaky'] and not r.ok
    xml.write_text(
        '<testsuites><testsuite><testcase classname="test.test_c" name="test_flaky"><rerun message="w"/></testcase>'
        '</testsuite></testsuites>'
    )
    r = suite.junit_result(xml, 1)
    assert (r.passed, r.rerun, r.ok) == (1, ['test/test_c.py::test_flaky'], True)
    missing = suite.junit_result(tmp_path / 'none.xml', 2)
    assert missing.errors == 1 and not missing.ok
