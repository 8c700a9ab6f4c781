#!/usr/bin/env python3
"""Run the test suite N times back to back while a CPU load generator keeps every core busy.

  python scripts/loaded_suite.py                        # 10 runs of the whole suite
  python scripts/loaded_suite.py --runs 1 -- -k faults  # arguments after -- go to pytest

``scripts/cpu_load.py`` runs for the whole session (``--cores``, default every core; ``--no-load`` for an
idle comparison). Each run is ``python -m pytest -q -p no:cacheprovider --junitxml=<out>/run_<i>.xml`` with
the pass-through arguments (default ``test/``); its own ``ROS_DOMAIN_ID`` range is the tests' business
(``test/conftest.py``). Prints per run: passed, failed, errors, skipped, duration and the failing test ids
(and those that passed only on their rerun, ``@pytest.mark.flaky``), then a summary, and writes
``<out>/summary.json``. Exit status 0 only when no run had a failure or error.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CPU_LOAD = Path(__file__).resolve().parent / 'cpu_load.py'


@dataclass
class RunResult:
    """One pytest run: counts from its JUnit report, its duration, exit status and the failing test ids."""

    run: int
    passed: int = 0
    failed: int = 0
    errors: int = 0
    skipped: int = 0
    seconds: float = 0.0
    status: int = 0
    failing: list[str] = field(default_factory=list)
    rerun: list[str] = field(default_factory=list)  # passed only on a rerun (pytest-rerunfailures' flaky mark)

    @property
    def ok(self) -> bool:
        return self.status in (0, 5) and not self.failed and not self.errors  # 5: pytest collected nothing


def junit_result(path: Path, run: int) -> RunResult:
    """Counts and failing test ids (``file::name``) from a pytest JUnit XML report, one outcome per test: its
    last entry's. A test that pytest-rerunfailures ran again appears more than once (16.x writes one entry per
    attempt, the first without its failure; other versions a ``<rerun>`` child): it counts as rerun."""
    result = RunResult(run)
    if not path.exists():
        result.errors = 1
        result.failing = ['(no JUnit report: pytest did not finish)']
        return result
    outcomes: dict[str, set[str]] = {}
    attempts: dict[str, int] = {}
    for case in ET.parse(path).getroot().iter('testcase'):
        test_id = f'{case.get("classname", "").replace(".", "/")}.py::{case.get("name")}'
        outcomes[test_id] = {child.tag for child in case}
        attempts[test_id] = attempts.get(test_id, 0) + 1
    for test_id, outcome in outcomes.items():
        if ('rerun' in outcome or attempts[test_id] > 1) and not outcome & {'failure', 'error'}:
            result.rerun.append(test_id)
        if 'failure' in outcome:
            result.failed += 1
            result.failing.append(test_id)
        elif 'error' in outcome:
            result.errors += 1
            result.failing.append(test_id)
        elif 'skipped' in outcome:
            result.skipped += 1
        else:
            result.passed += 1
    return result


def run_suite(run: int, out: Path, pytest_args: list[str]) -> RunResult:
    report = out / f'run_{run}.xml'
    argv = [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', f'--junitxml={report}', *pytest_args]
    t0 = time.monotonic()
    with (out / f'run_{run}.log').open('w') as log:
        status = subprocess.call(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    result = junit_result(report, run)
    result.seconds, result.status = time.monotonic() - t0, status
    if status not in (0, 5) and not result.failing:
        result.failing = [f'(pytest exited with status {status}; see {out / f"run_{run}.log"})']
    return result


def start_load(cores: int | None, out: Path) -> subprocess.Popen:
    argv = [sys.executable, str(CPU_LOAD), *(['--cores', str(cores)] if cores else [])]
    return subprocess.Popen(argv, stdout=(out / 'cpu_load.log').open('w'), stderr=subprocess.STDOUT)


def stop_load(load: subprocess.Popen) -> None:
    load.send_signal(signal.SIGTERM)
    try:
        load.wait(timeout=10)
    except subprocess.TimeoutExpired:
        load.kill()
        load.wait()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    pytest_args = argv[argv.index('--') + 1 :] if '--' in argv else []
    own = argv[: argv.index('--')] if '--' in argv else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--runs', type=int, default=10, help='back-to-back runs of the suite (default 10)')
    p.add_argument('--cores', type=int, default=None, help='cores the load keeps busy (default: every core)')
    p.add_argument('--no-load', action='store_true', help='run without the load generator')
    p.add_argument('--out', type=Path, default=None, help='reports folder (default runs/loaded-suite-<timestamp>)')
    args = p.parse_args(own)
    if args.runs < 1:
        p.error('--runs must be >= 1')
    out = args.out or ROOT / 'runs' / f'loaded-suite-{datetime.now():%Y%m%d-%H%M%S}'
    out.mkdir(parents=True, exist_ok=True)
    pytest_args = pytest_args or ['test/']
    load = None if args.no_load else start_load(args.cores, out)
    what = 'no load' if load is None else f'cpu_load on {args.cores or os.cpu_count()} cores'
    print(f'loaded_suite: {args.runs} runs of pytest {" ".join(pytest_args)} with {what}; reports in {out}', flush=True)
    results: list[RunResult] = []
    try:
        for i in range(1, args.runs + 1):
            r = run_suite(i, out, pytest_args)
            results.append(r)
            verdict = 'ok' if r.ok else 'FAILED'
            print(
                f'run {i:>2}: {verdict:<6} {r.passed} passed, {r.failed} failed, {r.errors} errors, '
                f'{r.skipped} skipped in {r.seconds:.0f} s',
                flush=True,
            )
            for test_id in r.failing:
                print(f'         {test_id}', flush=True)
            for test_id in r.rerun:
                print(f'         {test_id} (passed on its rerun)', flush=True)
    finally:
        if load is not None:
            stop_load(load)
    bad = [r for r in results if not r.ok]
    total = sum(r.seconds for r in results)
    reruns = sum(len(r.rerun) for r in results)
    print(
        f'loaded_suite: {len(results) - len(bad)} of {len(results)} runs without failure, '
        f'{sum(not r.rerun for r in results if r.ok)} of them without a rerun ({reruns} reruns in all; '
        f'{total:.0f} s in all)'
    )
    summary = {'pytest_args': pytest_args, 'load': what, 'runs': [asdict(r) | {'ok': r.ok} for r in results]}
    (out / 'summary.json').write_text(json.dumps(summary, indent=1) + '\n')
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
