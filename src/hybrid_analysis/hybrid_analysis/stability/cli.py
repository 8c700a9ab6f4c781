"""Command line of the stability tool (``python -m hybrid_analysis.stability``, console script ``stability``)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from hybrid_analysis.stability.boundaries import max_stable_stiffness
from hybrid_analysis.stability.mobility import mobility_along_trajectory, scenario_mobility
from hybrid_analysis.stability.model import DEFAULT_PERIOD, THESIS_KFD, THESIS_KFP
from hybrid_analysis.stability.operating_point import ForceAxisReport, analyse_force_axis
from hybrid_analysis.stability.region import plot_stability_region
from hybrid_analysis.stability.varying import relative_rate_bound, sampled_rate_bound
from hybrid_analysis.stability.wall import (
    DEFAULT_DAMPING,
    DEFAULT_ETA,
    DEFAULT_FORCE,
    DEFAULT_RHO0,
    DEFAULT_RHO_MIN,
    DEFAULT_STIFFNESS,
    ContactSpec,
)


def _fmt_poles(poles: Sequence[complex]) -> str:
    return ', '.join(f'{p.real:.4g}{p.imag:+.4g}j' for p in poles)


def format_report(r: ForceAxisReport) -> str:
    """The text report of one operating point: the loop, its poles, its limits, the impact estimates."""
    return '\n'.join([*_loop_lines(r), *_pole_lines(r), *_limit_lines(r), *_impact_lines(r)])


def _loop_lines(r: ForceAxisReport) -> list[str]:
    """The mobility, the gains, the contact model at its operating point and the sampling."""
    lines = [
        'Force axis of the hybrid controller (thesis 4.45) along the wall normal',
        f'  mobility w = e_n^T W e_n      : {r.w:.6g} 1/kg  ({r.w_source})',
        f'  gains                         : K_fp = {r.kfp:g}, K_fd = {r.kfd:g} 1/s',
    ]
    if r.contact == 'repulsive':
        lines.append(
            f'  contact                       : repulsive, linearised at F = {r.operating_force:g} N, '
            f'rho* = {-r.operating_penetration * 1e3:.4g} mm: k_loc = {r.stiffness:.6g} N/m, d = 0'
        )
    else:
        lines.append(
            f'  contact                       : spring_damper k = {r.stiffness:.6g} N/m, '
            f'd = {r.damping:g} N s/m (delta* = {r.operating_penetration * 1e3:.4g} mm at '
            f'{r.operating_force:g} N)'
        )
    lines.append(
        f'  sampling                      : T = {r.period:g} s, ZOH, force delay {r.delay_steps} step(s)'
        + (' (state delayed too)' if r.delay_state else '')
    )
    return lines


def _pole_lines(r: ForceAxisReport) -> list[str]:
    """The continuous and discrete poles, stability, settling times and the free-space approach speed."""
    return [
        f'continuous closed-loop poles    : {_fmt_poles(r.continuous_poles)}  '
        f'(s^2 + {r.kfd + r.w * r.kfp * r.damping:.6g} s + {r.w * r.kfp * r.stiffness:.6g})',
        f'  2% settling (continuous)      : {r.continuous_settling_time:.4g} s',
        f'discrete poles (exact ZOH)      : {_fmt_poles(r.discrete_poles)}',
        f'  equivalent ln(z)/T            : {_fmt_poles(r.equivalent_continuous_poles)}',
        f'  spectral radius               : {r.spectral_radius:.6f}',
        f'  stable                        : {"yes" if r.stable else "NO"}',
        f'  2% settling (discrete)        : {r.discrete_settling_time:.4g} s',
        f'free-space approach speed       : {r.approach_speed:.4g} m/s  (w K_fp F_d / K_fd, F_d = '
        f'{r.operating_force:g} N)',
    ]


def _limit_lines(r: ForceAxisReport) -> list[str]:
    """k_max per delay, its rule of thumb, the largest stable force (repulsive) and the gain margin."""
    lines = []
    for delay, kmax in r.k_max_by_delay.items():
        tag = ' <- this case' if delay == r.delay_steps else ''
        lines.append(
            f'largest stable stiffness k_max : {"none found" if kmax is None else f"{kmax:.6g} N/m"} '
            f'(delay {delay}, d = {r.damping:g}){tag}'
        )
    lines.append(
        f'  rule of thumb (delay 0)       : 2 (K_fd / (w (K_fp - 1)) + d) / T = {r.k_max_rule_of_thumb:.6g} N/m'
    )
    if r.contact == 'repulsive':
        fmax = r.max_stable_force
        lines.append(
            f'largest stable operating force : {"none found" if fmax is None else f"{fmax:.4g} N"} '
            f'(k_loc(F) = k_max, delay {r.delay_steps}, at this w)'
        )
    gm = r.gain_margin
    lines.append(
        f'gain margin on K_fp            : {"none found" if gm is None else f"{gm:.4g}"}'
        + ('' if gm is None else f'  (unstable above K_fp = {gm * r.kfp:.4g})')
    )
    return lines


def _impact_lines(r: ForceAxisReport) -> list[str]:
    """The impact estimates that apply (first sample after touch, peak of the reduced loop)."""
    lines = []
    if r.impact_first_sample_force is not None:
        lines.append(
            f'impact, first period after touch: {r.impact_first_sample_force:.4g} N max (arm inertia 1/w '
            f'at {r.approach_speed:.3g} m/s; ~ v0 (d + k T) = '
            f'{r.approach_speed * (r.damping + r.stiffness * r.period):.4g} N)'
        )
    if r.impact_peak_force_range is not None:
        lo, hi = r.impact_peak_force_range
        lines.append(
            f'impact peak, reduced 1-D loop   : {lo:.4g} .. {hi:.4g} N over the contact phase '
            f'(F_d = {r.operating_force:g} N)'
        )
    return lines


def _add_gain_and_wall_arguments(p: argparse.ArgumentParser) -> None:
    """K_fp, K_fd, the wall model and its parameters, the operating force."""
    p.add_argument(
        '--kfp', type=float, default=THESIS_KFP, help='force gain K_fp on the normal axis (default 10, Table A.3 y)'
    )
    p.add_argument(
        '--kfd', type=float, default=THESIS_KFD, help='force-axis damping K_fd [1/s] (default 40, Table A.3 y)'
    )
    p.add_argument(
        '--contact',
        choices=('spring_damper', 'repulsive'),
        default='spring_damper',
        help='wall model (default spring_damper)',
    )
    p.add_argument('--stiffness', type=float, default=DEFAULT_STIFFNESS, help='spring_damper k [N/m] (default 1e4)')
    p.add_argument('--damping', type=float, default=DEFAULT_DAMPING, help='spring_damper d [N s/m] (default 50)')
    p.add_argument('--eta', type=float, default=DEFAULT_ETA, help='repulsive eta [N m^3] (default 2e-3, as shipped)')
    p.add_argument(
        '--rho0', type=float, default=DEFAULT_RHO0, help='repulsive distance of influence [m] (default 0.05)'
    )
    p.add_argument(
        '--rho-min',
        type=float,
        default=DEFAULT_RHO_MIN,
        help='repulsive tangent-continuation distance [m] (default 1e-3)',
    )
    p.add_argument(
        '--force',
        type=float,
        default=DEFAULT_FORCE,
        help='operating force F_d [N]: linearisation point (repulsive), equilibrium penetration and '
        'approach speed (default 10)',
    )


def _add_mobility_and_sampling_arguments(p: argparse.ArgumentParser) -> None:
    """Where w comes from, the control period and the measurement delay."""
    p.add_argument(
        '--w',
        type=float,
        default=None,
        help='mobility w = e_y^T J_a M^-1 J^T e_y [1/kg]; default: computed from the model at '
        "--scenario's contact configuration",
    )
    p.add_argument(
        '--scenario',
        default='const_step',
        help='scenario whose contact configuration gives w when --w is not given: the IK of the '
        "leader's reference pose at t = 0, moved along the wall normal to the equilibrium at "
        '--force (default const_step)',
    )
    p.add_argument('--period', type=float, default=DEFAULT_PERIOD, help='control period T [s] (default 0.01)')
    p.add_argument(
        '--delay-steps',
        type=int,
        default=0,
        help='age of the force measurement in control periods (default 0; the graph may add 1)',
    )
    p.add_argument(
        '--delay-state',
        action='store_true',
        help='delay the velocity measurement by the same number of steps (default: only the force is delayed)',
    )


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    """The figure, the trajectory figures and the JSON switch."""
    p.add_argument(
        '--plot',
        metavar='FILE',
        default=None,
        help='write a PNG of the stable region over (K_fp, k), log axes, boundaries for delay 0 and '
        '1, the operating point marked',
    )
    p.add_argument(
        '--trajectory',
        action='store_true',
        help="also sample w along --scenario's leader reference (one circle period; IK at the contact "
        'equilibrium) and print its range, max |dw/dt|, max (dw/dt)/w and the slow-variation '
        'bounds of the continuous and sampled loops',
    )
    p.add_argument('--json', action='store_true', help='print the figures as one JSON object instead of text')


def build_parser() -> argparse.ArgumentParser:
    """The ``stability`` command line (``--help`` documents every option)."""
    p = argparse.ArgumentParser(
        prog='stability',
        description="Stability of the hybrid controller's force axis (thesis 4.45) on a wall:\n"
        '  continuous poles of s^2 + (K_fd + w K_fp d) s + w K_fp k; the exact zero-order-hold\n'
        '  sampled-data loop (contact force acting continuously, measured force fed forward and held,\n'
        '  optional force delay); spectral radius; free-space approach speed; the largest stable wall\n'
        '  stiffness k_max (bisection); the gain margin on K_fp; impact-force estimates.\n'
        'Theory and checks: docs/stability.md, test/test_stability.py.',
        epilog='Examples:\n  stability                                 # thesis gains, spring_damper k=1e4, '
        'w from const_step\n  stability --stiffness 1e5 --delay-steps 1\n'
        '  stability --contact repulsive --eta 1.4e-6 --force 10\n'
        '  stability --plot docs/img/stability_region.png --json',
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_gain_and_wall_arguments(p)
    _add_mobility_and_sampling_arguments(p)
    _add_output_arguments(p)
    return p


def _mobility(args: argparse.Namespace, contact: ContactSpec) -> tuple[float, str, np.ndarray | None]:
    """(w, where it came from, the contact configuration q or None when --w was given)."""
    if args.w is not None:
        return args.w, 'given by --w', None
    w, q, pose = scenario_mobility(args.scenario, contact, args.force)
    return w, f'model at {args.scenario} contact pose [{", ".join(f"{v:.4g}" for v in pose)}]', q


def _trajectory_figures(args: argparse.Namespace, contact: ContactSpec, report: ForceAxisReport) -> dict[str, Any]:
    """--trajectory: the range and rate of w along the leader reference and the slow-variation bounds."""
    tr = mobility_along_trajectory(args.scenario, contact=contact, operating_force=args.force)
    w_lo, w_hi = float(tr['w'].min()), float(tr['w'].max())
    return {
        'scenario': args.scenario,
        'duration_s': float(tr['t'][-1]),
        'w_min': w_lo,
        'w_max': w_hi,
        'max_abs_wdot': float(np.max(np.abs(tr['wdot']))),
        'max_relative_rate': float(np.max(tr['wdot'] / tr['w'])),
        'relative_rate_bound_continuous': relative_rate_bound(
            w_lo, w_hi, args.kfp, args.kfd, report.stiffness, report.damping
        ),
        'max_dw_per_step_observed': float(np.max(np.abs(tr['wdot']))) * args.period,
        'dw_per_step_bound_sampled': sampled_rate_bound(
            w_lo, w_hi, args.kfp, args.kfd, report.stiffness, report.damping, args.period, args.delay_steps
        ),
        'k_max_at_w_max': max_stable_stiffness(
            w_hi, args.kfp, args.kfd, report.damping, args.period, args.delay_steps, args.delay_state
        ),
    }


def _print_json(
    args: argparse.Namespace, report: ForceAxisReport, q: np.ndarray | None, trajectory: dict[str, Any] | None
) -> None:
    out = report.to_json()
    if q is not None:
        out['contact_configuration_q'] = [float(v) for v in q]
    if args.plot:
        out['plot'] = args.plot
    if trajectory is not None:
        out['trajectory'] = trajectory
    print(json.dumps(out, indent=2))


def _print_text(args: argparse.Namespace, report: ForceAxisReport, trajectory: dict[str, Any] | None) -> None:
    print(format_report(report))
    if trajectory is not None:
        tr = trajectory
        print(
            f'w along {tr["scenario"]} ({tr["duration_s"]:.3g} s)  : {tr["w_min"]:.5g} .. {tr["w_max"]:.5g} '
            f'1/kg, max |dw/dt| = {tr["max_abs_wdot"]:.3g}, max (dw/dt)/w = {tr["max_relative_rate"]:.3g} 1/s'
        )
        print(f'  continuous bound on (dw/dt)/w: {tr["relative_rate_bound_continuous"]:.4g} 1/s')
        print(
            f'  sampled bound on |dw| per step: {tr["dw_per_step_bound_sampled"]:.4g} '
            f'(observed {tr["max_dw_per_step_observed"]:.3g})'
        )
        km = tr['k_max_at_w_max']
        print(f'  k_max at w_max               : {"none found" if km is None else f"{km:.6g} N/m"}')
    if args.plot:
        print(f'stable-region plot written to {args.plot}')


def main(argv: list[str] | None = None) -> int:
    """Run the tool; 0 on success, 2 (with one line on stderr) for an invalid input."""
    args = build_parser().parse_args(argv)
    try:
        contact = ContactSpec(args.contact, args.stiffness, args.damping, args.eta, args.rho0, args.rho_min)
        w, source, q = _mobility(args, contact)
        report = analyse_force_axis(
            w, args.kfp, args.kfd, contact, args.force, args.period, args.delay_steps, args.delay_state, source
        )
        trajectory = _trajectory_figures(args, contact, report) if args.trajectory else None
        if args.plot:
            extra = [] if args.contact == 'repulsive' else [(args.kfp, 1e5, 'k = 1e5')]
            plot_stability_region(
                args.plot,
                w,
                args.kfd,
                report.damping,
                args.period,
                sorted({0, 1, args.delay_steps}),
                (args.kfp, report.stiffness),
                extra,
            )
    except ValueError as exc:  # includes ConfigError, UnreachablePoseError
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        _print_json(args, report, q, trajectory)
    else:
        _print_text(args, report, trajectory)
    return 0


if __name__ == '__main__':
    sys.exit(main())
