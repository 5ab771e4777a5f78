"""Closed-loop MSE of the pattern tasks for every support preset (issue 11, docs/MODEL.md).

Each configuration (support preset, gravity, damping form) runs the three pattern tasks for
every layout seed x noise seed with the task defaults otherwise (teacher and state noise can
be overridden), in worker processes with one BLAS thread each.  Rows stream into a JSONL
file (a re-run skips the rows it has); the summary (median, min, max per configuration and
pattern, failures with their cause) is printed and written as JSON.

    python bench/boundary_presets.py --out docs/boundary_presets.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from resumable import run_jobs     # bench/resumable.py (this script's folder)

# name: (boundary preset, gravity, damping)
CONFIGS = {
    'free_g0': ('free', 0.0, 'bar'),
    'rollers': ('rollers', 9.81, 'bar'),
    'table': ('table', 9.81, 'bar'),
    'support_321_g0': ('support_321', 0.0, 'bar'),
    'support_321': ('support_321', 9.81, 'bar'),
    'clamp_x_edges': ('clamp_x_edges', 9.81, 'bar'),
    'rollers_node_damping': ('rollers', 9.81, 'node'),
    'free_g0_node_damping': ('free', 0.0, 'node'),
}
PATTERNS = ('quadratic', 'van_der_pol', 'lissajous')
PAPER = {'quadratic': 3.28e-7, 'van_der_pol': 2.03e-5, 'lissajous': 5.5e-4}


def run_one(config: str, pattern: str, seed: int, noise_seed: int, overrides: dict) -> dict:
    from threadpoolctl import threadpool_limits

    from origami_rc_ros.config import DesignConfig
    from origami_rc_ros.physics.errors import OrigamiError
    from origami_rc_ros.reservoir.tasks import pattern_generation
    from origami_rc_ros.reservoir.registry import default_settings

    preset, gravity, damping = CONFIGS[config]
    design = DesignConfig().with_overrides(boundary={'preset': preset},
                                           materials={'gravity': gravity, 'damping': damping})
    s = replace(default_settings(pattern), seed=seed, noise_seed=noise_seed, **overrides)
    row = {'config': config, 'pattern': pattern, 'seed': seed, 'noise_seed': noise_seed,
           'overrides': overrides}
    t0 = time.perf_counter()
    with threadpool_limits(1):
        try:
            res = pattern_generation(pattern, design, s)
            row.update(mse=res.metrics['mse_combined'],
                       teacher_forced_test_mse=res.metrics['teacher_forced_test_mse'])
        except OrigamiError as exc:
            row.update(mse=None, error=f'{type(exc).__name__}: {exc}')
    row['wall_s'] = time.perf_counter() - t0
    return row


def summarise(rows: list[dict]) -> dict:
    out: dict = {}
    for config in dict.fromkeys(r['config'] for r in rows):
        out[config] = {}
        for pattern in PATTERNS:
            sel = [r for r in rows if r['config'] == config and r['pattern'] == pattern]
            if not sel:
                continue
            ok = np.array([r['mse'] for r in sel
                           if r['mse'] is not None and np.isfinite(r['mse'])])
            fails = [r.get('error', 'non-finite MSE') for r in sel
                     if r['mse'] is None or not np.isfinite(r['mse'])]
            per_layout = {}
            for seed in sorted({r['seed'] for r in sel}):
                v = [r['mse'] for r in sel if r['seed'] == seed and r['mse'] is not None]
                per_layout[seed] = float(np.median(v)) if v else None
            out[config][pattern] = {
                'runs': len(sel), 'failed': len(fails),
                'first_failure': fails[0] if fails else None,
                'median': float(np.median(ok)) if len(ok) else None,
                'min': float(ok.min()) if len(ok) else None,
                'max': float(ok.max()) if len(ok) else None,
                'median_per_layout_seed': per_layout, 'paper': PAPER[pattern],
                # a run that fails counts as worse than any MSE in the median over all runs
                'median_failures_as_inf': float(np.median(
                    [r['mse'] if r['mse'] is not None else np.inf for r in sel])),
            }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--configs', default=','.join(CONFIGS),
                    help='comma-separated, of ' + ', '.join(CONFIGS))
    ap.add_argument('--patterns', default=','.join(PATTERNS))
    ap.add_argument('--layout-seeds', default='0,1,2')
    ap.add_argument('--noise-seeds', default='1,2,3,4,5')
    ap.add_argument('--teacher-noise', type=float)
    ap.add_argument('--state-noise', type=float)
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--rows', default='out/bench/boundary_presets.jsonl')
    ap.add_argument('--out', default='docs/boundary_presets.json')
    args = ap.parse_args(argv)
    overrides = {k: v for k, v in (('teacher_noise', args.teacher_noise),
                                   ('state_noise', args.state_noise)) if v is not None}
    configs = args.configs.split(',')
    for c in configs:
        if c not in CONFIGS:
            ap.error(f'--configs: {c!r} not one of {", ".join(CONFIGS)}')
    jobs = [(c, p, int(s), int(n), overrides) for c in configs for p in args.patterns.split(',')
            for s in args.layout_seeds.split(',') for n in args.noise_seeds.split(',')]
    def key(c, p, s, n, o):
        return c, p, s, n, json.dumps(o, sort_keys=True)

    rows = run_jobs(run_one, jobs, lambda j: key(*j),
                    lambda r: key(r['config'], r['pattern'], r['seed'], r['noise_seed'],
                                  r['overrides']), args.rows, args.workers,
                    lambda r: f"{r['config']} {r['pattern']} layout {r['seed']} noise "
                              f"{r['noise_seed']}: "
                              f"{r['mse'] if r['mse'] is not None else r['error'][:80]}")
    summary = summarise(rows)
    payload = {'command': 'python bench/boundary_presets.py ' + ' '.join(argv or sys.argv[1:]),
               'configs': {c: dict(zip(('preset', 'gravity', 'damping'), CONFIGS[c]))
                           for c in configs},
               'overrides': overrides, 'layout_seeds': args.layout_seeds,
               'noise_seeds': args.noise_seeds, 'summary': summary, 'rows': rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(payload, indent=1))
    for c, per in summary.items():
        for p, v in per.items():
            fmt = lambda x: 'n/a' if x is None else f'{x:.3g}'   # noqa: E731
            print(f"{c:24s} {p:12s} median {fmt(v['median'])} min {fmt(v['min'])} "
                  f"max {fmt(v['max'])} failed {v['failed']}/{v['runs']}")
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    sys.exit(main())
