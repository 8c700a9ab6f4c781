"""The complete 100 Hz loop in one process, no ROS: the reference the node graph must reproduce.

One control step k (t_k = k T):
  1. measure: leader q_l, q̇_l and q̈_l (the acceleration under the torque being applied),
     follower q, q̇ and the wrist sensor's wrench (sensor frame);
  2. leader controller: τ_l from its state and X_d(t_k);
  3. follower controller: τ from the leader's measured motion, its own state, the wrench, F_d(t_k)
     (a controller with ``observe_wrench_age`` is first told the reading's age, ``sensor.delay_steps`` T);
  4. both plants integrate [t_k, t_k + T] with the torques held.
The graph nodes run exactly these functions in the same order (lockstep), which is what makes
the two bit-comparable.
"""

from __future__ import annotations

import numpy as np
from arm_sim.contact import Wall
from arm_sim.model import ArmModel
from arm_sim.payload import payload_model
from arm_sim.plant import make_plant, saturate
from arm_sim.task_space import BaseFrameTrajectory
from arm_sim.world import InitialStates, initial_states
from hybrid_follower.controllers import make_controller
from hybrid_follower.hybrid import LeaderObserver
from hybrid_leader.tracking import TrackingController
from wall_sensor.sensor import ForceTorqueSensor

from hybrid_bringup.scenario import Scenario

__all__ = [
    'TIMESERIES_COLUMNS',
    'HeadlessSimulation',
    'InitialStates',
    'initial_states',
    'saturate',
    'timeseries_columns',
]


def timeseries_columns(n_joints: int = 6, n_leader_joints: int | None = None) -> tuple[str, ...]:
    """The time-series columns (DESIGN section 10) for arms of ``n_joints`` (follower) and ``n_leader_joints``."""
    n, nl = n_joints, n_joints if n_leader_joints is None else n_leader_joints
    return (
        ('t',)
        + tuple(f'q{i}' for i in range(1, n + 1))
        + tuple(f'qd{i}' for i in range(1, n + 1))
        + tuple(f'tau{i}' for i in range(1, n + 1))
        + ('x', 'y', 'z', 'phi', 'theta', 'psi')
        + tuple(f'ql{i}' for i in range(1, nl + 1))
        + tuple(f'qdl{i}' for i in range(1, nl + 1))
        + tuple(f'qddl{i}' for i in range(1, nl + 1))
        + ('xl', 'yl', 'zl', 'phil', 'thetal', 'psil')
        + ('fx', 'fy', 'fz', 'mx', 'my', 'mz')
        + ('fdx', 'fdy', 'fdz', 'mdx', 'mdy', 'mdz')
    )


TIMESERIES_COLUMNS: tuple[str, ...] = timeseries_columns(6)
"""The columns of the thesis arm's runs (6 joints, leader and follower)."""


class HeadlessSimulation:
    """Leader plant + leader controller, follower plant + wall + sensor + hybrid controller."""

    def __init__(
        self, scenario: Scenario, *, controller_model: ArmModel | None = None, leader_acceleration: str = 'measured'
    ) -> None:
        """``controller_model``: the follower controller's own model when it differs from the plant's
        (model-mismatch studies; default: the plant's arm without ``sensor.tool``, which only the follower
        plant carries, :attr:`plant_model`). ``leader_acceleration``: 'measured' (q̈_l under
        the applied torque, default) or 'estimated' (backward difference (q̇_l,k - q̇_l,k-1) / T, zero at
        k = 0, as the follower node's option of the same name)."""
        if leader_acceleration not in ('measured', 'estimated'):
            raise ValueError(f"leader_acceleration: expected 'measured' or 'estimated', got {leader_acceleration!r}")
        self.leader_acceleration = leader_acceleration
        self.scenario = scenario
        self.model = ArmModel(scenario.robot)
        same_arm = scenario.leader_robot is scenario.robot
        self.leader_model = self.model if same_arm else ArmModel(scenario.leader_robot)
        init = initial_states(self.model, scenario, self.leader_model)
        wall = Wall(scenario.wall)
        self.leader_plant = make_plant(self.leader_model, init.leader_q, init.leader_qd, None, scenario.plant)
        self.plant_model = payload_model(self.model, scenario.sensor.tool)  # self.model without a tool
        self.follower_plant = make_plant(self.plant_model, init.follower_q, None, scenario.wall, scenario.plant)
        self.leader_controller = TrackingController(
            self.leader_model,
            BaseFrameTrajectory(scenario.leader.trajectory, scenario.leader.transform),
            scenario.leader.gains,
        )
        self.sensor = ForceTorqueSensor(self.model, wall, scenario.sensor, scenario.control_period)
        self.observer = LeaderObserver(
            self.leader_model, scenario.leader.transform, scenario.follower.control.min_cos_theta
        )
        self.controller = make_controller(controller_model or self.model, scenario, period=scenario.control_period)
        self._observe_wrench_age = getattr(self.controller, 'observe_wrench_age', None)
        self.limits = scenario.robot.torque_limits
        self.leader_limits = scenario.leader_robot.torque_limits
        self.columns = timeseries_columns(self.model.n_joints, self.leader_model.n_joints)
        self.saturated_steps = 0
        # The MuJoCo plant has its own F/T sensor; the builtin one is computed from the wall model.
        self._plant_sensor = hasattr(self.follower_plant, 'sensor_wrench')

    def run(self, steps: int | None = None) -> np.ndarray:
        """Simulate and return the time series (rows = control steps, columns = :attr:`columns`)."""
        sc = self.scenario
        n = sc.steps if steps is None else steps
        period = sc.control_period
        out = np.empty((n, len(self.columns)))
        lp, fp = self.leader_plant, self.follower_plant
        previous_qdl = None
        for k in range(n):
            t = k * period
            ql, qdl, qddl = lp.q.copy(), lp.qd.copy(), lp.measured_acceleration()
            if self.leader_acceleration == 'estimated':
                qddl = np.zeros_like(qdl) if previous_qdl is None else (qdl - previous_qdl) / period
                previous_qdl = qdl
            q, qd = fp.q.copy(), fp.qd.copy()
            if self._plant_sensor:
                wrench_sensor = self.sensor.condition(fp.sensor_wrench())  # type: ignore[attr-defined]
            else:
                wrench_sensor = self.sensor.measure(q, qd)
            tau_l, _ = saturate(self.leader_controller.compute(t, ql, qdl), self.leader_limits)
            leader = self.observer.motion(ql, qdl, qddl)
            f_d = sc.follower.force_reference.wrench(t)
            if self._observe_wrench_age is not None:
                self._observe_wrench_age(self.sensor.reading_age_s)
            result = self.controller.compute(q, qd, leader, wrench_sensor, f_d, wrench_frame='sensor')
            tau, clipped = saturate(result.torque, self.limits)
            self.saturated_steps += clipped
            out[k] = np.concatenate([[t], q, qd, tau, result.pose, ql, qdl, qddl, leader.pose, result.force, f_d])
            lp.step(tau_l, period)
            fp.step(tau, period)
        return out
