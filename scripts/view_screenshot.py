#!/usr/bin/env python3
"""Screenshot of the browser view (meshcat) with the arms drawn, taken by a headless Chromium; no ROS.

  python scripts/view_screenshot.py                       # circle_step at t = 6 s -> docs/view.png
  python scripts/view_screenshot.py --scenario robots/ur5_table_circle --time 4 --out /tmp/ur5.png

The scenario runs headless (the in-process loop, hybrid_bringup.headless) up to --time; its last state
is set directly in the view (both arms, the wall, the force arrow, the leader's path of the run so far),
served by a meshcat server on 127.0.0.1, and Debian's Chromium (apt-get install chromium) takes the
picture of the live page (hybrid_bringup.screenshot). Exit status 1 if the follower arm is not visible
in the middle of the picture (fewer than --min-pixels of its colour). About 15 s on a 2-core machine:
test/test_viewer.py runs it (and skips when there is no Chromium).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hybrid_bringup.headless import HeadlessSimulation
from hybrid_bringup.meshcat_server import MeshcatServer
from hybrid_bringup.scenario import load_scenario
from hybrid_bringup.scene import Scene
from hybrid_bringup.screenshot import arm_pixels, take_screenshot
from hybrid_bringup.viewer import SceneView

ROOT = Path(__file__).resolve().parents[1]
MIN_PIXELS = 500
"""Follower-coloured pixels the middle of the picture must have (the circle_step arm gives several thousand)."""


def simulated_scene(scenario_name: str, t_end: float) -> tuple[Scene, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The scene after ``t_end`` s of the headless loop: (scene with the leader's path, positions, sensor readings)."""
    scenario = load_scenario(scenario_name)
    sim = HeadlessSimulation(scenario)
    steps = max(1, int(round(t_end / scenario.control_period)))
    rows = sim.run(steps)
    scene = Scene.from_world(scenario, ['follower'])
    first = sim.columns.index('ql1')
    for row in rows:
        scene.add_leader_state(row[first : first + sim.leader_model.n_joints])
    fp = sim.follower_plant
    if hasattr(fp, 'sensor_wrench'):  # the MuJoCo plant's own F/T sensor
        reading = sim.sensor.condition(fp.sensor_wrench())
    else:
        reading = sim.sensor.measure(fp.q, fp.qd)
    return scene, {'leader': sim.leader_plant.q.copy(), 'follower': fp.q.copy()}, {'follower': reading}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--scenario', default='circle_step', help='scenario name or file (default circle_step)')
    p.add_argument('--time', type=float, default=6.0, help='simulated time of the picture [s] (default 6)')
    p.add_argument('--out', type=Path, default=ROOT / 'docs' / 'view.png', help='PNG file (default docs/view.png)')
    p.add_argument('--size', default='800x600', help='window size WxH (default 800x600)')
    p.add_argument('--chromium', default=None, help='Chromium binary (default /usr/bin/chromium or on PATH)')
    p.add_argument('--min-pixels', type=int, default=MIN_PIXELS, help=f'default {MIN_PIXELS}')
    args = p.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split('x'))
    t0 = time.monotonic()
    scene, positions, readings = simulated_scene(args.scenario, args.time)
    with tempfile.TemporaryDirectory(prefix='hybrid_view_') as tmp, MeshcatServer(Path(tmp) / 'meshcat.log') as server:
        view = SceneView(scene, server.zmq_url)
        view.show(positions, scene.frame(positions, readings))
        take_screenshot(server.web_url, args.out, (width, height), args.chromium)
    drawn, looked_at = arm_pixels(args.out)
    print(
        f'{args.out}: {args.scenario} at t = {args.time:g} s, {drawn} of {looked_at} middle pixels are the '
        f'follower arm ({time.monotonic() - t0:.1f} s)'
    )
    if drawn < args.min_pixels:
        print(f'error: the arm is not drawn (fewer than {args.min_pixels} pixels of its colour)', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
