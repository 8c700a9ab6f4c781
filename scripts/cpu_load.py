#!/usr/bin/env python3
"""CPU load generator: keeps N cores busy (default: all of them) until stopped or for ``--seconds``.

  python scripts/cpu_load.py                 # every core, until Ctrl-C / SIGTERM
  python scripts/cpu_load.py --cores 1 --seconds 60

One busy-looping worker process per core at normal priority (``--nice`` to lower it), so the processes
under test compete with it as they would with any other load on the machine. Used by
``scripts/loaded_suite.py``. SIGINT/SIGTERM stop every worker (by its PID) and exit 0; a worker also
stops when this process dies (``PR_SET_PDEATHSIG``), so none is left spinning.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import signal
import sys
import time
from multiprocessing import Process

PR_SET_PDEATHSIG = 1


def _spin(nice: int) -> None:
    """A worker: burn one core until killed."""
    if sys.platform.startswith('linux'):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            pass
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if nice:
        os.nice(nice)
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--cores', type=int, default=os.cpu_count() or 1, help='busy workers (default: every core)')
    p.add_argument('--seconds', type=float, default=0.0, help='stop after this long (default 0: until stopped)')
    p.add_argument('--nice', type=int, default=0, help='niceness of the workers (default 0: normal priority)')
    args = p.parse_args(argv)
    if args.cores < 1 or args.seconds < 0:
        p.error('--cores must be >= 1 and --seconds >= 0')
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    workers = [Process(target=_spin, args=(args.nice,), daemon=True) for _ in range(args.cores)]
    for w in workers:
        w.start()
    print(f'cpu_load: {args.cores} busy workers (pids {[w.pid for w in workers]})', flush=True)
    end = time.monotonic() + args.seconds if args.seconds else None
    try:
        while not stop and (end is None or time.monotonic() < end):
            time.sleep(0.1)
    finally:
        for w in workers:
            if w.pid is not None and w.is_alive():
                os.kill(w.pid, signal.SIGKILL)
        for w in workers:
            w.join(timeout=5)
    return 0


if __name__ == '__main__':
    sys.exit(main())
