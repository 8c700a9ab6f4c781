#!/usr/bin/env python3
"""Machine-stall probe: how long this machine stopped running a process that asked to run.

  python scripts/stall_probe.py SECONDS OUT.json [--rt-priority N] [--threshold-ms 2]

A minimal loop (no ROS, no numpy) sleeps 1 ms at a time on CLOCK_MONOTONIC and records every wake-up
that came more than ``--threshold-ms`` late as ``[start_s, length_s]`` (monotonic seconds, the
clock the nodes' loop timing uses). Run beside a realtime graph at the nodes' SCHED_FIFO priority,
it tells machine-wide stalls (the hypervisor or kernel stopped everyone, probe included) from the
graph's own missed cycles. Stops after SECONDS or on SIGINT/SIGTERM and writes OUT.json.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('seconds', type=float)
    p.add_argument('out', type=Path)
    p.add_argument('--rt-priority', type=int, default=0, help='SCHED_FIFO priority (0 = normal scheduling)')
    p.add_argument('--threshold-ms', type=float, default=2.0, help='record wake-ups later than this [ms]')
    args = p.parse_args(argv)
    if args.rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (PermissionError, OSError) as exc:
            print(f'stall_probe: no SCHED_FIFO ({exc}); normal scheduling', file=sys.stderr)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    threshold = args.threshold_ms * 1e-3
    stalls: list[list[float]] = []
    start = last = time.monotonic()
    while not stop and last - start < args.seconds:
        time.sleep(0.001)
        now = time.monotonic()
        if now - last > 0.001 + threshold:
            stalls.append([last, now - last])
        last = now
    args.out.write_text(json.dumps({'seconds': last - start, 'threshold_s': threshold, 'stalls': stalls}) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
