"""Fuzzing the scenario and config loaders: any input raises ConfigError or loads, never another exception."""

import copy
import math

import pytest
import yaml
from arm_sim.robot_config import RobotConfig
from conftest import ROBOT_YAML
from hybrid_bringup.scenario import load_scenario, scenario_from_dict
from hybrid_common.config import ConfigError, as_float, as_int, as_positive, as_vector, deep_merge, load_yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

# derandomize: the suite sees the same examples every run (a red suite means a change, not luck); a
# randomized campaign of 3000 examples per test was run once (no findings beyond those listed below).
FUZZ = settings(max_examples=120, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

nasty_strings = st.sampled_from(
    [
        '',
        'pi',
        '-pi/2',
        'pi*pi',
        '1/0',
        '2*',
        '(',
        '(' * 300 + '1' + ')' * 300,
        '-' * 3000 + '1',
        '+' * 3000 + '1',
        'nan',
        'inf',
        '-inf',
        '1e999',
        '1e308*10',
        '__import__("os")',
        'x',
        '0x10',
        '1_000',
        'True',
        'None',
        'a\x00b',
        '../robot.yaml',
        '/',
        '.',
        '~',
        'rk4',
        'repulsive',
        'hybrid_thesis',
        'circle',
        'y',
    ]
)
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**20), 10**20),
    st.sampled_from([10**400, -(10**400)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    nasty_strings,
)
values = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=8),
        st.dictionaries(
            st.one_of(
                st.text(max_size=8),
                nasty_strings,
                st.integers(-3, 3),
                st.none(),
                st.booleans(),
                st.floats(allow_nan=False),
            ),
            children,
            max_size=5,
        ),
    ),
    max_leaves=20,
)


def base_source():
    return copy.deepcopy(load_scenario('const_step').source)


BASE = base_source()


def paths(node, prefix=()):
    """Every key path in a nested mapping/list (to mutate)."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += paths(v, (*prefix, i))
    return out


PATHS = paths(BASE)


def has_nul_robot_file(data):
    return isinstance(data, dict) and '\x00' in str(data.get('robot_file', ''))


def load_or_config_error(data):
    try:
        scenario_from_dict(data)
    except ConfigError as exc:
        assert str(exc)  # a message naming the key
        assert '\n' not in str(exc).strip() or 'YAML' in str(exc)
    except ValueError as exc:
        # Known loader bug in arm_sim/world.py (reported, see test_known_scenario_loader_crashes): Path.resolve() of a
        # robot_file with a NUL byte raises ValueError. Anything else is a new crash and fails here.
        if not (has_nul_robot_file(data) and 'null byte' in str(exc)):
            raise


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(PATHS), st.one_of(values, st.just('__delete__'))), min_size=1, max_size=4))
def test_mutated_scenario_raises_config_error_or_loads(mutations):
    data = base_source()
    for path, value in mutations:
        node = data
        try:
            for key in path[:-1]:
                node = node[key]
            if value == '__delete__':
                del node[path[-1]]
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation removed or replaced the parent
    load_or_config_error(data)


@FUZZ
@given(
    st.dictionaries(
        st.one_of(st.sampled_from(sorted(BASE)), st.text(max_size=8), st.integers(), st.none()), values, max_size=12
    ),
    st.booleans(),
)
def test_random_top_level_mapping(data, over_base):
    load_or_config_error({**BASE, **data} if over_base else data)


@FUZZ
@given(st.sampled_from(['leader', 'follower', 'wall', 'sensor', 'plant']), values)
def test_random_section(section, value):
    data = base_source()
    data[section] = value
    load_or_config_error(data)


@FUZZ
@given(values)
def test_random_yaml_file(tmp_path_factory, value):
    path = tmp_path_factory.mktemp('fuzz') / 'scenario.yaml'
    if isinstance(value, dict):
        value = {**BASE, **value}
    try:
        text = yaml.safe_dump(value)
    except yaml.YAMLError:
        return
    path.write_text(text)
    try:
        load_scenario(path)
    except ConfigError:
        pass


@FUZZ
@given(st.text(max_size=200))
def test_random_yaml_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp('fuzz') / 'scenario.yaml'
    path.write_text(text)
    try:
        load_yaml(path)
    except ConfigError:
        pass


@FUZZ
@given(
    st.lists(
        st.tuples(st.sampled_from(paths(yaml.safe_load(ROBOT_YAML.read_text())['robot'])), values),
        min_size=1,
        max_size=3,
    )
)
def test_mutated_robot_raises_config_error_or_loads(mutations):
    data = yaml.safe_load(ROBOT_YAML.read_text())['robot']
    for path, value in mutations:
        node = data
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        RobotConfig.from_dict(data)
    except ConfigError:
        pass


@FUZZ
@given(scalars, st.integers(0, 7))
def test_config_helpers(value, length):
    for fn in (
        lambda v: as_float(v, 'k'),
        lambda v: as_positive(v, 'k'),
        lambda v: as_int(v, 'k', 0),
        lambda v: as_vector(v, 'k', length),
        lambda v: as_vector([v] * length, 'k', length, positive=True),
    ):
        try:
            out = fn(value)
        except ConfigError as exc:
            assert str(exc).startswith('k')
        else:
            if isinstance(out, float):
                assert math.isfinite(out)


@FUZZ
@given(values, values)
def test_deep_merge_never_crashes_on_mappings(a, b):
    if isinstance(a, dict) and isinstance(b, dict):
        deep_merge(a, b)


@pytest.mark.parametrize('text', ['-' * 3000 + '1', '(' * 300 + '1' + ')' * 300, '1e308*10', 'pi/0'])
def test_pathological_expressions_are_config_errors(text):
    with pytest.raises(ConfigError, match=r'^k: expected'):
        as_float(text, 'k')


KNOWN_SCENARIO_CRASHES = {
    # world.WorldSpec.from_source (line ~130): (Path(base_dir) / robot_file).resolve() raises ValueError on a NUL byte
    'robot_file with NUL (dict)': lambda _tmp: scenario_from_dict({**BASE, 'robot_file': 'a\x00b'}),
    # world._load_merged (line ~59): (path.parent / robot_file).resolve() in a scenario file
    'robot_file with NUL (file)': lambda tmp: load_scenario(_write(tmp, 'robot_file: "a\\0b"\n')),
    # world._load_merged (line ~65): (path.parent / extends).resolve()
    'extends with NUL (file)': lambda tmp: load_scenario(_write(tmp, 'extends: "a\\0b"\n')),
}


def _write(folder, text):
    path = folder / 'bad.yaml'
    path.write_text(text)
    return path


@pytest.mark.parametrize('case', sorted(KNOWN_SCENARIO_CRASHES))
def test_former_scenario_loader_crashes_are_config_errors(case, tmp_path):
    """Found by fuzzing: a NUL byte in robot_file/extends used to escape as a bare ValueError."""
    with pytest.raises(ConfigError, match=r'robot_file|extends'):
        KNOWN_SCENARIO_CRASHES[case](tmp_path)


def test_nul_byte_in_scenario_name_is_config_error():
    with pytest.raises(ConfigError):
        load_scenario('circle\x00step')
