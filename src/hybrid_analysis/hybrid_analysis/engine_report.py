"""The chapter-5 scenarios on the MuJoCo plant beside the builtin plant: what reproduces, what differs.

    python -m hybrid_analysis.engine_report [--out report/engines] [--duration S]

The thesis arm is exported to URDF (:func:`arm_sim.urdf.to_urdf`) and loaded by MuJoCo, which brings
its own rigid-body dynamics, integrator (``implicitfast``, 1 ms) and contact. Each of the ten scenarios
runs headless three times:

* ``builtin``: the thesis reproduction (our RK4 plant, the repulsive wall field of eq. 5.1);
* ``mujoco default``: MuJoCo's default soft contact (``solref`` = (0.02 s, 1), ``solimp`` default) on the
  wall plane, as a user would first try it;
* ``mujoco matched``: MuJoCo's contact with its equivalent stiffness set to the repulsive field's local
  stiffness at the scenario's F_d(0) (:func:`matched_solref`; the contact the thesis's gains were made
  for), lightly damped (:data:`MATCHED_DAMPING_RATIO`), at a low impedance (:data:`MATCHED_IMPEDANCE`).

The table states the figures of merit of each run and the contact's equivalent stiffness K_eq and
damping B_eq (:meth:`arm_sim.mujoco_plant.MujocoPlant.contact_equivalent`) at the end of the run, so the
stability tool (``python -m hybrid_analysis.stability --contact spring_damper``) can be applied to it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from arm_sim.contact import repulsive_distance_for_force, repulsive_stiffness
from arm_sim.mujoco_config import DEFAULT_SOLIMP
from arm_sim.plant import PlantConfig
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import THESIS_SCENARIOS, Scenario, load_scenario

from hybrid_analysis.analysis import compute_metrics
from hybrid_analysis.stability.model import force_axis_discrete_matrix, spectral_radius

MATCHED_IMPEDANCE = 0.02
"""solimp d0 = d_width of the matched contact (constant, so K_eq does not depend on depth). MuJoCo's soft
contact passes the fraction d of the arm's applied push straight into the contact force (f ≈ d m a_0 plus the
spring part); at MuJoCo's default d = 0.9-0.95 the contact is nearly rigid to the 100 Hz force loop, which
the thesis's force gains cannot hold (the ``mujoco default`` rows). d = 0.02 makes it the spring the
gains were made for."""
MATCHED_DAMPING_RATIO = 0.1
"""B_eq = 2 ζ √(K_eq m) of the matched contact: lightly damped, as the thesis's field (which has none)."""
VARIANTS = ('builtin', 'mujoco default', 'mujoco matched')


def matched_solref(stiffness: float, damping: float, effective_mass: float, impedance: float) -> tuple[float, float]:
    """MuJoCo's direct ``solref`` (-s_k, -s_b) whose contact has equivalent stiffness and damping (K_eq, B_eq).

    MuJoCo's reference acceleration is a_ref = -(s_k/d_w²) r - (s_b/d_w) v and its regulariser
    R = (1 - d)/d · A, A = 1/m the contact's inverse effective mass (``MujocoPlant.contact_mass``), so with a
    constant impedance d = d_w (solimp d0 = d_width): K_eq = (s_k/d²)·d/R = s_k m/(1 - d) and
    B_eq = (s_b/d)/R = s_b m/(1 - d). Hence s_k = K_eq (1 - d)/m, s_b = B_eq (1 - d)/m.
    :func:`arm_sim.mujoco_plant.predict_contact_equivalent` is the forward map (``test/test_engine_report.py``
    checks the round trip).
    """
    if not (stiffness > 0 and damping >= 0 and effective_mass > 0 and 0 < impedance < 1):
        raise ValueError(f'matched_solref: bad input {stiffness=}, {damping=}, {effective_mass=}, {impedance=}')
    scale = (1.0 - impedance) / effective_mass
    return -stiffness * scale, -damping * scale


