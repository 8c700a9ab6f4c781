"""compute() µs of hybrid_robust (all switches on / off) vs HybridController, side by side on one state.

Run: ``python scripts/robust_law_bench.py`` (best of 3 x 3000 calls).
"""

import copy
import time

import numpy as np
from arm_sim.model import ArmModel
from hybrid_bringup.scenario import load_scenario, scenario_from_dict
from hybrid_follower.controllers import make_controller
from hybrid_follower.hybrid import LeaderMotion
from hybrid_follower.robust_law import SWITCHES


def law(controller: str, params: dict | None = None):
    src = copy.deepcopy(load_scenario('circle_step').source)
    src['follower']['controller'] = controller
    if params is not None:
        src['follower']['controller_params'] = params
    sc = scenario_from_dict(src, 'circle_step')
    return make_controller(ArmModel(sc.robot), sc)


q = np.array([3.14, -2.74, 0.91, 3.14, 2.89, -1.57])
qd = np.full(6, 0.05)
leader = LeaderMotion(np.array([0.0, 0.8, 1.0, 0.0, 0.0, -np.pi]), np.zeros(6), np.zeros(6))
w = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
fd = np.array([0, 10.0, 0, 0, 0, 0])


def us(c, n: int = 3000) -> float:
    for _ in range(200):
        c.compute(q, qd, leader, w, fd, 'sensor')
    best = 1e9
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(n):
            c.compute(q, qd, leader, w, fd, 'sensor')
        best = min(best, (time.perf_counter() - t) / n * 1e6)
    return best


def main() -> None:
    laws = [
        ('hybrid_thesis', law('hybrid_thesis')),
        ('hybrid_robust all off', law('hybrid_robust', {s: False for s in SWITCHES})),
        ('hybrid_robust all on', law('hybrid_robust')),
    ]
    for name, c in laws:
        print(f'{name:24s} {us(c):6.1f} us')


if __name__ == '__main__':
    main()
