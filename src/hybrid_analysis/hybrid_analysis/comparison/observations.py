"""The report's section "Thesis observations we do not reproduce" (issue 14, item 5): each with the figure
measured from this matrix's runs (never a copied number) and the reason; where a faithful variant exists it
is a case of the matrix and its figure is given beside."""

from __future__ import annotations

from typing import Any

from hybrid_bringup.scenario import load_scenario

from hybrid_analysis.comparison.cases import Case

Records = dict[tuple[str, str], dict[str, Any]]


def _m(by: Records, case: str, law: str, key: str) -> float | None:
    v = ((by.get((case, law)) or {}).get('metrics') or {}).get(key)
    return None if v is None else float(v)


def _f(v: float | None, fmt: str, scale: float = 1.0) -> str:
    return 'not run' if v is None else format(v * scale, fmt)


def _approach(w: float) -> tuple[float, float]:
    """(approach speed bound w K_fp F_d / K_fd of thesis 4.45 [m/s], distance from X(0) to the field's edge [m])
    for const_step at its first F_d."""
    sc = load_scenario('const_step')
    gains = sc.follower.control.gains
    n = 1
    f_d = float(sc.follower.force_reference.wrench(0.0)[n])
    speed = w * float(gains.K_fp[n]) * f_d / float(gains.K_fd[n])
    distance = float(sc.wall.offset - sc.wall.rho0 - sc.initial_pose[n])
    return speed, distance


def observations(cases: list[Case], by: Records, w: float) -> list[str]:
    """Report lines (empty when none of the cases it needs ran)."""
    names = {c.name for c in cases}
    if not {'const_step', 'circle_step'} & names:
        return []
    speed, distance = _approach(w)
    t_const = _m(by, 'const_step', 'hybrid_thesis', 'first_contact_time_s')
    t_circle = _m(by, 'circle_step', 'hybrid_thesis', 'first_contact_time_s')
    rms = _m(by, 'circle_step', 'hybrid_thesis', 'normal_force_rms_error_N')
    plus, minus = (_m(by, f'mass_{s}10', 'hybrid_thesis', 'normal_force_rms_error_N') for s in ('plus', 'minus'))
    drift = _m(by, 'circle_zero_force', 'hybrid_thesis', 'normal_position_range_m')
    zero_peak = _m(by, 'circle_zero_force', 'hybrid_thesis', 'peak_force_N')
    rep_peak = _m(by, 'position_farther_repulsive', 'position', 'peak_force_N')
    rep_contact = _m(by, 'position_farther_repulsive', 'position', 'contact_fraction_after_first_contact')
    rep_metrics = (by.get(('position_farther_repulsive', 'position')) or {}).get('metrics') or {}
    if rep_metrics.get('finite') is False:  # run, but it diverged: say so rather than "not run"
        rep_result = f'the run diverged ({rep_metrics.get("unstable_reason") or "non-finite state"})'
    else:
        rep_result = (
            f'peak {_f(rep_peak, ".3g")} N, in contact {_f(rep_contact, ".0%")} of the time after first contact'
        )
    return [
        '## Thesis observations we do not reproduce',
        '',
        '| thesis | here (hybrid_thesis unless named) | reason |',
        '|---|---|---|',
        f'| first contact ≈ 2 s (Fig. 5.3, 5.6) | {_f(t_const, ".2f")} s const_step, {_f(t_circle, ".2f")} s '
        f'circle_step | the law approaches under force control at ≤ w K_fp F_d / K_fd = {speed:.2f} m/s '
        f"(4.45, w = {w:.4f} 1/kg at the tuning pose); X(0) lies {distance * 1e3:.0f} mm from the field's edge, "
        f'{distance / speed:.2f} s at that speed. No parameter of the published law and Table A.3 gains gives 2 s; '
        'the thesis does not state what slowed its approach |',
        f'| circle: the force "does not quite reach" F_d (Fig. 5.7) | RMS error {_f(rms, ".2g")} N on circle_step | '
        "plant and controller share an exact model and the leader's acceleration is measured, so 4.32 has no "
        'steady-state error on the frictionless field. Faithful variant: a wrong controller model '
        f'(masses +10 % / −10 %) leaves {_f(plus, ".2g")} / {_f(minus, ".2g")} N, the size of a visible shortfall |',
        f'| F_d = 0: y "drifts away" (Fig. 5.9, 5.10) | y range {_f(drift, ".3g", 1e3)} mm after 5 s on '
        f'circle_zero_force (peak |F| {_f(zero_peak, ".3g")} N) | with F_d = 0 the normal axis is '
        'ÿ = −K_fd ẏ (4.32, F = 0 in free space): only a disturbance along y moves it, and the exact model leaves '
        'none. A drift needs a model or integration error the thesis does not describe |',
        '| position scenarios against the repulsive field (Fig. 5.12, 5.13) | the scenarios use a spring–damper '
        f'wall; faithful variant (position_wall_farther on the field, `position`): {rep_result} | the field '
        'reaches ρ0 = 50 mm in '
        'front of the wall, so a reference 0.5 % (4 mm) short of the wall still sits deep in it and presses: the '
        'thesis\'s "never achieved contact" needs a contact that starts at the surface |',
        '',
    ]
