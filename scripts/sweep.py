#!/usr/bin/env python3
"""The simulated stability map of the force axis on a Dask cluster (``--help``): the command line of
:mod:`hybrid_analysis.sweep`. Default folders are below this repository: ``runs/sweep_cache/``, ``report/``
(``runs/sweep-quick/`` with ``--quick``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')

from hybrid_analysis.sweep.cli import main  # after the environment: the workers inherit it

ROOT = Path(__file__).resolve().parents[1]

if __name__ == '__main__':
    sys.exit(main(root=ROOT))
