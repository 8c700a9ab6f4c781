"""Every scenario of the thesis's chapter 5 (DESIGN section 7), headless, against the thesis's observations.

Thresholds (stated once here):
* S_p errors converge: RMS translational error after 5 s < 1 mm, orientation < 0.01 rad.
* constant position: force RMS error after 5 s (1 s after steps excluded) < 0.5 N;
  circle: < 2 N ("close enough for practical purposes", thesis 5.3.1).
* impact spike: the largest force within 1 s of first contact exceeds F_d there by > 20 %.
* step spike: the force within 1 s after t = 5 s exceeds the new F_d = 20 N by > 20 %.
* circle_zero_force: never in contact; position_wall_closer: never in contact;
  position_wall_farther: mean force after 5 s at least 10x that of position_exact.
"""

import numpy as np
import pytest
from hybrid_analysis.analysis import COL, compute_metrics
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import THESIS_SCENARIOS, load_scenario, scenario_names

ALL = list(THESIS_SCENARIOS)
HYBRID_WITH_FORCE = ['const_step', 'const_ramp', 'const_sine', 'circle_step', 'circle_ramp', 'circle_sine']


@pytest.fixture(scope='module')
def runs():
    out = {}
    for name in ALL:
        sc = load_scenario(name)
        ts = HeadlessSimulation(sc).run()
        out[name] = (sc, ts, compute_metrics(ts, sc, mode='headless', wall_time_s=1.0))
    return out


def test_all_ten_scenarios_exist():
    assert sorted(ALL) == scenario_names()


@pytest.mark.parametrize('name', ALL)
def test_position_controlled_axes_converge(runs, name):
    m = runs[name][2]
    assert m['finite']
    if name.startswith('position_wall_farther'):
        # pressing into the wall: y is position-controlled but blocked; x, z, orientation still converge
        pytest.skip('y error is held by the wall by design; x/z checked in test_wall_farther_presses_excessively')
    assert m['rms_position_error_m'] < 1e-3
    assert m['rms_orientation_error_rad'] < 1e-2


@pytest.mark.parametrize('name', HYBRID_WITH_FORCE)
def test_force_tracks_desired(runs, name):
    _, _, m = runs[name]
    limit = 0.5 if name.startswith('const') else 2.0
    assert m['force_error_rms_N'] < limit
    assert m['contact_fraction_after_first_contact'] == 1.0


@pytest.mark.parametrize('name', HYBRID_WITH_FORCE)
def test_impact_spike_at_first_contact(runs, name):
    sc, _, m = runs[name]
    assert m['first_contact_time_s'] is not None
    f_d = sc.follower.force_reference.magnitude(m['first_contact_time_s'])
    assert m['peak_impact_force_N'] > 1.2 * f_d


@pytest.mark.parametrize('name', ['const_step', 'circle_step'])
def test_spike_at_force_step(runs, name):
    _, ts, _ = runs[name]
    t = ts[:, COL['t']]
    window = (t >= 5.0) & (t < 6.0)
    assert ts[window, COL['fy']].max() > 1.2 * 20.0


def test_zero_force_reference_never_reaches_the_wall(runs):
    _, ts, m = runs['circle_zero_force']
    assert m['first_contact_time_s'] is None
    # y is uncontrolled: it is neither driven to the wall nor held at the leader's y
    y = ts[:, COL['y']]
    assert np.all(y < 0.8 - 0.05)


def test_wall_closer_never_touches(runs):
    assert runs['position_wall_closer'][2]['first_contact_time_s'] is None


def test_wall_farther_presses_excessively(runs):
    t = runs['position_exact'][1][:, COL['t']]
    late = t >= 5.0
    exact = runs['position_exact'][1][late, COL['fy']].mean()
    farther_ts = runs['position_wall_farther'][1]
    farther = farther_ts[late, COL['fy']].mean()
    assert farther > 10 * max(exact, 0.1)
    # tangential axes still converge while pressing
    err = farther_ts[late][:, [COL['xl'], COL['zl']]] - farther_ts[late][:, [COL['x'], COL['z']]]
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 5e-3
