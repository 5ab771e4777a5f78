"""Resumable parallel runs for the bench scripts (boundary_presets.py, noise_grid.py), on
the sweeps' Dask engine (origami_rc_ros.reservoir.cluster: an embedded LocalCluster).

Every job's row streams into a JSONL file as it finishes (flushed, so an interrupted run keeps
what it has); a re-run skips the jobs whose rows are already there.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any, Callable, Hashable, Sequence

import cloudpickle

from origami_rc_ros.progress import format_eta
from origami_rc_ros.reservoir.cluster import map_streaming, open_client

# the workers cannot import this folder's modules: send this one's functions by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

__all__ = ['run_jobs']


def run_jobs(fn: Callable[..., dict], jobs: Sequence[tuple], job_key: Callable[[tuple], Hashable],
             row_key: Callable[[dict], Hashable], rows_path: str | Path, workers: int,
             label: Callable[[dict], str]) -> list[dict[str, Any]]:
    """Runs ``fn(*job)`` for every job without a row in ``rows_path`` (``row_key(row) ==
    job_key(job)``) on a LocalCluster of ``workers`` processes, printing each row's ``label``
    with the progress and an ETA.  ``fn`` must be a module-level function of the script.
    Returns the rows of ``jobs``: those found and those just run."""
    rows_path = Path(rows_path)
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    done = [json.loads(x) for x in rows_path.read_text().splitlines() if x.strip()] \
        if rows_path.exists() else []
    have = {row_key(r) for r in done}
    todo = [j for j in jobs if job_key(j) not in have]
    print(f'{len(jobs)} runs, {len(jobs) - len(todo)} already in {rows_path}', flush=True)
    t0 = time.perf_counter()
    n_found = len(done)
    if todo:
        with open_client(workers=workers) as client, rows_path.open('a') as fh:
            def keep(_: int, row: dict) -> None:
                fh.write(json.dumps(row) + '\n')
                fh.flush()
                done.append(row)
                k = len(done) - n_found                   # rows of this run so far
                el = time.perf_counter() - t0
                print(f'[{k}/{len(todo)} {el:.0f} s, ETA {format_eta(el / k * (len(todo) - k))}] '
                      f'{label(row)}', flush=True)
            map_streaming(client, _Star(fn), todo, [f'bench-{i}' for i in range(len(todo))],
                          on_result=keep)
    wanted = {job_key(j) for j in jobs}
    return [r for r in done if row_key(r) in wanted]


class _Star:
    """fn(*job) as a picklable callable."""

    def __init__(self, fn: Callable[..., dict]) -> None:
        self.fn = fn

    def __call__(self, job: tuple) -> dict:
        return self.fn(*job)