def repulsive_local_stiffness(scenario: Scenario) -> float:
    """k_loc = -dF/dρ of the scenario's repulsive wall at its equilibrium for F_d(0) (N/m)."""
    wall = scenario.wall
    force = float(np.linalg.norm(scenario.follower.force_reference.wrench(0.0)[:3])) or 10.0
    rho = repulsive_distance_for_force(force, wall.eta, wall.rho0)
    return float(repulsive_stiffness(rho, wall.eta, wall.rho0, wall.rho_min))


def variant(scenario: Scenario, name: str) -> Scenario:
    """``scenario`` on the plant of variant ``name`` (module docstring)."""
    if name == 'builtin':
        return scenario
    if name == 'mujoco default':
        return dataclasses.replace(scenario, plant=PlantConfig(engine='mujoco', mujoco={}))
    probe = HeadlessSimulation(dataclasses.replace(scenario, plant=PlantConfig(engine='mujoco', mujoco={})))
    mass = float(probe.follower_plant.contact_mass)  # type: ignore[attr-defined]  # MuJoCo's 1/A of the contact
    k_loc = repulsive_local_stiffness(scenario)
    solref = matched_solref(k_loc, 2.0 * MATCHED_DAMPING_RATIO * math.sqrt(k_loc * mass), mass, MATCHED_IMPEDANCE)
    solimp = [MATCHED_IMPEDANCE, MATCHED_IMPEDANCE, *DEFAULT_SOLIMP[2:]]
    return dataclasses.replace(
        scenario, plant=PlantConfig(engine='mujoco', mujoco={'solref': list(solref), 'solimp': solimp})
    )


def force_axis_spectral_radius(scenario: Scenario, stiffness: float, damping: float) -> float | None:
    """Spectral radius of the sampled force loop (the stability tool, docs/stability.md) on a spring-damper
    contact (K_eq, B_eq), with the scenario's K_fp, K_fd and W_nn at its tuning point; None without a force axis."""
    from arm_sim.model import ArmModel
    from hybrid_follower.controller_params import tuning_point

    control = scenario.follower.control
    axes = np.flatnonzero(control.effective_selection_force)
    if len(axes) != 1 or axes[0] > 2:
        return None
    n = int(axes[0])
    point = tuning_point(ArmModel(scenario.robot), scenario, np.asarray(scenario.leader.initial_guess, dtype=float), n)
    matrix = force_axis_discrete_matrix(
        point['w'],
        float(control.gains.K_fp[n]),
        float(control.gains.K_fd[n]),
        stiffness,
        damping,
        scenario.control_period,
    )
    return spectral_radius(matrix)


def run_variants(names: tuple[str, ...], duration: float | None) -> list[dict[str, Any]]:
    """Metrics (plus K_eq, B_eq) of every scenario on every variant."""
    rows = []
    for name in names:
        base = load_scenario(name)
        if duration is not None:
            base = base.with_duration(duration)
        for label in VARIANTS:
            scenario = variant(base, label)
            t0 = time.perf_counter()
            sim = HeadlessSimulation(scenario)
            try:
                ts = sim.run()
                metrics = compute_metrics(ts, scenario, mode='headless', wall_time_s=time.perf_counter() - t0)
            except ArithmeticError as exc:  # a diverged plant is a result here, not an error
                metrics = {'scenario': name, 'diverged': str(exc)}
            plant = sim.follower_plant
            equivalent = getattr(plant, 'contact_equivalent', lambda: None)()
            predicted = equivalent is None and hasattr(plant, 'predicted_contact_equivalent')
            if predicted:  # out of contact at the end: MuJoCo's contact law at depth (the stiffest K_eq)
                equivalent = plant.predicted_contact_equivalent()  # type: ignore[attr-defined]
            rows.append(
                {
                    'scenario': name,
                    'variant': label,
                    **metrics,
                    'K_eq': None if equivalent is None else equivalent.stiffness,
                    'B_eq': None if equivalent is None else equivalent.damping,
                    'spectral_radius': None
                    if equivalent is None
                    else force_axis_spectral_radius(base, equivalent.stiffness, equivalent.damping),
                    'K_eq_predicted': predicted,
                    'k_loc_builtin': repulsive_local_stiffness(base) if base.wall.model == 'repulsive' else None,
                }
            )
    return rows


def _fmt(value: Any, spec: str) -> str:
    return '-' if value is None else format(value, spec)


