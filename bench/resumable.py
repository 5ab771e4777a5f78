"""Resumable parallel runs for the bench scripts (boundary_presets.py, noise_grid.py).

Every job's row streams into a JSONL file as it finishes (flushed, so an interrupted run keeps
what it has); a re-run skips the jobs whose rows are already there.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Callable, Hashable, Sequence

__all__ = ['run_jobs']


def run_jobs(fn: Callable[..., dict], jobs: Sequence[tuple], job_key: Callable[[tuple], Hashable],
             row_key: Callable[[dict], Hashable], rows_path: str | Path, workers: int,
             label: Callable[[dict], str]) -> list[dict[str, Any]]:
    """Runs ``fn(*job)`` for every job without a row in ``rows_path`` (``row_key(row) ==
    job_key(job)``), ``workers`` processes at a time, printing each row's ``label`` with the
    progress and an ETA.  Returns the rows of ``jobs``: those found and those just run."""
    rows_path = Path(rows_path)
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    done = [json.loads(x) for x in rows_path.read_text().splitlines() if x.strip()] \
        if rows_path.exists() else []
    have = {row_key(r) for r in done}
    todo = [j for j in jobs if job_key(j) not in have]
    print(f'{len(jobs)} runs, {len(jobs) - len(todo)} already in {rows_path}', flush=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool, rows_path.open('a') as fh:
        for k, fut in enumerate(as_completed([pool.submit(fn, *j) for j in todo]), 1):
            row = fut.result()
            fh.write(json.dumps(row) + '\n')
            fh.flush()
            done.append(row)
            el = time.perf_counter() - t0
            print(f'[{k}/{len(todo)} {el:.0f} s, ETA {el / k * (len(todo) - k):.0f} s] '
                  f'{label(row)}', flush=True)
    wanted = {job_key(j) for j in jobs}
    return [r for r in done if row_key(r) in wanted]
