"""Where many independent runs (the designs of a parametric study) execute: Dask distributed.

:func:`open_client` connects to an embedded ``LocalCluster`` (worker processes with one
thread each, the default) or to a running scheduler (``tcp://host:port``: ``dask scheduler``
and ``dask worker`` on the machines of a lab cluster, or dask-jobqueue on SLURM).
:func:`map_streaming` submits one task per item and hands every result to ``on_result`` as
soon as it is in (in the order they finish), with a :class:`Progress` report at least every
``every`` seconds.  A worker that dies takes only its in-flight tasks with it: the scheduler
runs them again on the others (up to ``distributed.scheduler.allowed-failures`` times,
default 3, before it gives up with ``KilledWorker``).  Each task checks that its worker runs
the same origami_rc_ros sources as the client (:func:`package_fingerprint`), so a worker
started from another checkout fails loudly instead of mixing other results into a study.
Nothing here imports ROS.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import re
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from ..errors import ClusterError, ParameterError

__all__ = ['Progress', 'open_client', 'map_streaming', 'package_fingerprint']

_ADDRESS = re.compile(r'^(tcp|tls)://[^\s/:]+:\d{1,5}$')
CONNECT_TIMEOUT = 30.0          # s, to reach a scheduler that was named


@dataclass(frozen=True)
class Progress:
    """Where a :func:`map_streaming` run is: ``done`` of ``total`` items after ``elapsed``
    seconds, on ``workers`` workers."""

    done: int
    total: int
    elapsed: float
    workers: int

    @property
    def rate(self) -> float:
        """Items per second so far (0 before the first)."""
        return self.done / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def eta(self) -> float:
        """Seconds left at the rate so far (inf before the first item)."""
        left = self.total - self.done
        return left / self.rate if self.rate > 0 else (0.0 if left == 0 else math.inf)


@lru_cache(maxsize=1)
def package_fingerprint() -> str:
    """SHA-256 over the package's Python sources (relative paths and bytes): two processes
    with the same fingerprint compute the same results."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob('*.py')):
        h.update(str(p.relative_to(root)).encode() + b'\0' + p.read_bytes() + b'\0')
    return h.hexdigest()


@contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: on an embedded LocalCluster of ``workers`` processes (default:
    one per core), one thread each; or connected to ``scheduler``."""
    from distributed import Client, LocalCluster
    if scheduler is None:
        n = (os.cpu_count() or 1) if workers is None else workers
        if not isinstance(n, int) or n < 1:
            raise ParameterError('workers', workers, 'an integer >= 1')
        # processes: the kernels hold the GIL; one thread: one design per core at a time;
        # the scheduler's HTTP server on a free port, so that two sweeps never collide
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                          dashboard_address=':0', silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            yield client
        return
    if workers is not None:
        raise ParameterError('workers', workers, 'unset with a scheduler (its workers are '
                             "started with 'dask worker')")
    if not isinstance(scheduler, str) or not _ADDRESS.match(scheduler):
        raise ParameterError('scheduler', scheduler, 'a Dask scheduler address, tcp://HOST:PORT '
                             'or tls://HOST:PORT')
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f'no Dask scheduler answers at {scheduler} within '
                           f'{CONNECT_TIMEOUT:g} s ({type(exc).__name__}: {exc})') from None
    with client:
        yield client


def _checked_call(fn: Callable[[Any], dict], item: Any, fingerprint: str) -> dict:
    here = package_fingerprint()
    if here != fingerprint:
        raise ClusterError(f'this worker (pid {os.getpid()}) runs other origami_rc_ros sources '
                           f'({here[:12]}) than the client ({fingerprint[:12]}); start the '
                           'workers from the same checkout and environment')
    return fn(item)


def map_streaming(client: Any, fn: Callable[[Any], dict], items: Sequence[Any],
                  keys: Sequence[str], on_result: Callable[[int, dict], None] | None = None,
                  on_progress: Callable[[Progress], None] | None = None,
                  every: float = 5.0) -> list[dict]:
    """Runs ``fn(item)`` for every item on the client's workers; returns the results in the
    order of ``items``.  ``on_result(i, result)`` is called as each finishes (completion
    order), ``on_progress`` at least every ``every`` seconds and once at the end.  ``fn``
    must be importable by the workers (a module-level function).  The first task that raises
    stops the run: the others are cancelled and its error is raised here.  Each key gets a
    suffix unique to this call: Dask shares a task between clients that submit the same key,
    so two sweeps on one scheduler must never name theirs alike."""
    from distributed import wait
    if len(keys) != len(items) or len(set(keys)) != len(keys):
        raise ParameterError('keys', f'{len(keys)} keys', f'one distinct key per item '
                             f'({len(items)})')
    t0 = time.perf_counter()
    results: list[dict | None] = [None] * len(items)
    fp = package_fingerprint()
    run = uuid.uuid4().hex[:12]
    futures = [client.submit(_checked_call, fn, item, fp, key=f'{k}-{run}', pure=False)
               for item, k in zip(items, keys)]
    where = {f.key: i for i, f in enumerate(futures)}
    pending = set(futures)
    done_count = 0
    next_report = t0 + every

    def report() -> None:
        if on_progress:
            on_progress(Progress(done_count, len(items), time.perf_counter() - t0,
                                 len(client.nthreads())))
    try:
        while pending:
            timeout = max(0.05, next_report - time.perf_counter())
            try:
                finished, pending = wait(pending, timeout=timeout, return_when='FIRST_COMPLETED')
            except TimeoutError:
                finished = set()
            for f in sorted(finished, key=lambda f: where[f.key]):
                res = f.result()              # the task's own error, if it raised
                i = where[f.key]
                results[i] = res
                done_count += 1
                if on_result:
                    on_result(i, res)
            if time.perf_counter() >= next_report:
                report()
                next_report = time.perf_counter() + every
    finally:
        if pending:
            client.cancel(list(pending))
    report()
    return results                            # type: ignore[return-value]
