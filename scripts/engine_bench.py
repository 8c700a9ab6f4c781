"""Plant engines and robots side by side: the cost of one control period of each plant, and headless speed.

Used by ``scripts/bench.py`` (``--no-engines`` skips it). Robots: the thesis arm (``circle_step``), the
UR5 (``robots/ur5_table_circle``) and the Panda (``robots/panda_table_circle``); engines: ``builtin`` (our
RK4 plant, 2 sub-steps) and ``mujoco`` (MuJoCo, ``plant.mujoco`` defaults: implicitfast at 1 ms, i.e.
10 physics steps per 10 ms period). The plant steps are timed interleaved (:func:`bench.interleaved_timing`)
from a settled in-contact state, so their ratios are measured side by side.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from arm_sim.plant import PlantConfig
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.scenario import Scenario, load_scenario

ENGINE_ROBOTS = {'thesis': 'circle_step', 'ur5': 'robots/ur5_table_circle', 'panda': 'robots/panda_table_circle'}
"""Robot label -> the scenario it is benchmarked in."""
ENGINES = ('builtin', 'mujoco')
SETTLE_S = 2.0
"""Simulated time before the plant step is timed: the follower is in contact and settled."""


def with_engine(scenario: Scenario, engine: str) -> Scenario:
    """``scenario`` on ``engine`` (MuJoCo with its ``plant.mujoco`` defaults)."""
    if engine == scenario.plant.engine:
        return scenario
    plant = PlantConfig(engine=engine, mujoco={} if engine == 'mujoco' else None)
    return dataclasses.replace(scenario, plant=plant)


def _plant_step(sim: HeadlessSimulation, period: float) -> Callable[[], None]:
    """One control period of the follower plant from its settled state (restored before every call)."""
    plant = sim.follower_plant
    q, qd, tau = plant.q.copy(), plant.qd.copy(), plant.tau.copy()
    data = getattr(plant, 'data', None)  # MuJoCo: the state lives in MjData
    if data is not None and hasattr(data, 'qpos'):
        saved = {name: getattr(data, name).copy() for name in ('qpos', 'qvel', 'qacc_warmstart')}
        start = data.time

        def step() -> None:
            for name, value in saved.items():
                getattr(data, name)[:] = value
            data.time = start
            plant.step(tau, period)

        return step

    def builtin_step() -> None:
        plant.q, plant.qd = q.copy(), qd.copy()
        plant.step(tau, period)

    return builtin_step


def bench_engines(duration: float, repeats: int, timing: Callable[..., dict[str, object]]) -> dict[str, object]:
    """Per robot and engine: µs per follower-plant control period and the headless real-time factor."""
    steps: dict[str, Callable[[], None]] = {}
    rtf: dict[str, float] = {}
    for robot, name in ENGINE_ROBOTS.items():
        for engine in ENGINES:
            scenario = with_engine(load_scenario(name), engine)
            settled = HeadlessSimulation(scenario.with_duration(SETTLE_S))
            settled.run()
            steps[f'{robot}_{engine}_plant_period_us'] = _plant_step(settled, scenario.control_period)
            t0 = time.perf_counter()
            HeadlessSimulation(scenario.with_duration(duration)).run()
            rtf[f'{robot}_{engine}'] = duration / (time.perf_counter() - t0)
    figures = timing(steps, repeats, base='thesis_builtin_plant_period_us')
    return {'engine_plant_steps': figures, 'engine_headless_rtf': rtf}


def print_engines(out: dict[str, object]) -> None:
    """The engine table of ``bench.py``'s output."""
    steps, rtf = out.get('engine_plant_steps'), out.get('engine_headless_rtf')
    if not isinstance(steps, dict) or not isinstance(rtf, dict):
        return
    head = f'{"plant per 10 ms period":24s} {"median us":>10s} {"p99 us":>10s}'
    print(f'{head} {"x thesis builtin":>17s} {"headless rtf":>13s}')
    for robot in ENGINE_ROBOTS:
        for engine in ENGINES:
            key = f'{robot}_{engine}_plant_period_us'
            ratio = 1.0 if engine == 'builtin' and robot == 'thesis' else steps[key[:-3] + '_ratio']
            print(
                f'{robot + " " + engine:24s} {steps[key]["median"]:10.1f} {steps[key]["p99"]:10.1f} '
                f'{ratio:17.2f} {rtf[f"{robot}_{engine}"]:13.2f}'
            )
