#!/usr/bin/env python3
"""Compare the follower control laws (``--help``): the command line of :mod:`hybrid_analysis.comparison`.

Default folders are below this repository: ``runs/compare_cache/``, ``report/`` (``runs/compare-quick/``
with ``--quick``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')

from hybrid_analysis.comparison.cli import main

ROOT = Path(__file__).resolve().parents[1]

if __name__ == '__main__':
    sys.exit(main(root=ROOT))
