#!/usr/bin/env python3
"""Write the table of every node's parameters, generated from their declarations (``docs/parameters.md``).

  python scripts/param_table.py            # rewrite docs/parameters.md
  python scripts/param_table.py --check    # exit 1 if docs/parameters.md is out of date
  python scripts/param_table.py --out -    # print it

Each node is constructed in-process (``hybrid_bringup.parameter_table``): ROS traffic stays on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``); set ``ROS_DOMAIN_ID`` to keep it apart from a running graph.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from hybrid_bringup.parameter_table import render  # after the discovery range is set

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / 'docs' / 'parameters.md'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default=str(DEFAULT_OUT), help="output file ('-': standard output)")
    parser.add_argument('--check', action='store_true', help='exit 1 if the output file is not the generated table')
    args = parser.parse_args(argv)
    text = render()
    if args.out == '-':
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    if args.check:
        current = out.read_text() if out.exists() else ''
        if current != text:
            print(f'{out} is out of date: run python scripts/param_table.py', file=sys.stderr)
            return 1
        return 0
    out.write_text(text)
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
