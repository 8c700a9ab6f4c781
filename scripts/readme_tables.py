#!/usr/bin/env python3
"""Regenerate the README's tables that come from runs (``make readme``), between their marker comments.

  python scripts/readme_tables.py                                   # from runs/all/summary.json, runs/bench.json
  python scripts/readme_tables.py --summary /tmp/all/summary.json   # the headless table from that run
  python scripts/readme_tables.py --check                           # exit 1 if README.md is out of date

Inputs: ``--summary``: summary.json of ``scripts/run_all.py --all --mode headless --out runs/all``
(the "Headless results" table); ``--bench``: runs/bench.json of ``make bench`` (the three Performance
tables). With neither option the default files are used, and one that does not exist is skipped (its
tables stay as they are); with either, only the given files, which must exist. Only the text between
``<!-- BEGIN generated: NAME -->`` and ``<!-- END generated: NAME -->`` changes (hybrid_analysis.readme_tables).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hybrid_analysis.readme_tables import load_inputs, update_readme

ROOT = Path(__file__).resolve().parents[1]


DEFAULT_SUMMARY = ROOT / 'runs' / 'all' / 'summary.json'
DEFAULT_BENCH = ROOT / 'runs' / 'bench.json'


def _given(path: Path | None, what: str) -> Path | None:
    if path is not None and not path.is_file():
        raise FileNotFoundError(f'{path}: no such file ({what})')
    return path


def _default(path: Path, what: str) -> Path | None:
    if path.is_file():
        return path
    print(f'note: no {path.relative_to(ROOT)} ({what}): its tables are left as they are', file=sys.stderr)
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--readme', type=Path, default=ROOT / 'README.md', help='the file to update (default README.md)')
    p.add_argument(
        '--summary',
        type=Path,
        default=None,
        help='summary.json of a headless --all run '
        '(default, when neither input is given: runs/all/summary.json if it exists)',
    )
    p.add_argument(
        '--bench',
        type=Path,
        default=None,
        help='bench.json of make bench (default, when neither input is given: runs/bench.json if it exists)',
    )
    p.add_argument('--check', action='store_true', help='change nothing; exit 1 if a table is out of date')
    args = p.parse_args(argv)
    try:
        if args.summary is None and args.bench is None:
            summary = _default(DEFAULT_SUMMARY, 'scripts/run_all.py --all --mode headless --out runs/all')
            bench = _default(DEFAULT_BENCH, 'make bench')
        else:
            summary, bench = _given(args.summary, 'summary'), _given(args.bench, 'bench')
        changed = update_readme(args.readme, load_inputs(summary, bench), check=args.check)
    except (OSError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    verb = 'out of date' if args.check else 'regenerated'
    print(f'{args.readme}: {verb}: {", ".join(changed)}' if changed else f'{args.readme}: tables up to date')
    return 1 if args.check and changed else 0


if __name__ == '__main__':
    sys.exit(main())