def markdown(rows: list[dict[str, Any]]) -> str:
    """The report section (table and reading)."""
    lines = [
        '# The chapter-5 scenarios on MuJoCo beside the builtin plant',
        '',
        '`python -m hybrid_analysis.engine_report` (headless; the module docstring says what each variant is).',
        'Figures of merit as in `report/index.md`; K_eq, B_eq: MuJoCo contact at the end of the run; k_loc: the',
        "repulsive field's local stiffness at F_d(0), what the thesis's gains were made for. ρ: spectral radius of",
        'the sampled force loop on a spring-damper wall (K_eq, B_eq) from the stability tool (< 1: stable), where',
        "the run ended in contact (*: out of contact at the end, K_eq and B_eq predicted from MuJoCo's contact law",
        'at depth).',
        '',
        '| scenario | plant | RMS pos. error [mm] | force RMS error [N] | peak F [N] | final F [N] | F_d end [N] '
        '| K_eq [N/m] | B_eq [N s/m] | ρ (stability tool) |',
        '|---|---|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        if 'diverged' in r:
            lines.append(f'| {r["scenario"]} | {r["variant"]} | diverged: {r["diverged"]} | | | | | | | |')
            continue
        pos = None if r['rms_position_error_m'] is None else 1e3 * r['rms_position_error_m']
        lines.append(
            f'| {r["scenario"]} | {r["variant"]} | {_fmt(pos, ".3f")} | {_fmt(r["force_error_rms_N"], ".3f")} '
            f'| {_fmt(r["peak_force_N"], ".1f")} | {_fmt(r["final_force_N"], ".2f")} '
            f'| {_fmt(r["final_desired_force_N"], ".1f")} '
            f'| {_fmt(r["K_eq"], ".4g")}{"*" if r["K_eq_predicted"] else ""} '
            f'| {_fmt(r["B_eq"], ".4g")} '
            f'| {_fmt(r["spectral_radius"], ".3f")} |'
        )
    lines += [
        '',
        '## What reproduces and what differs',
        '',
        '* Free-space dynamics reproduce to round-off: MuJoCo and pinocchio agree on M, C q̇ + g and the forward',
        '  dynamics of the exported thesis arm to ~1e-15 relative (`test/test_mujoco_model.py`), so the position',
        '  scenarios without contact (`circle_zero_force`, `position_wall_closer`) give the same errors on all plants.',
        "* With MuJoCo's default contact the force scenarios do not reproduce: the follower bounces off the wall",
        '  (hundreds of newtons at impact, no force at the end). Its soft constraint passes most (impedance',
        '  d = 0.9-0.95) of the applied push straight into the contact force and is ~100x stiffer than the',
        "  repulsive field (K_eq above); the thesis's gains hold k_loc < ~5000 N/m only (docs/stability.md), and",
        '  the stability tool on the (K_eq, B_eq) MuJoCo reports gives ρ > 1 where it is in contact.',
        '* With the contact matched (K_eq = k_loc of the field at F_d(0), low impedance d = 0.02, light damping),',
        '  every force scenario reproduces: the final force equals F_d and the force and position errors are',
        "  those of the builtin plant. The impact peak is lower because MuJoCo's wall acts only from the plane,",
        '  whereas the repulsive field already pushes 5 cm before it: the equilibrium also sits on the plane',
        '  (penetration F/K_eq) instead of ~37 mm in front of it.',
        '* `position_wall_farther` (pure position control into the wall) depends on the wall model by',
        '  construction: the final force is the wall stiffness times the commanded penetration.',
    ]
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--out', type=Path, default=Path('report') / 'engines', help='folder for engines.md')
    parser.add_argument('--duration', type=float, help="simulated seconds per run (default: each scenario's)")
    parser.add_argument('--scenario', action='append', help='only these scenarios (default: the ten)')
    args = parser.parse_args(argv)
    rows = run_variants(tuple(args.scenario or THESIS_SCENARIOS), args.duration)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'engines.md').write_text(markdown(rows))
    import json

    (args.out / 'engines.json').write_text(json.dumps(rows, indent=1, default=float) + '\n')
    print(f'wrote {args.out / "engines.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
