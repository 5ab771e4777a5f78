"""Throughput of the parametric sweeps (issue 16 item 4): designs per hour per core on Dask
(the engine of ``origami-rc sweep``) side by side with the process pool it replaced and with a
plain loop, in one run; scaling from 1 to 2 Dask workers; the measured per-design cost
projected onto a 12-core cluster like the paper's.

The workload: the first ``--designs`` feedback-study designs (9x9 base design, quadratic
limit cycle, layout seeds 0, 1, ...; the full training of ``origami-rc sweep``).  Each engine
runs the same designs; the rounds alternate the engines so that all of them see the same
machine load.  Every engine's rows are checked equal to the plain loop's (wall times aside).

    python bench/bench_sweep.py [--designs 12] [--rounds 2] [--json docs/bench_sweep.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.reservoir.cluster import map_streaming, open_client  # noqa: E402
from origami_rc_ros.reservoir.sweep import (SweepOptions, case_key, run_case,  # noqa: E402
                                            study_cases)

# the paper's section 4: every study at its sizes (origami-rc sweep all)
PAPER_SWEEP_DESIGNS = 1596


def _rows(results):
    return [{k: v for k, v in r.items() if k != 'wall_s'} for r in results]


def run_loop(cases):
    return [run_case(c) for c in cases]


def run_pool(cases, workers):
    """The process pool of reservoir/sweep.py before Dask (concurrent.futures, fork)."""
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_case, cases, chunksize=1))


def run_dask(cases, workers, startup):
    """origami-rc sweep's engine (run_sweep), the cluster's start-up timed apart."""
    t0 = time.perf_counter()
    with open_client(workers=workers) as client:
        startup.append(time.perf_counter() - t0)
        return map_streaming(client, run_case, cases, [case_key(c) for c in cases])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--designs', type=int, default=12)
    ap.add_argument('--rounds', type=int, default=2)
    ap.add_argument('--json', default=None)
    args = ap.parse_args()
    cases = [c for c in study_cases('feedback', SweepOptions(designs=args.designs,
                                                             tasks=('quadratic',)))
             if c.group == 'FB 9x9']
    run_case(cases[0])      # compile and cache the kernels before anything is timed
    startup: dict[int, list[float]] = {1: [], 2: []}
    engines = {'loop (1 process)': (run_loop, 1),
               'process pool, 2 workers': (partial(run_pool, workers=2), 2),
               'Dask LocalCluster, 1 worker': (partial(run_dask, workers=1,
                                                       startup=startup[1]), 1),
               'Dask LocalCluster, 2 workers': (partial(run_dask, workers=2,
                                                        startup=startup[2]), 2)}
    walls: dict[str, list[float]] = {k: [] for k in engines}
    design_s: dict[str, list[float]] = {k: [] for k in engines}
    reference = None
    load = [os.getloadavg()[0]]
    for r in range(args.rounds):
        for name, (fn, _) in engines.items():
            t0 = time.perf_counter()
            res = fn(cases)
            walls[name].append(time.perf_counter() - t0)
            design_s[name].append(statistics.mean(x['wall_s'] for x in res))
            reference = reference or _rows(res)
            if _rows(res) != reference:
                raise SystemExit(f'{name}: rows differ from the first engine\'s')
            print(f'round {r + 1} {name}: {walls[name][-1]:.1f} s for {len(cases)} designs',
                  flush=True)
        load.append(os.getloadavg()[0])
    rows = {}
    for name, (_, cores) in engines.items():
        start = startup[cores] if name.startswith('Dask') else [0.0] * args.rounds
        # throughput without the cluster's start-up (paid once per sweep, not per design)
        wall = statistics.median(w - s0 for w, s0 in zip(walls[name], start))
        rows[name] = {'cores': cores, 'wall_s': walls[name], 'startup_s': start,
                      'median_wall_s': wall,
                      'designs_per_hour': len(cases) / wall * 3600,
                      'designs_per_hour_per_core': len(cases) / wall * 3600 / cores,
                      'mean_design_s': statistics.mean(design_s[name])}
    base = rows['loop (1 process)']['designs_per_hour_per_core']
    for r in rows.values():
        r['per_core_vs_loop'] = r['designs_per_hour_per_core'] / base
    d1 = rows['Dask LocalCluster, 1 worker']['designs_per_hour']
    d2 = rows['Dask LocalCluster, 2 workers']
    efficiency = d2['designs_per_hour'] / (2 * d1)
    pool = rows['process pool, 2 workers']['designs_per_hour']
    # a 12-core cluster: 12 workers at this run's per-core rate and 1 -> 2 efficiency
    per_core = d2['designs_per_hour_per_core']
    projected_h = PAPER_SWEEP_DESIGNS / (12 * per_core)
    out = {'command': 'python bench/bench_sweep.py ' + ' '.join(sys.argv[1:]),
           'designs': len(cases), 'rounds': args.rounds, 'cpu_count': os.cpu_count(),
           'load_average': load, 'engines': rows,
           'dask_2_over_pool_2': d2['designs_per_hour'] / pool,
           'scaling_efficiency_1_to_2_workers': efficiency,
           'projection_12_cores': {'designs': PAPER_SWEEP_DESIGNS,
                                   'designs_per_hour_per_core': per_core,
                                   'hours': projected_h}}
    for name, r in rows.items():
        print(f'{name:30s} {r["median_wall_s"]:7.1f} s  {r["designs_per_hour"]:7.0f} designs/h '
              f'{r["designs_per_hour_per_core"]:7.0f} per core ({r["per_core_vs_loop"]:.3f} of '
              'the loop)')
    print(f'Dask 2 workers / pool 2 workers: {out["dask_2_over_pool_2"]:.3f}; scaling 1 -> 2 '
          f'workers: efficiency {efficiency:.3f}; the {PAPER_SWEEP_DESIGNS} designs of every '
          f'study on 12 cores: {projected_h:.2f} h')
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
