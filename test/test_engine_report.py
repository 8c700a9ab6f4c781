"""The builtin-vs-MuJoCo report: the matched contact's solref against MuJoCo's forward map, and a short run."""

from __future__ import annotations

import pytest
from arm_sim.mujoco_config import MujocoConfig
from arm_sim.mujoco_plant import predict_contact_equivalent
from hybrid_analysis.engine_report import MATCHED_IMPEDANCE, markdown, matched_solref, run_variants, variant
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import load_scenario


@pytest.mark.parametrize(('stiffness', 'damping', 'mass'), [(1586.4, 260.0, 10.6), (1e4, 50.0, 4.3), (2e5, 1.0, 6.5)])
def test_matched_solref_round_trips_through_mujocos_contact_law(stiffness: float, damping: float, mass: float) -> None:
    solref = matched_solref(stiffness, damping, mass, MATCHED_IMPEDANCE)
    solimp = (MATCHED_IMPEDANCE, MATCHED_IMPEDANCE, 0.001, 0.5, 2.0)
    predicted = predict_contact_equivalent(MujocoConfig(solref=solref, solimp=solimp), mass, penetration=1e-4)
    assert predicted.stiffness == pytest.approx(stiffness, rel=1e-12)
    assert predicted.damping == pytest.approx(damping, rel=1e-12, abs=1e-12)


def test_matched_variant_has_the_repulsive_fields_local_stiffness() -> None:
    """On the matched MuJoCo contact, the settled contact's K_eq is the builtin field's k_loc at F_d(0)."""
    base = load_scenario('const_step').with_duration(4.0)  # F_d = 10 N before the step at 5 s
    sim = HeadlessSimulation(variant(base, 'mujoco matched'))
    sim.run()
    from hybrid_analysis.engine_report import repulsive_local_stiffness

    equivalent = sim.follower_plant.contact_equivalent()
    assert equivalent is not None
    assert equivalent.stiffness == pytest.approx(repulsive_local_stiffness(base), rel=1e-9)


def test_report_rows_and_table() -> None:
    rows = run_variants(('position_exact',), duration=1.0)
    assert [r['variant'] for r in rows] == ['builtin', 'mujoco default', 'mujoco matched']
    text = markdown(rows)
    assert text.count('| position_exact |') == 3
