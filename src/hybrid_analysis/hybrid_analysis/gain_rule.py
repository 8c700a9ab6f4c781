"""Gains of the hybrid law for any arm, derived from the robot's inertia at its task pose (not tuned by trial).

The rule: every arm gets the *closed loop* of the thesis's Table A.3 on the default scenario.

* Position axes: with the inverse-dynamics feed-forward of 4.29 every arm obeys ë = -K_pd ė - K_pp e,
  whatever its inertia, so Table A.3's K_pp = 400 / 100, K_pd = 40 / 20 (ω_n = 20 / 10 rad/s, ζ = 1)
  carry over unchanged, and so do K_fd and the rotational K_fp.
* Force axis n (the surface normal): with F fed forward (4.29) the normal obeys
  ẍ_n = W_nn K_fp (F_d - F) - K_fd ẋ_n (4.32), a loop of bandwidth ω_f² = W_nn K_fp k0 on a contact of
  local stiffness k0, where W_nn = e_n^T J_a M^-1 J^T e_n (4.17) is the arm's inverse effective mass
  along the normal. K_fp = ω_f,thesis² / (W_nn k0) gives the thesis's bandwidth, ω_f,thesis² of the
  default scenario's tuning point (:func:`hybrid_follower.controller_params.tuning_rule`, 2797 s^-2).
  W_nn and k0 are taken at the robot scenario's own tuning point
  (:func:`hybrid_follower.controller_params.tuning_point`): its leader's start pose moved onto the
  surface to where the contact gives F_d(0), the arm at rest.

``python -m hybrid_analysis.gain_rule SCENARIO`` prints the derived gains; the robot scenarios state
them to :data:`SIGNIFICANT_DIGITS` digits and ``test/test_robots.py`` checks the files against the rule.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
from arm_sim.model import ArmModel
from hybrid_bringup.scenario import Scenario, load_scenario
from hybrid_common.config import ConfigError
from hybrid_follower.controller_params import tuning_inputs, tuning_point, tuning_rule

SIGNIFICANT_DIGITS = 4
"""Digits the scenario files state a derived K_fp to (:func:`rounded`)."""


def thesis_force_bandwidth() -> float:
    """ω_f² = W K_fp k0 of Table A.3 at the default scenario's tuning point [s^-2] (config/controllers.yaml)."""
    tune = tuning_inputs()
    scenario = load_scenario(str(tune['scenario']))
    guess = np.array(tune['contact_pose_guess'], dtype=float)
    return float(tuning_rule(ArmModel(scenario.robot), scenario, guess)['omega_f2'])


def rounded(value: float, digits: int = SIGNIFICANT_DIGITS) -> float:
    """``value`` to ``digits`` significant digits (how the scenario files state a derived gain)."""
    return float(f'{value:.{digits - 1}e}')


def derive_force_gain(scenario: Scenario, omega_f2: float | None = None) -> dict[str, Any]:
    """K_fp on the force axis of ``scenario`` for its follower arm (module docstring), with its inputs.

    The IK seed of the tuning point is the scenario's ``initial_guess``."""
    control = scenario.follower.control
    axes = np.flatnonzero(np.asarray(control.selection_force))
    if len(axes) != 1 or axes[0] > 2:
        raise ConfigError(f'{scenario.name}: the gain rule needs exactly one force-controlled translational axis')
    omega_f2 = thesis_force_bandwidth() if omega_f2 is None else omega_f2
    point = tuning_point(
        ArmModel(scenario.robot), scenario, np.asarray(scenario.initial_guess, dtype=float), int(axes[0])
    )
    k_fp = omega_f2 / (point['w'] * point['wall_stiffness'])
    return {**point, 'axis': int(axes[0]), 'omega_f2': omega_f2, 'K_fp': k_fp}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Derive the hybrid law's force gain of a robot scenario.")
    parser.add_argument('scenario', help='scenario name (e.g. robots/ur5_table_circle) or file')
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        out = derive_force_gain(scenario)
    except (ConfigError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    axis = 'xyz'[out['axis']]
    print(f'{scenario.name}: force axis {axis}, tuning point X_c = {np.round(out["contact_pose"], 6).tolist()}')
    print(
        f'  W_{axis}{axis} = {out["w"]:.6g} 1/kg (effective mass {1 / out["w"]:.4g} kg), '
        f'k0 = {out["wall_stiffness"]:.6g} N/m'
    )
    print(f'  thesis bandwidth omega_f^2 = {out["omega_f2"]:.6g} s^-2 -> K_fp[{axis}] = {out["K_fp"]:.6g}')
    print(f'  scenario file value ({SIGNIFICANT_DIGITS} significant digits): {rounded(out["K_fp"])}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
