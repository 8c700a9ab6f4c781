"""Run a list of cases on a Dask cluster: a local one by default, a real one by address; cached by case.

A case is a :class:`Task`: its cache key, a label for the progress bar and a call ``fn(*args)`` that
returns a result dict (``fn`` a module-level function, so it pickles by reference: on a real cluster every
worker must have this project installed, ``make venv``). :func:`run_tasks`

* loads every case whose key is in the :class:`~hybrid_analysis.sweep.cache.ResultCache` (unless ``force``);
* runs the rest on the cluster of a :class:`ClusterSpec`: ``workers`` local worker *processes* of one
  thread each (:class:`distributed.LocalCluster`, no set-up), or ``Client(address)`` for a running
  ``dask scheduler`` with its ``dask worker`` s; ``inline`` runs them in this process, one after another
  (no cluster start-up: the one-worker default of ``compare.py``);
* turns a case that raised, or whose worker died, into an ``{'status': 'error', 'reason': ...}`` record:
  one bad case never stops the sweep, and error records are not cached (a rerun retries them);
* returns the records in the order of the tasks, whatever order they finished in.
"""

from __future__ import annotations

import logging
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from hybrid_analysis.sweep.cache import ResultCache
from hybrid_analysis.sweep.progress import Progress

Record = dict[str, Any]

IN_FLIGHT_PER_THREAD = 4
"""Tasks submitted ahead per worker thread: enough to keep every worker busy, few enough that a lost
connection costs little and thousands of cases never sit in the scheduler at once."""

RETRIES = 2
"""A case whose future failed (not the case itself: a lost worker or connection) is resubmitted this often."""


@dataclass(frozen=True)
class Task:
    """One case: ``fn(*args)`` computes its record; ``meta`` is merged into the record (also an error's)."""

    key: str
    label: str
    fn: Callable[..., Record]
    args: tuple[Any, ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.key or not isinstance(self.key, str):
            raise ValueError(f'Task.key: expected a non-empty string, got {self.key!r}')
        if not callable(self.fn):
            raise ValueError(f'Task.fn of {self.label!r}: expected a callable, got {self.fn!r}')


@dataclass(frozen=True)
class ClusterSpec:
    """Where the cases run: ``inline`` (this process), ``address`` (a running scheduler, e.g.
    ``tcp://host:8786``) or else a local cluster of ``workers`` processes with one thread each."""

    workers: int = 1
    address: str | None = None
    inline: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f'workers: expected an integer >= 1, got {self.workers!r}')
        if self.address is not None and (not isinstance(self.address, str) or not self.address.strip()):
            raise ValueError(f'address: expected a scheduler address such as tcp://host:8786, got {self.address!r}')
        if self.inline and self.address is not None:
            raise ValueError('ClusterSpec: inline runs in this process and cannot use a scheduler address')

    def describe(self) -> str:
        """One line for the log: where the cases run."""
        if self.inline:
            return 'in this process'
        if self.address:
            return f'Dask cluster at {self.address}'
        return f'local Dask cluster of {self.workers} worker process{"es" if self.workers > 1 else ""}'


def error_record(reason: str, trace: str | None = None) -> Record:
    """The record of a case that produced no result."""
    out: Record = {'status': 'error', 'reason': reason}
    if trace:
        out['traceback'] = trace
    return out


def call_task(fn: Callable[..., Record], args: tuple[Any, ...]) -> Record:
    """``fn(*args)`` on a worker; an exception (or a result that is not a dict) becomes an error record."""
    try:
        result = fn(*args)
    except Exception as exc:
        return error_record(f'{type(exc).__name__}: {exc}', traceback.format_exc())
    if not isinstance(result, dict):
        return error_record(f'{getattr(fn, "__name__", fn)} returned {type(result).__name__}, not a dict')
    return result


@contextmanager
def dask_client(spec: ClusterSpec) -> Iterator[Any]:
    """A ``distributed.Client`` for ``spec`` (a new local cluster, closed on exit, unless ``spec.address``)."""
    from dask.distributed import Client, LocalCluster  # imported here: ~1 s, only when a cluster is used

    if spec.inline:
        raise ValueError('dask_client: an inline ClusterSpec has no cluster')
    if spec.address:
        client = Client(spec.address)
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=spec.workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=':0',  # a free port: parallel sweeps never collide (no dashboard without bokeh)
        silence_logs=logging.ERROR,
    )
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def _dedupe(tasks: Sequence[Task]) -> list[Task]:
    """The tasks with distinct keys, first occurrence first."""
    seen: dict[str, Task] = {}
    for task in tasks:
        seen.setdefault(task.key, task)
    return list(seen.values())


def _run_on_client(client: Any, pending: list[Task], finish: Callable[[Task, Record], None]) -> None:
    """Keep :data:`IN_FLIGHT_PER_THREAD` tasks per worker thread submitted; a future that fails (the worker or
    the connection was lost: ``call_task`` itself never raises) is resubmitted up to :data:`RETRIES` times."""
    from dask.distributed import as_completed

    threads = max(1, sum(client.nthreads().values()))
    queue = deque(pending)
    futures: dict[Any, Task] = {}
    attempts: dict[str, int] = {}
    done = as_completed()

    def submit(task: Task) -> None:
        fut = client.submit(call_task, task.fn, task.args, pure=False)
        futures[fut] = task
        done.add(fut)

    while queue and len(futures) < IN_FLIGHT_PER_THREAD * threads:
        submit(queue.popleft())
    for fut in done:
        task = futures.pop(fut)
        try:
            record = fut.result()
        except Exception as exc:  # the worker died (KilledWorker), the connection was lost, ...
            attempts[task.key] = attempts.get(task.key, 0) + 1
            record = error_record(f'{type(exc).__name__}: {exc} (after {attempts[task.key]} attempts)')
        fut.release()
        if record.get('status') == 'error' and 0 < attempts.get(task.key, 0) <= RETRIES:
            submit(task)
            continue
        finish(task, record)
        if queue:
            submit(queue.popleft())


def run_tasks(
    tasks: Sequence[Task],
    cache: ResultCache | None = None,
    cluster: ClusterSpec | None = None,
    progress: Progress | None = None,
    force: bool = False,
    client: Any | None = None,
) -> list[Record]:
    """Every task's record (cached ones from ``cache``), in the order of ``tasks``; see the module docstring.

    ``client``: an open ``distributed.Client`` to use instead of starting one for ``cluster`` (the tests
    and the throughput bench share one cluster between calls).
    """
    cluster = cluster or ClusterSpec(inline=True)
    unique = _dedupe(tasks)
    progress = progress or Progress(len(unique))
    results: dict[str, Record] = {}
    pending = []
    for task in unique:
        record = None if (cache is None or force) else cache.load(task.key)
        if record is None:
            pending.append(task)
        else:
            results[task.key] = record
            progress.update(task.label, '(cached)', cached=True)

    def finish(task: Task, record: Record) -> None:
        record = {**task.meta, **record, 'key': task.key}
        if cache is not None:
            cache.store(task.key, record)
        results[task.key] = record
        progress.update(task.label, str(record.get('status', '')))

    if pending and client is not None:
        _run_on_client(client, pending, finish)
    elif pending and not cluster.inline:
        with dask_client(cluster) as opened:
            _run_on_client(opened, pending, finish)
    else:
        for task in pending:
            finish(task, call_task(task.fn, task.args))
    return [results[t.key] for t in tasks]
