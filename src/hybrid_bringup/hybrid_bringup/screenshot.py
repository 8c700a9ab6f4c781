"""A headless Chromium screenshot of the browser view, and the check that the arm is drawn in it.

Chromium is Debian's (``apt-get install chromium``: ``/usr/bin/chromium``), run headless with software
WebGL (SwiftShader, ``--enable-unsafe-swiftshader``: Chromium no longer falls back to it silently) and
everything that would reach the network switched off. ``--virtual-time-budget`` lets the page run until
the meshcat scene has arrived over its WebSocket before the picture is taken; a budget of 2 s was seen
to hang once while the 1.2 MB viewer script loaded, 8 s never did, and a hung attempt is killed and
retried (:func:`take_screenshot`).

The check (:func:`arm_pixels`): the number of pixels in the middle of the picture whose colour is the
follower's (hue within :data:`HUE_TOLERANCE` of :data:`~hybrid_bringup.scene.FOLLOWER_COLOR`, saturated
and not dark). Nothing else in the scene has that hue: meshcat's background is a blue gradient, its grid
grey, the wall grey, the leader blue, the force red.
"""

from __future__ import annotations

import colorsys
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from hybrid_bringup.scene import FOLLOWER_COLOR

CHROMIUM = '/usr/bin/chromium'
"""Debian's Chromium (package ``chromium``)."""
CHROMIUM_FLAGS: tuple[str, ...] = (
    '--headless',
    '--no-sandbox',
    '--disable-gpu',
    '--enable-unsafe-swiftshader',
    '--disable-quic',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--hide-scrollbars',
)
"""Headless, software WebGL, nothing sent anywhere but the page's own host."""
VIRTUAL_TIME_BUDGET_MS = 8000
"""Virtual time the page runs before the screenshot (see the module docstring)."""
ATTEMPT_TIMEOUT_S = 60.0
"""Wall-clock limit of one Chromium attempt; a hung one is killed."""
ATTEMPTS = 2
"""Chromium attempts before :func:`take_screenshot` gives up."""
HUE_TOLERANCE = 15.0 / 360.0
"""How far from the follower's hue a pixel may be and still count as the arm (15 degrees)."""
MIN_SATURATION, MIN_VALUE = 0.5, 0.25
"""An arm pixel is saturated and not dark (HSV, 0..1)."""
MIDDLE = 0.6
"""The part of the picture (centred, this fraction of width and height) that :func:`arm_pixels` looks at."""


def find_chromium() -> str | None:
    """Debian's Chromium, or any ``chromium`` on PATH; None if there is none."""
    if Path(CHROMIUM).is_file():
        return CHROMIUM
    return shutil.which('chromium') or shutil.which('chromium-browser')


def take_screenshot(url: str, png: Path, size: tuple[int, int] = (800, 600), chromium: str | None = None) -> Path:
    """Screenshot of ``url`` into ``png``; RuntimeError if Chromium is missing or every attempt failed."""
    browser = chromium or find_chromium()
    if browser is None:
        raise RuntimeError('no chromium found (Debian: apt-get install chromium)')
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    failures = []
    for _ in range(ATTEMPTS):
        png.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory(prefix='hybrid_chromium_') as profile:
            argv = [
                browser,
                *CHROMIUM_FLAGS,
                f'--user-data-dir={profile}',
                f'--virtual-time-budget={VIRTUAL_TIME_BUDGET_MS}',
                f'--window-size={size[0]},{size[1]}',
                f'--screenshot={png}',
                url,
            ]
            try:
                result = subprocess.run(
                    argv, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=ATTEMPT_TIMEOUT_S
                )
            except subprocess.TimeoutExpired:
                failures.append(f'timed out after {ATTEMPT_TIMEOUT_S:.0f} s')
                continue
        if result.returncode == 0 and png.is_file() and png.stat().st_size > 0:
            return png
        tail = ' | '.join(result.stderr.strip().splitlines()[-3:])
        failures.append(f'status {result.returncode}: {tail}')
    raise RuntimeError(f'chromium could not take the screenshot of {url}: {"; ".join(failures)}')


def arm_pixels(png: Path, rgba: tuple[float, ...] = FOLLOWER_COLOR) -> tuple[int, int]:
    """(pixels of the arm's colour in the middle of ``png``, pixels looked at); see the module docstring."""
    from PIL import Image

    with Image.open(png) as image:
        hsv = np.asarray(image.convert('RGB').convert('HSV'), dtype=float) / 255.0
    h, w = hsv.shape[:2]
    top, left = int(h * (1 - MIDDLE) / 2), int(w * (1 - MIDDLE) / 2)
    middle = hsv[top : h - top, left : w - left]
    hue = colorsys.rgb_to_hsv(*rgba[:3])[0]
    distance = np.abs(middle[..., 0] - hue)
    distance = np.minimum(distance, 1.0 - distance)  # hue is circular
    arm = (distance <= HUE_TOLERANCE) & (middle[..., 1] >= MIN_SATURATION) & (middle[..., 2] >= MIN_VALUE)
    return int(arm.sum()), int(arm.size)
